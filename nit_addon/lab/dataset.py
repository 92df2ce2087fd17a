"""ExtAnny: the synthetic stand-in for the paper's ExtFAUST + DFAUST (section 4.1), written by
``nit make-dataset`` and read by training and evaluation.

Layout of a dataset folder (and of its ``extreme/`` and ``dressed/`` out-of-distribution subsets):
    vertices.npy  (N, 13718, 3) float32, metres, pelvis at the origin identity.npy  (N,) int32
    identity label pose.npy      (N,) int32 pose label, -1 where unknown (the weak part); labelled
    meshes come first faces.npy     (27420, 3) int32 meta.json     generator, seed, every identity's
    and pose's anny parameters, per-mesh labels, splits
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import poses as P
from .mpfb_poses import FAMILY as MPFB_FAMILY
from .mpfb_poses import library_poses

GENERATOR = "nit-extanny 1"
MAX_PENETRATION_M = 0.015  # deeper self-intersections than this are rejected and re-sampled
MAX_TRIES = 24  # after half of them a pose that keeps failing is replaced by a random one
REST_POSE = {k: 0.0 for k in P.DOFS}


@dataclass
class Dataset:
    vertices: np.ndarray  # (N, V, 3) float32, memory-mapped
    identity: np.ndarray  # (N,) int32
    pose: np.ndarray  # (N,) int32, -1 unknown
    faces: np.ndarray  # (F, 3) int32
    meta: dict
    path: Path

    def split(self, name: str) -> np.ndarray:
        """Mesh indices of a split: 'train', 'pose_test' or 'id_test' (or 'all')."""
        if name == "all":
            return np.arange(len(self.vertices))
        return np.asarray(self.meta["splits"][name], dtype=np.int64)

    def find(self, identity: int, pose: int) -> int:
        """Index of the mesh with both labels; KeyError if there is none."""
        hit = np.flatnonzero((self.identity == identity) & (self.pose == pose))
        if not len(hit):
            raise KeyError(f"no mesh of identity {identity} in pose {pose}")
        return int(hit[0])


def load_dataset(path: str | Path) -> Dataset:
    path = Path(path)
    missing = [
        f
        for f in ("vertices.npy", "identity.npy", "pose.npy", "faces.npy", "meta.json")
        if not (path / f).is_file()
    ]
    if missing:
        raise FileNotFoundError(f"{path} is not an ExtAnny dataset: missing {', '.join(missing)}")
    return Dataset(
        vertices=np.load(path / "vertices.npy", mmap_mode="r"),
        identity=np.load(path / "identity.npy"),
        pose=np.load(path / "pose.npy"),
        faces=np.load(path / "faces.npy"),
        meta=json.loads((path / "meta.json").read_text()),
        path=path,
    )


def _round_pose(p: dict[str, float]) -> dict[str, float]:
    return {k: round(float(v), 3) for k, v in p.items()}


POSE_SETS = ("families", "hard", "mixed")


def _labelled_poses(
    rng: np.random.Generator, n: int, pose_set: str = "families", bone_labels=None
) -> list:
    """Pose 0 is the reference A-pose. "families": the rest cycle through the families, every
    third one random; "mixed": every third one random, every third one hard
    (``poses.HARD_FAMILIES``), the others families; "hard", the hard validation set: each of
    ``poses.VALIDATION_FAMILIES`` once, then MPFB's pose library (``mpfb_poses``, which needs
    anny's ``bone_labels``), then random poses; the first test-poses of them are held out."""
    out = [("rest", dict(REST_POSE))]
    if pose_set == "hard":
        out += [(f, _round_pose(P.hard_pose(f, rng))) for f in P.VALIDATION_FAMILIES]
        out += library_poses(bone_labels)
        out += [("random", _round_pose(P.random_pose(rng))) for _ in range(n - len(out))]
        if len(out) != n:
            raise ValueError(f"the hard pose set needs at least {len(out)} poses, got {n}")
        return out
    fam_i = hard_i = 0
    for k in range(1, n):
        if pose_set == "mixed" and k % 3 == 2:
            fam = P.HARD_FAMILIES[hard_i % len(P.HARD_FAMILIES)]
            hard_i += 1
            out.append((fam, _round_pose(P.hard_pose(fam, rng))))
        elif k % 3 == 0:
            out.append(("random", _round_pose(P.random_pose(rng))))
        else:
            fam = P.FAMILIES[fam_i % len(P.FAMILIES)]
            fam_i += 1
            out.append((fam, _round_pose(P.family_pose(fam, rng))))
    return out


