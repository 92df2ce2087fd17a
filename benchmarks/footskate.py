"""Feet over a clip: foot-skate and the lowest point, for a walk and a run that plant their feet.

ExtAnny's motion set holds one walk and one run cycle (16 frames each) of five identities, posed in
place (the pelvis at the origin, as anny poses). A real walk plants its feet: the clip here is three
cycles of one identity with the body moved, frame by frame, so that the foot nearer the floor stays
where it was, then turned and moved in the scene. That clip is retargeted onto another identity
(``transfer_sequence``'s defaults) and measured:
- foot-skate, mm a frame: the horizontal move of a foot on the frames where the source holds it
  still (moving under 2 mm, within 20 mm of its floor where it arrives), the source's own beside
  the result's;
- the error per frame after rigid alignment against the other identity in the same poses (mm;
  the truth would plant its own, longer or shorter, steps, so the unaligned error means little
  here).

    python benchmarks/footskate.py [DATASET=data/extanny] [PAIRS=4]
"""

from __future__ import annotations

import sys

import numpy as np

PLANTED_MM, NEAR_FLOOR_MM = 2.0, 20.0


def skate_mm(src, out, planted_mm=PLANTED_MM, near_mm=NEAR_FLOOR_MM) -> tuple[float, float, int]:
    """(the source's, the result's) mean horizontal foot move over the source's planted foot-frames
    (moving under ``planted_mm``, within ``near_mm`` of the floor), mm a frame, and how many."""
    from nit_addon.placement import feet

    sxy, slow = feet(src)
    oxy, _ = feet(out)
    smove = 1000 * np.linalg.norm(np.diff(sxy, axis=0), axis=-1)  # (T-1, 2)
    omove = 1000 * np.linalg.norm(np.diff(oxy, axis=0), axis=-1)
    floor = src[:, :, 2].min(1)[:, None]
    near = 1000 * (slow - floor) < near_mm
    planted = (smove < planted_mm) & near[1:]
    return float(smove[planted].mean()), float(omove[planted].mean()), int(planted.sum())


def main() -> None:
    import nit_addon as nit
    from nit_addon.geometry import mean_vertex_error_mm
    from nit_addon.lab.dataset import load_dataset
    from nit_addon.lab.poses import planted_walk
    from nit_addon.placement import rot_z

    ds = load_dataset((sys.argv[1] if len(sys.argv) > 1 else "data/extanny") + "/motion")
    n_pairs = int(sys.argv[2]) if len(sys.argv) > 2 else 4
    n_ids = len(ds.meta["identities"])
    model = nit.load_model()
    turn, move = rot_z(0.7), np.array([1.5, -2.0, 0.3])
    print(
        "clip  source -> identity   skate mm a frame, source / result (foot-frames): held (under"
        " 2 mm, within 20 mm)   slow (under 8 mm, within 40 mm)   aligned mm"
    )
    for seq in ds.meta["sequences"]:
        for p in range(n_pairs):
            a, b = p % n_ids, (p + 1 + p // n_ids) % n_ids
            cyc_a = np.stack([ds.vertices[ds.find(a, q)] for q in seq["poses"]])
            cyc_b = np.stack([ds.vertices[ds.find(b, q)] for q in seq["poses"]]).astype(np.float64)
            src = planted_walk(cyc_a) @ turn.T + move
            truth = np.concatenate([cyc_b] * 3)
            out = nit.transfer_sequence(
                src.astype(np.float32), ds.vertices[ds.find(b, 0)], model=model
            ).astype(np.float64)
            s_src, s_out, n = skate_mm(src, out)
            l_src, l_out, m = skate_mm(src, out, 8.0, 40.0)
            err = mean_vertex_error_mm(out, truth).mean()
            print(
                f"{seq['family']:5s} {a} -> {b} {s_src:25.2f} / {s_out:5.2f} ({n:3d})"
                f"{l_src:25.2f} / {l_out:5.2f} ({m:3d}){err:18.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
