"""MPFB's own walk cycle, posed through MPFB's IK in Blender, as a held-out check (issue 15).

anny ships the walk cycle that MPFB's makers animated (``data/mpfb2/walkcycles``): keys for IK
targets (feet, knees, hands, elbows) and a few FK bones, on MPFB's default rig without toes. Issue
15 keeps its frames for held-out checks, so no training or validation set holds them. Here:

1. The real MPFB extension (``../shared/clients``) makes its default human in the bpy wheel, adds
   the standard rig and its IK helpers (MPFB's own operators, default settings), and keys the
   cycle's values on them (the IK targets' moves scaled by this human's leg and arm lengths
   against the cycle's). For each frame every deforming bone's resulting turn is read in its own
   rest frame (``convert_space`` to LOCAL), as MPFB's FK pose files store a pose.
2. Those turns pose anny bodies exactly (``poses.BonePose``): 6 regular and 3 extreme identities
   drawn afresh (seed 2027), each in 9 frames (0, 5, ..., 40) and at rest.
3. 27 triplets (three a frame, source and target drawn at random among the 9): the target at rest
   in the source's frame, scored after rigid alignment and without it on the source's floor (the
   truth stood on it), for the default transfer, one network pass and the prior.

    python benchmarks/walk_cycle.py [MPFB_ZIP=../shared/clients/mpfb-2.0.17.zip]

Needs bpy, anny (the ``train`` extra) and MPFB's zip; about a minute.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FRAMES = tuple(range(0, 41, 5))
SEED = 2027


def walk_turns(mpfb_zip: Path) -> dict[int, dict[str, list[float]]]:
    """frame -> {bone: XYZ Euler radians in its rest frame} for MPFB's walk cycle through its IK."""
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="nit-walk-"))
    import bpy

    from nit_addon.lab.mpfb_poses import deforming, key_walk_cycle, local_turns

    r = bpy.ops.extensions.package_install_files(
        filepath=str(mpfb_zip), repo="user_default", enable_on_install=True
    )
    assert r == {"FINISHED"}, r
    assert bpy.ops.mpfb.create_human() == {"FINISHED"}
    assert bpy.ops.mpfb.add_standard_rig() == {"FINISHED"}
    rig = bpy.context.active_object
    bones = deforming(rig)
    assert bpy.ops.mpfb.add_helpers() == {"FINISHED"}
    key_walk_cycle(rig)
    out = {}
    for f in FRAMES:
        bpy.context.scene.frame_set(f)
        out[f] = local_turns(rig, bones)
    return out


def main() -> None:
    import nit_addon as nit
    from nit_addon.geometry import per_vertex_error_mm
    from nit_addon.lab import poses as P
    from nit_addon.lab.dataset import REST_POSE
    from nit_addon.lab.synth import BodyModel, sample_extreme_identity, sample_identity

    mpfb_zip = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT.parent / "shared" / "clients"
    if mpfb_zip.is_dir():
        mpfb_zip = mpfb_zip / "mpfb-2.0.17.zip"
    if not mpfb_zip.is_file():
        sys.exit(f"MPFB's zip is not at {mpfb_zip}: give its path")
    turns = walk_turns(mpfb_zip)
    body = BodyModel()
    known = set(body.model.bone_labels)
    frames = []
    for f in FRAMES:
        missing = sorted(set(turns[f]) - known)
        if missing:
            sys.exit(f"the walk turns bones anny does not have: {missing}")
        frames.append(
            P.BonePose(f"mpfb2/walkcycles frame {f}", {k: tuple(v) for k, v in turns[f].items()})
        )
    rng = np.random.default_rng(SEED)
    ids = [sample_identity(rng, body.lc_labels, extreme_rate=0.0) for _ in range(6)]
    ids += [sample_extreme_identity(rng, body.lc_labels) for _ in range(3)]
    posed = body.generate([i for i in ids for _ in frames], [p for _ in ids for p in frames])
    posed = posed.reshape(len(ids), len(frames), -1, 3).astype(np.float64)
    rest = body.generate(ids, [dict(REST_POSE) for _ in ids])
    model = nit.load_model()
    methods = {
        "default": {},
        "one pass": {"refine": False, "finetune_steps": 0},
        "prior": {"method": "prior"},
    }
    rows = {m: [] for m in methods}
    kinds = []
    for k in range(len(frames)):
        for _ in range(3):
            a, b = rng.choice(len(ids), 2, replace=False)
            src, truth = posed[a, k], posed[b, k]
            floored = truth.copy()
            floored[:, 2] += src[:, 2].min() - truth[:, 2].min()
            kinds.append(ids[b].kind)
            for m, kw in methods.items():
                out = np.asarray(nit.transfer(src, rest[b], model=model, **kw), dtype=np.float64)
                rows[m].append(
                    (
                        per_vertex_error_mm(out, truth).mean(),
                        per_vertex_error_mm(out, floored, align=False).mean(),
                    )
                )
    extreme = np.array([k == "extreme" for k in kinds])
    print(f"MPFB's walk cycle through its IK: {len(kinds)} triplets, frames {FRAMES}")
    print("method      aligned mm (regular / extreme targets, max)   unaligned mm   gap")
    for m, v in rows.items():
        v = np.array(v)
        al, un = v[:, 0], v[:, 1]
        print(
            f"{m:10s} {al.mean():6.2f} ({al[~extreme].mean():.2f} / {al[extreme].mean():.2f},"
            f" {al.max():.1f}) {un.mean():22.2f} {un.mean() - al.mean():+7.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