def _pose_json(family: str, pose) -> dict:
    """A pose as meta.json records it: its degrees of freedom, or a bone-by-bone pose's source and
    angles (``poses.BonePose``)."""
    if isinstance(pose, P.BonePose):
        return {"family": family} | pose.to_json()
    return {"family": family, "dofs": pose}


def _resample(rng: np.random.Generator, family: str, attempt: int) -> tuple[str, dict]:
    if family == MPFB_FAMILY:
        raise RuntimeError("a pose of MPFB's library intersects itself; it has no re-sampling")
    if family == "random" or attempt >= MAX_TRIES // 2:
        return "random", _round_pose(P.random_pose(rng))
    if family in P.HARD_FAMILIES + P.VALIDATION_FAMILIES:
        return family, _round_pose(P.hard_pose(family, rng))
    return family, _round_pose(P.family_pose(family, rng))


def _still_bad(n_bad: int, what: str) -> None:
    if n_bad:
        raise RuntimeError(f"{n_bad} {what} still intersect after {MAX_TRIES} re-samplings")


class _Progress:
    def __init__(self, total: int, enabled: bool, desc: str):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, unit="body", dynamic_ncols=True)

    def update(self, n: int) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _girdled(pose: tuple[str, dict], rng: np.random.Generator | None) -> tuple[str, dict]:
    """The pose with its shoulder girdle moved (``poses.with_girdle``) when ``rng`` is given."""
    return pose if rng is None else (pose[0], _round_pose(P.with_girdle(pose[1], rng)))


def _freed(pose: tuple[str, dict], rng: np.random.Generator | None) -> tuple[str, dict]:
    """The pose with turns the anatomical ones hold still (``poses.with_free_turns``) when ``rng``
    is given (a pose given bone by bone, MPFB's, has its own)."""
    if rng is None or isinstance(pose[1], P.BonePose):
        return pose
    return pose[0], _round_pose(P.with_free_turns(pose[1], rng))


def _moved_share(poses: list, share: float, rng: np.random.Generator | None, move) -> list:
    """``poses`` with ``share`` of them after the first (the rest pose) moved by ``move(pose,
    rng)``, each picked by a draw from ``rng``; as they are where ``rng`` is None."""
    if rng is None:
        return poses
    return [poses[0]] + [move(fp, rng) if rng.random() < share else fp for fp in poses[1:]]


def _dress(ids: list, share: float, rng: np.random.Generator) -> None:
    """Put a garment layer on ``share`` of the identities (in place): one of ``synth.GARMENTS``, or
    (three times in eight) two."""
    from .synth import GARMENTS

    for ident in ids:
        if rng.random() < share:
            picks = {GARMENTS[rng.integers(len(GARMENTS))]}
            if rng.random() < 0.5:
                picks.add(GARMENTS[rng.integers(len(GARMENTS))])
            ident.garments = tuple(sorted(picks))


def _pose_depth(body, check, ids, dofs: list, verts: np.ndarray) -> np.ndarray:
    """(len(dofs),) each pose's deepest self-intersection over the identities' bodies, ``verts``
    (len(ids) * len(dofs), V, 3) identity-major. A dressed identity's body is checked without its
    garments, made again for it: a garment is a layer over the body, and a skirt between the
    thighs or a backpack under a raised arm is not the body intersecting itself. So a set with
    garments keeps the poses of the same set without them."""
    from dataclasses import replace

    n_p = len(dofs)
    if not any(i.garments for i in ids):
        return check.depth(verts).reshape(len(ids), n_p).max(axis=0)
    grid = verts.reshape(len(ids), n_p, *verts.shape[1:])
    depth = [check.depth(grid[a]) for a, i in enumerate(ids) if not i.garments]
    worn = [replace(i, garments=()) for i in ids if i.garments]
    bare = body.generate([i for i in worn for _ in dofs], [p for _ in worn for p in dofs])
    depth += list(check.depth(bare).reshape(len(worn), n_p))
    return np.max(depth, axis=0)


