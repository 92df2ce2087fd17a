# SPDX-License-Identifier: GPL-3.0-or-later
"""Headless NIT: retarget (or transfer) in a .blend and save the result, for batch pipelines.

    blender -b IN.blend -P nit_batch.py -- --pose-object A --identity-object B [--frames S-E] -o
    OUT.blend python nit_batch.py IN.blend --pose-object A --identity-object B [--frames S-E] -o
    OUT.blend   (bpy wheel)

It calls the add-on's operators: the installed NIT extension when Blender has it enabled, else the
add-on in this script's folder. With --frames it runs nit.retarget_animation, without it
nit.transfer_identity on the current frame. It exits non-zero with a one-line message on any
failure, and writes OUT.blend only when everything worked (never over IN.blend by accident: use
--overwrite to replace an existing OUT). Many of these processes side by side are the way to bake a
whole library; NIT has no scheduler of its own.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
if HERE not in sys.path:
    sys.path.append(HERE)  # the core's front door sits beside this script
import nit_addon as nit  # noqa: E402  (its names only: no numpy, torch or bpy at import)

# run by `blender -P` (bpy is built in), not by `python nit_batch.py`
INSIDE_BLENDER = "bpy" in sys.modules


def parse(argv: list[str]) -> argparse.Namespace:
    inside_blender = INSIDE_BLENDER
    p = argparse.ArgumentParser(
        prog="nit_batch.py",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Both forms:\n" + __doc__.split("\n\n")[1],
    )
    if not inside_blender:
        p.add_argument(
            "blend", help="the .blend to read (with the bpy wheel; in Blender give it before -P)"
        )
    p.add_argument("--pose-object", required=True, help="name of the pose source object")
    p.add_argument("--identity-object", required=True, help="name of the identity target object")
    p.add_argument(
        "--frames", help="S-E: retarget these frames (default: transfer the current frame only)"
    )
    p.add_argument(
        "--finetune",
        choices=list(nit.FINETUNE_MODES),
        default="identity",
        help="retarget fine-tuning (default: once per identity)",
    )
    p.add_argument(
        "--finetune-steps",
        type=int,
        default=-1,
        help=f"-1: the add-on's default ({nit.TRANSFER_FINETUNE_STEPS} for one frame, "
        f"{nit.DEFAULT_FINETUNE_STEPS} for an animation)",
    )
    p.add_argument(
        "--refine",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="refine by consensus (default: on for one transfer, off for a retarget)",
    )
    p.add_argument("--output-mode", choices=["AUTO", "SHAPE_KEYS", "PC2"], default="AUTO")
    p.add_argument(
        "--ground",
        choices=[g.upper() for g in nit.GROUNDS],
        default=nit.DEFAULT_GROUND.upper(),
        help="CONTACT: the result's lowest point at the source's; PELVIS: pelvis on pelvis",
    )
    p.add_argument(
        "--method", choices=[m.upper() for m in nit.METHODS], default=nit.DEFAULT_METHOD.upper()
    )
    p.add_argument("-o", "--output", required=True, help="the .blend to write")
    p.add_argument(
        "--export",
        metavar="OUT.abc",
        help="also write the result as Alembic (Blender's own exporter), for other packages",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace OUT.blend (and OUT.abc) if they exist"
    )
    return p.parse_args(argv)


def frames(text: str) -> tuple[int, int]:
    try:
        start, end = (
            (int(x) for x in text.split("-", 1)) if "-" in text[1:] else (int(text), int(text))
        )
    except ValueError:
        raise SystemExit(f"nit_batch: --frames must look like 1-100, got {text!r}") from None
    return start, end


def ensure_operators(bpy):
    """The NIT operators: Blender's enabled extension, else the add-on that sits beside this
    script. Returns the add-on's package (its ``scene`` builds bodies from arrays)."""
    if hasattr(bpy.types, "NIT_OT_transfer_identity"):
        return _addon(bpy)
    import addon_utils

    for mod in addon_utils.modules():  # the extension (4.2+), or the legacy add-on (3.4 - 4.1)
        if mod.__name__ == "nit" or (
            mod.__name__.endswith(".nit") and mod.__name__.startswith("bl_ext.")
        ):
            addon_utils.enable(mod.__name__, default_set=True)
            if hasattr(bpy.types, "NIT_OT_transfer_identity"):
                return _addon(bpy)
    spec = importlib.util.spec_from_file_location(
        "nit", os.path.join(HERE, "__init__.py"), submodule_search_locations=[HERE]
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["nit"] = module
    spec.loader.exec_module(module)
    module.register()
    return module


def _addon(bpy):
    return sys.modules[bpy.types.NIT_OT_transfer_identity.__module__.rpartition(".operators")[0]]


def export_alembic(bpy, obj, path: str, span: tuple[int, int] | None) -> None:
    """The result object alone, as Alembic with its UVs and normals, for the baked frames (the
    current one for a single transfer); whole or not at all."""
    scene = bpy.context.scene
    start, end = span or (scene.frame_current, scene.frame_current)
    for other in bpy.context.selected_objects:
        other.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    with nit.atomic_path(path) as tmp:
        r = bpy.ops.wm.alembic_export(
            filepath=str(tmp),
            start=start,
            end=end,
            selected=True,
            uvs=True,
            normals=True,
            as_background_job=False,
        )
        if r != {"FINISHED"} or not tmp.exists():
            raise RuntimeError(f"Blender's Alembic exporter did not write {path}")


def main(argv: list[str]) -> int:
    """Exit status: 0 done, 1 the operator refused or failed, 2 bad arguments or files."""
    a = parse(argv)
    out = os.path.abspath(a.output)
    if os.path.exists(out) and not a.overwrite:
        print(f"nit_batch: {out} exists; pass --overwrite to replace it", file=sys.stderr)
        return 2
    if not os.path.isdir(os.path.dirname(out)):
        print(f"nit_batch: the folder of {out} does not exist", file=sys.stderr)
        return 2
    # before any work: a folder that cannot be written in is known now, not after the bake
    problem = nit.cannot_write_in(os.path.dirname(out))
    if problem:
        print(f"nit_batch: cannot write in {os.path.dirname(out)}: {problem}", file=sys.stderr)
        return 2
    if hasattr(a, "blend") and not os.path.isfile(a.blend):
        print(f"nit_batch: no .blend at {a.blend}", file=sys.stderr)
        return 2
    abc = os.path.abspath(a.export) if a.export else None
    if abc and (not abc.endswith(".abc") or not os.path.isdir(os.path.dirname(abc))):
        print(
            f"nit_batch: --export wants an .abc file in an existing folder, got {abc}",
            file=sys.stderr,
        )
        return 2
    if abc and os.path.exists(abc) and not a.overwrite:
        print(f"nit_batch: {abc} exists; pass --overwrite to replace it", file=sys.stderr)
        return 2
    import bpy

    span = frames(a.frames) if a.frames else None
    # a PC2 cache goes beside OUT (its <OUT name>_nit folder); OUT itself is written once, whole,
    # after everything worked, so a killed or failed run leaves the old OUT as it was
    cache_dir = os.path.splitext(out)[0] + "_nit"
    result, done = None, False
    t0 = time.perf_counter()
    try:
        if hasattr(a, "blend"):
            bpy.ops.wm.open_mainfile(filepath=os.path.abspath(a.blend))
        ensure_operators(bpy)
        if span is not None:
            bpy.ops.nit.retarget_animation(
                pose_object=a.pose_object,
                identity_object=a.identity_object,
                frame_start=span[0],
                frame_end=span[1],
                finetune=a.finetune,
                finetune_steps=a.finetune_steps,
                output=a.output_mode,
                cache_dir=cache_dir,
                ground=a.ground,
                method=a.method,
                refine=bool(a.refine),
            )
        else:
            bpy.ops.nit.transfer_identity(
                pose_object=a.pose_object,
                identity_object=a.identity_object,
                finetune_steps=a.finetune_steps,
                ground=a.ground,
                method=a.method,
                refine=a.refine is not False,
            )
        result = bpy.context.view_layer.objects.active
        if abc:
            export_alembic(bpy, result, abc, span)
        with nit.atomic_path(out) as tmp:
            bpy.ops.wm.save_as_mainfile(
                filepath=str(tmp), check_existing=False, relative_remap=True, copy=True
            )
        done = True
    except RuntimeError as e:  # an operator's error report, or Blender refusing a file
        print(f"nit_batch: {str(e).strip()}", file=sys.stderr)
        return 1
    except Exception as e:  # anything else still ends in one line and a failing status
        print(f"nit_batch: failed ({type(e).__name__}: {e})", file=sys.stderr)
        return 1
    finally:
        if not done and result is not None:  # baked, but not saved: its cache file goes too
            for mod in result.modifiers:
                if mod.type == "MESH_CACHE" and os.path.isfile(bpy.path.abspath(mod.filepath)):
                    os.remove(bpy.path.abspath(mod.filepath))
    print(
        f"nit_batch: wrote {result.name!r} to {out} in {time.perf_counter() - t0:.1f} s", flush=True
    )
    return 0


if __name__ == "__main__":
    if INSIDE_BLENDER and "--" not in sys.argv:
        print(
            "nit_batch: inside Blender give the options after --, as in "
            "blender -b IN.blend -P nit_batch.py -- --pose-object A ...",
            file=sys.stderr,
        )
        code = 2
    else:
        code = main(sys.argv[sys.argv.index("--") + 1 :] if INSIDE_BLENDER else sys.argv[1:])
    if INSIDE_BLENDER:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)  # leave Blender with this status, not its own
    sys.exit(code)
