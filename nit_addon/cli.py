"""The `nit` command line: transfer and retarget mesh files (run time), plus the offline commands
of ``nit_addon.lab.commands`` where that package is installed."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from . import DEFAULT_FINETUNE_STEPS, FINETUNE_MODES, TRANSFER_FINETUNE_STEPS, __version__


def _write(path: Path, verts, like: Path, faces) -> Path:
    """The result as a copy of the identity's file (its UVs, materials, normals policy) where the
    formats match, else bare vertices and faces."""
    from . import write_like, write_mesh

    if path.suffix.lower() == like.suffix.lower():
        return write_like(path, verts, like)
    return write_mesh(path, verts, faces)


def _never_over_inputs(outputs, inputs) -> None:
    """A ValueError before any work where an output would replace an input (by resolved path)."""
    given = {Path(p).resolve() for p in inputs}
    for out in outputs:
        if Path(out).resolve() in given:
            raise ValueError(f"the output {out} is one of the inputs: NIT never writes over them")


def _writable(folder: Path) -> None:
    """A ValueError before any work where ``folder`` cannot be made or written in."""
    from . import cannot_write_in

    problem = cannot_write_in(folder)
    if problem:
        raise ValueError(f"cannot write in {folder}: {problem}")


def _transfer(a: argparse.Namespace) -> None:
    from . import body, load_model, read_mesh, to_identity_mesh, transfer

    _never_over_inputs([a.output], [a.pose, a.identity])
    if a.output.is_dir():
        raise ValueError(f"the output {a.output} is a folder: give a file name")
    _writable(a.output.parent)
    pose_verts, pose_faces = read_mesh(a.pose)
    pose_faces = _foreign(pose_verts, pose_faces, a.pose_registration, a.pose)
    verts, faces = read_mesh(a.identity)
    identity_faces = _foreign(verts, faces, a.identity_registration, a.identity)
    pose = pose_verts if pose_faces is not None else body(pose_verts, str(a.pose))
    ident = verts if identity_faces is not None else body(verts, str(a.identity))
    foreign = {"pose_faces": pose_faces, "identity_faces": identity_faces}
    if a.prior:
        out = transfer(pose, ident, method="prior", ground=a.ground, **foreign)
    else:
        model = load_model(a.weights)
        out = transfer(
            pose,
            ident,
            finetune_steps=a.finetune_steps,
            model=model,
            refine=a.refine,
            ground=a.ground,
            **foreign,
        )
    if identity_faces is None:
        out = to_identity_mesh(out, ident)
    print(f"wrote {_write(a.output, out, a.identity, faces)}")


def _foreign(verts, faces, registration: Path | None, path: Path):
    """What the core takes as a mesh's ``*_faces``: None on the template or the MakeHuman base
    mesh, its registration file's contents where one is given, else its faces (it is registered
    on first use)."""
    from . import ACCEPTED_VERTEX_COUNTS, load_registration

    if registration is not None:
        return load_registration(registration)
    if len(verts) in ACCEPTED_VERTEX_COUNTS:
        return None
    if faces is None or len(faces) == 0:
        raise ValueError(
            f"{path}: a mesh of {len(verts)} vertices with no faces cannot be registered"
        )
    return faces


def _register(a: argparse.Namespace) -> None:
    from . import read_mesh, register

    _never_over_inputs([a.output], [a.mesh])
    _writable(a.output.parent)
    verts, faces = read_mesh(a.mesh)
    if faces is None or len(faces) == 0:
        raise ValueError(f"{a.mesh}: a mesh with no faces cannot be registered")
    reg = register(verts.astype("float64"), faces)
    reg.save(a.output)
    print(
        f"wrote {a.output}: {reg.n_vertices} vertices, residual {reg.residual_mm:.2f} mm "
        f"(body fit {reg.body_residual_mm:.1f} mm), {reg.seconds:.1f} s"
    )


class _PoseFiles(Sequence):
    """The pose frames' files, each read when the core asks for it: a clip of any length streams
    through ``iter_transfer_sequence`` a chunk at a time."""

    def __init__(self, files: list[str]):
        self.files = files

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, k: int):
        from . import read_mesh

        return read_mesh(self.files[k])[0]


def _retarget(a: argparse.Namespace) -> None:
    import gc
    import glob
    import os
    import shutil
    import tempfile

    from . import Progress, body, iter_transfer_sequence, load_model, read_mesh, to_identity_mesh

    files = sorted(glob.glob(a.pose))
    if not files:
        raise FileNotFoundError(f"no pose files match {a.pose!r}")
    targets = [a.output / Path(f).name for f in files]
    _never_over_inputs(targets, [*files, a.identity])
    if any(t.is_dir() for t in targets):
        raise ValueError(f"{next(t for t in targets if t.is_dir())} is a folder, not a frame file")
    _writable(a.output)
    verts, faces = read_mesh(a.identity)
    identity_faces = _foreign(verts, faces, a.identity_registration, a.identity)
    ident = verts if identity_faces is not None else body(verts, str(a.identity))
    first, first_faces = read_mesh(files[0])
    pose_faces = _foreign(first, first_faces, a.pose_registration, Path(files[0]))
    model = load_model(a.weights)
    # every frame or none: written as they come into a hidden folder, moved into place at the end
    a.output.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=".nit-frames-", dir=a.output))
    try:
        bar, tuning = _bar(None, "retarget", "frame", total=len(files)), None
        for event in iter_transfer_sequence(
            _PoseFiles(files),
            ident,
            finetune=a.finetune,
            model=model,
            refine=a.refine,
            ground=a.ground,
            chunk=4,
            pose_faces=pose_faces,
            identity_faces=identity_faces,
        ):
            if isinstance(event, Progress):
                tuning = tuning or _bar(None, "fine-tune", "step", total=event.total)
                tuning.update(1)
                continue
            done = event.vertices
            if identity_faces is None:
                done = to_identity_mesh(done, ident)
            for j, frame in enumerate(done):
                _write(stage / targets[event.start + j].name, frame, a.identity, faces)
            bar.update(len(event.vertices))
            if event.start % 32 + len(event.vertices) > 32:
                # trimesh's meshes hold their arrays in reference cycles, which only the cycle
                # collector frees: without it a long clip's memory grows by 0.3 MB a frame
                gc.collect()
        bar.close()
        for target in targets:
            os.replace(stage / target.name, target)
        for extra in stage.iterdir():  # material libraries that write_like copied
            if not (a.output / extra.name).exists():
                os.replace(extra, a.output / extra.name)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    print(f"wrote {len(files)} frames to {a.output}")


class _Count:
    """A progress counter where tqdm is missing: a line now and then on stderr."""

    def __init__(self, label: str, unit: str, total: int):
        self.label, self.unit, self.total, self.done, self.shown = label, unit, total, 0, 0

    def update(self, n: int) -> None:
        self.done += n
        if self.done - self.shown >= max(1, self.total // 10) or self.done == self.total:
            print(f"{self.label}: {self.done}/{self.total} {self.unit}s", file=sys.stderr)
            self.shown = self.done

    def close(self) -> None:
        pass


def _bar(items, label: str, unit: str, total: int | None = None):
    """A progress bar over ``items`` (or a counter of ``total`` when items is None): tqdm's where
    it is installed (the train extra), else a few plain lines."""
    try:
        from tqdm import tqdm
    except ImportError:
        if items is None:
            return _Count(label, unit, total)
        return items
    return tqdm(items, desc=label, unit=unit, total=total, dynamic_ncols=True)


def _ground_argument(p: argparse.ArgumentParser) -> None:
    from . import DEFAULT_GROUND, GROUNDS

    p.add_argument(
        "--ground",
        choices=list(GROUNDS),
        default=DEFAULT_GROUND,
        help="contact: the result's lowest point at the source's (default); pelvis: on its pelvis",
    )


def _registration_arguments(p: argparse.ArgumentParser) -> None:
    for side in ("pose", "identity"):
        p.add_argument(
            f"--{side}-registration",
            dest=f"{side}_registration",
            type=Path,
            help=f"the {side} mesh's registration from `nit register` (else it is registered)",
        )


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="nit", description="Neural Identity Transfer for human meshes"
    )
    ap.add_argument("--version", action="version", version=f"nit {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("transfer", help="one identity into one pose: OBJ/PLY in, same format out")
    p.add_argument("--pose", type=Path, required=True)
    p.add_argument("--identity", type=Path, required=True)
    p.add_argument("-o", "--output", type=Path, required=True)
    p.add_argument(
        "--finetune-steps",
        dest="finetune_steps",
        type=int,
        default=None,
        help=f"default {TRANSFER_FINETUNE_STEPS} (refined, not fine-tuned); the paper's "
        f"{DEFAULT_FINETUNE_STEPS}",
    )
    p.add_argument(
        "--no-refine",
        dest="refine",
        action="store_false",
        help="the network's answer alone, not the consensus of four (nit_addon/refine.py)",
    )
    p.add_argument("--weights", type=Path)
    p.add_argument(
        "--prior",
        action="store_true",
        help="the geometric method only: no network, no torch weights",
    )
    _ground_argument(p)
    _registration_arguments(p)
    p.set_defaults(func=_transfer)

    p = sub.add_parser("retarget", help="an animation (one mesh file per frame) onto one identity")
    p.add_argument(
        "--pose", required=True, help="a glob such as 'frames/*.obj', in frame order when sorted"
    )
    p.add_argument("--identity", type=Path, required=True)
    p.add_argument("-o", "--output", type=Path, required=True, help="folder for the frames")
    p.add_argument("--finetune", choices=list(FINETUNE_MODES), default="identity")
    p.add_argument(
        "--refine",
        action="store_true",
        help="refine every frame by consensus (~0.2 s a frame more)",
    )
    p.add_argument("--weights", type=Path)
    _ground_argument(p)
    _registration_arguments(p)
    p.set_defaults(func=_retarget)

    p = sub.add_parser(
        "register",
        help="fit NIT's template onto a mesh of another topology and save it (.npz), once per mesh",
    )
    p.add_argument("mesh", type=Path, help="an OBJ or PLY humanoid, metres, Z up, best at rest")
    p.add_argument("-o", "--output", type=Path, required=True)
    p.set_defaults(func=_register)

    try:
        from .lab.commands import add_commands
    except ImportError:  # the Blender extension ships the run-time commands only
        return ap
    add_commands(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (ValueError, OSError, RuntimeError) as e:  # OSError: a full disk, a lost folder
        print(f"nit {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"nit {args.command}: interrupted; nothing was written", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