def _grid(body, check, ids, poses, rng, progress, stats, girdle_rng=None, free_rng=None) -> tuple:
    """Every identity in every pose, (len(ids) * len(poses), V, 3) identity-major. A pose that makes
    any identity intersect itself is re-sampled from its family for all of them (its shoulder
    girdle moved again from ``girdle_rng``, its free turns from ``free_rng``, where it had them;
    ``_pose_depth``)."""
    poses = list(poses)
    n_i, n_p = len(ids), len(poses)
    verts = body.generate([i for i in ids for _ in poses], [p for _ in ids for _, p in poses])
    progress.update(len(verts))
    depth = _pose_depth(body, check, ids, [p for _, p in poses], verts)
    bad = [k for k in np.flatnonzero(depth > MAX_PENETRATION_M) if poses[k][0] != "rest"]
    for attempt in range(MAX_TRIES):
        if not bad:
            break
        stats["rejected_labelled_poses"] += len(bad)
        for k in bad:
            new_pose = _resample(rng, poses[k][0], attempt)  # (refuses MPFB's, first)
            had, freed = (d[0] in poses[k][1] for d in (P.GIRDLE_DOFS, P.FREE_DOFS))
            new_pose = _girdled(new_pose, girdle_rng if had else None)
            poses[k] = _freed(new_pose, free_rng if freed else None)
        new = body.generate([i for i in ids for _ in bad], [poses[k][1] for _ in ids for k in bad])
        rows = np.array([a * n_p + k for a in range(n_i) for k in bad])
        verts[rows] = new
        d = _pose_depth(body, check, ids, [poses[k][1] for k in bad], new)
        bad = [k for k, dk in zip(bad, d, strict=True) if dk > MAX_PENETRATION_M]
    _still_bad(len(bad), "labelled poses")
    return verts, poses


def _write_set(dst: Path, verts, identity, pose, faces, meta) -> None:
    dst.mkdir(parents=True)
    np.save(dst / "vertices.npy", verts.astype(np.float32))
    np.save(dst / "identity.npy", np.asarray(identity, dtype=np.int32))
    np.save(dst / "pose.npy", np.asarray(pose, dtype=np.int32))
    np.save(dst / "faces.npy", np.asarray(faces, dtype=np.int32))
    (dst / "meta.json").write_text(json.dumps(meta, indent=1, sort_keys=True))


def _remove_stale(out: Path) -> None:
    """The hidden folders that an earlier make-dataset of ``out`` left when it was killed (its
    process is gone): ".OUT.tmp-PID" and ".OUT.old-PID"."""
    for kind in ("tmp", "old"):
        for stale in out.parent.glob(f".{out.name}.{kind}-*"):
            pid = stale.name.rsplit("-", 1)[-1]
            if pid.isdigit() and not _alive(int(pid)):
                shutil.rmtree(stale, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def make_dataset(
    out: str | Path,
    identities: int = 24,
    poses: int = 32,
    weak_identities: int = 64,
    weak_poses_per_identity: int = 16,
    seed: int = 0,
    test_identities: int | None = None,
    test_poses: int | None = None,
    extreme_identities: int = 4,
    dressed_identities: int = 4,
    motion_frames: int = 16,
    overwrite: bool = False,
    progress: bool = True,
    pose_set: str = "families",
    wide_identities: float = 0.0,
    girdle: float = 0.0,
    dressed: float = 0.0,
    free_turns: float = 0.0,
) -> Path:
    """Generate ExtAnny into the folder ``out``, atomically: it is built beside ``out`` under a
    hidden temporary name and renamed into place only once complete, so a failure or Ctrl-C leaves
    nothing.

    pose_set: the labelled poses (see ``_labelled_poses``). wide_identities: the share of the
    labelled identities drawn by ``synth.sample_wide_identity`` (the first ones; which are held out
    is drawn later, as for the others). girdle: the share of the labelled poses (not the rest
    pose) whose shoulder girdle moves (``poses.with_girdle``), drawn from a generator of its own
    (a set with girdle=0 is the set made before the girdle existed; a girdle that makes a pose
    intersect re-samples it from the main generator, so the draws after it differ). dressed: the
    share of the labelled identities that wear a garment layer (one of ``synth.GARMENTS``, or two),
    drawn from a generator of its own (dressed=0 is the set made before; the poses are those of
    the set without garments, whose bodies are checked for self-intersection), so that a network
    trains on clothed bodies as pose sources, targets and truths. The held-out identities are
    among those dressed: such a set is for training. free_turns: the share of the labelled poses
    given turns that the anatomical ones hold still (``poses.with_free_turns``: a foot about the
    vertical, an arm bone about its length), from a generator of its own, as for the girdle.

    The same arguments give byte-identical files. Returns ``out``.
    """
    from . import synth

    out = Path(out)
    if identities < 2 or poses < 2:
        raise ValueError(
            "the labelled part needs at least 2 identities and 2 poses (one test, one train)"
        )
    if (
        min(
            weak_identities,
            weak_poses_per_identity,
            extreme_identities,
            dressed_identities,
            motion_frames,
        )
        < 0
    ):
        raise ValueError("counts must not be negative")
    if pose_set not in POSE_SETS:
        raise ValueError(f"unknown pose set {pose_set!r}; known: {', '.join(POSE_SETS)}")
    if not 0.0 <= wide_identities <= 1.0:
        raise ValueError(f"wide_identities is a share, in [0, 1]: got {wide_identities}")
    if not 0.0 <= girdle <= 1.0:
        raise ValueError(f"girdle is a share, in [0, 1]: got {girdle}")
    if not 0.0 <= dressed <= 1.0:
        raise ValueError(f"dressed is a share, in [0, 1]: got {dressed}")
    if not 0.0 <= free_turns <= 1.0:
        raise ValueError(f"free_turns is a share, in [0, 1]: got {free_turns}")
    if out.exists() and not overwrite:
        raise FileExistsError(
            f"{out} already exists; pass overwrite=True (--overwrite) to replace it"
        )
    n_ti = test_identities if test_identities is not None else max(1, round(identities * 4 / 21))
    n_tp = test_poses if test_poses is not None else max(1, round(poses * 4 / 27))
    if not (0 < n_ti < identities and 0 < n_tp < poses - 1):
        raise ValueError(
            f"need 0 < test identities ({n_ti}) < identities ({identities}) and "
            f"0 < test poses ({n_tp}) < poses - 1 ({poses - 1}; pose 0 is the rest pose)"
        )

    rng = np.random.default_rng(seed)
    body = synth.BodyModel()
    check = synth.CollisionCheck(body.template)
    labels = body.lc_labels
    faces = body.template.faces.astype(np.int32)
    stats = {"rejected_labelled_poses": 0, "rejected_weak_poses": 0}
    total = identities * poses + weak_identities * weak_poses_per_identity
    total += (extreme_identities + dressed_identities) * (n_tp + 1) + n_ti * (1 + 2 * motion_frames)
    _remove_stale(out)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    bar = _Progress(total, progress, "ExtAnny")
    try:
        n_wide = int(round(wide_identities * identities))
        lab_ids = [
            synth.sample_wide_identity(rng, labels)
            if k < n_wide
            else synth.sample_identity(rng, labels)
            for k in range(identities)
        ]
        if dressed > 0:
            _dress(lab_ids, dressed, np.random.default_rng([seed, 19]))
        lab_poses = _labelled_poses(rng, poses, pose_set, list(body.model.bone_labels))
        girdle_rng = np.random.default_rng([seed, 15]) if girdle > 0 else None
        lab_poses = _moved_share(lab_poses, girdle, girdle_rng, _girdled)
        free_rng = np.random.default_rng([seed, 23]) if free_turns > 0 else None
        lab_poses = _moved_share(lab_poses, free_turns, free_rng, _freed)
        lab_verts, lab_poses = _grid(
            body, check, lab_ids, lab_poses, rng, bar, stats, girdle_rng, free_rng
        )
        lab_identity = np.repeat(np.arange(identities), poses)
        lab_pose = np.tile(np.arange(poses), identities)

        weak_ids = [synth.sample_identity(rng, labels) for _ in range(weak_identities)]
        weak_poses = [
            [synth.sample_pose(rng) for _ in range(weak_poses_per_identity)] for _ in weak_ids
        ]
        weak_poses = [[(f, _round_pose(p)) for f, p in row] for row in weak_poses]
        flat_ids = [i for i, row in zip(weak_ids, weak_poses, strict=True) for _ in row]
        flat_poses = [fp for row in weak_poses for fp in row]
        weak_verts = body.generate(flat_ids, [p for _, p in flat_poses])
        bar.update(len(weak_verts))
        bad = np.flatnonzero(check.depth(weak_verts) > MAX_PENETRATION_M)
        for attempt in range(MAX_TRIES):
            if not len(bad):
                break
            stats["rejected_weak_poses"] += len(bad)
            for k in bad:
                flat_poses[k] = _resample(rng, flat_poses[k][0], attempt)
            weak_verts[bad] = body.generate(
                [flat_ids[k] for k in bad], [flat_poses[k][1] for k in bad]
            )
            bad = bad[check.depth(weak_verts[bad]) > MAX_PENETRATION_M]
        _still_bad(len(bad), "weak meshes")

        perm = rng.permutation(identities)
        test_id = np.sort(perm[:n_ti])
        test_pose = np.sort(1 + rng.permutation(poses - 1)[:n_tp])
        if pose_set == "hard":  # every validation family and MPFB's poses held out
            test_pose = np.arange(1, n_tp + 1)
        is_tid = np.isin(lab_identity, test_id)
        is_tpose = np.isin(lab_pose, test_pose)
        n_lab = len(lab_verts)
        splits = {
            "train": np.concatenate(
                [np.flatnonzero(~is_tid & ~is_tpose), n_lab + np.arange(len(weak_verts))]
            ),
            "pose_test": np.flatnonzero(is_tid & is_tpose),
            "id_test": np.flatnonzero(is_tid & ~is_tpose),
            # seen identities in unseen poses: never trained on
            "unused": np.flatnonzero(~is_tid & is_tpose),
        }
        ood_poses = [lab_poses[0]] + [lab_poses[k] for k in test_pose]
        meta = {
            "generator": GENERATOR,
            "anny_version": body.anny_version,
            "seed": seed,
            "arguments": {
                "identities": identities,
                "poses": poses,
                "weak_identities": weak_identities,
                "weak_poses_per_identity": weak_poses_per_identity,
                "test_identities": n_ti,
                "test_poses": n_tp,
                "extreme_identities": extreme_identities,
                "dressed_identities": dressed_identities,
                "motion_frames": motion_frames,
                "pose_set": pose_set,
                "wide_identities": wide_identities,
            }
            | ({"girdle": girdle} if girdle else {})
            | ({"dressed": dressed} if dressed else {})
            | ({"free_turns": free_turns} if free_turns else {}),
            "units": "metres; Z up, facing -Y, pelvis (root bone head) at the origin",
            "pose_dofs": "anatomical joint angles in degrees, see nit_addon/poses.py",
            "identities": [i.to_json() for i in lab_ids + weak_ids],
            "labelled_identities": identities,
            "poses": [_pose_json(f, p) for f, p in lab_poses],
            "weak_poses": [
                {"identity": identities + n // weak_poses_per_identity, "family": f, "dofs": p}
                for n, (f, p) in enumerate(flat_poses)
            ],
            "splits": {k: v.tolist() for k, v in splits.items()},
            "test_identities": test_id.tolist(),
            "test_poses": test_pose.tolist(),
            "rejections": stats,
            "max_penetration_m": MAX_PENETRATION_M,
        }
        weak_identity = np.repeat(identities + np.arange(weak_identities), weak_poses_per_identity)
        _write_set(
            tmp,
            np.concatenate([lab_verts, weak_verts]),
            np.concatenate([lab_identity, weak_identity]),
            np.concatenate([lab_pose, -np.ones(len(weak_verts))]),
            faces,
            meta,
        )

        for name, n_ids in (("extreme", extreme_identities), ("dressed", dressed_identities)):
            if not n_ids:
                continue
            if name == "extreme":
                ids = [synth.sample_extreme_identity(rng, labels) for _ in range(n_ids)]
            else:
                ids = [synth.sample_identity(rng, labels, extreme_rate=0.0) for _ in range(n_ids)]
                for k, ident in enumerate(ids):
                    extra = synth.GARMENTS[
                        (k + 1 + rng.integers(len(synth.GARMENTS) - 1)) % len(synth.GARMENTS)
                    ]
                    ident.garments = tuple(sorted({synth.GARMENTS[k % len(synth.GARMENTS)], extra}))
                    ident.kind = "dressed"
            v = body.generate(
                [i for i in ids for _ in ood_poses], [p for _ in ids for _, p in ood_poses]
            )
            bar.update(len(v))
            sub_meta = {
                "generator": GENERATOR,
                "anny_version": body.anny_version,
                "seed": seed,
                "set": name,
                "identities": [i.to_json() for i in ids],
                "poses": [
                    _pose_json(f, p) | {"parent_pose": int(k)}
                    for (f, p), k in zip(ood_poses, [0, *test_pose.tolist()], strict=True)
                ],
                "note": "pose 0 is the rest pose; the others are the parent dataset's test poses",
                "splits": {"test": list(range(len(v)))},
            }
            _write_set(
                tmp / name,
                v,
                np.repeat(np.arange(n_ids), len(ood_poses)),
                np.tile(np.arange(len(ood_poses)), n_ids),
                faces,
                sub_meta,
            )
        if motion_frames:
            # the held-out labelled identities through a walk and a run cycle: exact ground truth
            # for every frame, for accuracy and temporal jitter of animation retargeting
            seqs = [
                (
                    fam,
                    [
                        _round_pose(
                            P.family_pose(
                                fam, rng, strength=0.8, phase=2 * np.pi * k / motion_frames
                            )
                        )
                        for k in range(motion_frames)
                    ],
                )
                for fam in ("walk", "run")
            ]
            frames = [("rest", dict(REST_POSE))] + [(fam, p) for fam, ps in seqs for p in ps]
            ids = [lab_ids[i] for i in test_id]
            v = body.generate([i for i in ids for _ in frames], [p for _ in ids for _, p in frames])
            bar.update(len(v))
            sub_meta = {
                "generator": GENERATOR,
                "anny_version": body.anny_version,
                "seed": seed,
                "set": "motion",
                "identities": [i.to_json() for i in ids],
                "parent_identities": test_id.tolist(),
                "poses": [{"family": f, "dofs": p} for f, p in frames],
                "sequences": [
                    {
                        "family": fam,
                        "poses": list(range(1 + n * motion_frames, 1 + (n + 1) * motion_frames)),
                    }
                    for n, (fam, _) in enumerate(seqs)
                ],
                "note": "pose 0 is the rest pose; each sequence is one gait cycle",
                "splits": {"test": list(range(len(v)))},
            }
            _write_set(
                tmp / "motion",
                v,
                np.repeat(np.arange(len(ids)), len(frames)),
                np.tile(np.arange(len(frames)), len(ids)),
                faces,
                sub_meta,
            )
        bar.close()
        if out.exists():
            old = out.parent / f".{out.name}.old-{os.getpid()}"
            out.rename(old)
            tmp.rename(out)
            shutil.rmtree(old)
        else:
            tmp.rename(out)
    finally:
        bar.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return out
