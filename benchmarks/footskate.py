"""Feet over a clip: foot-skate and the lowest point, for a walk and a run that plant their feet.

ExtAnny's motion set holds one walk and one run cycle (16 frames each) of five identities, posed in
place (the pelvis at the origin, as anny poses). A real walk plants its feet: the clip here is three
cycles of one identity with the body moved, frame by frame, so that the foot nearer the floor stays
where it was, then turned and moved in the scene. That clip is retargeted onto another identity
(``transfer_sequence``'s defaults) and measured:
- foot-skate, mm a frame: the horizontal move of a foot on the frames where the source holds it
  still (moving under 2 mm, within 20 mm of its floor), the source's own beside the result's;
- the error per frame after rigid alignment against the other identity in the same poses (mm;
  the truth would plant its own, longer or shorter, steps, so the unaligned error means little
  here).

    python benchmarks/footskate.py [DATASET=data/extanny] [PAIRS=4]
"""

from __future__ import annotations

import sys

import numpy as np

PLANTED_MM, NEAR_FLOOR_MM = 2.0, 20.0


def feet(clip: np.ndarray):
    """(T, 2, 2) each foot's centroid over the floor, and (T, 2) its lowest height, metres."""
    from nit_addon.template import load_template

    t = load_template()
    idx = [np.flatnonzero(t.part_labels == t.part_names.index(n)) for n in ("foot.L", "foot.R")]
    xy = np.stack([clip[:, i, :2].mean(1) for i in idx], 1)
    low = np.stack([clip[:, i, 2].min(1) for i in idx], 1)
    return xy, low


def planted_walk(cycle: np.ndarray, repeats: int = 3) -> np.ndarray:
    """The in-place cycle repeated and moved frame by frame so that the foot lower at each frame
    stays where it was at the frame before."""
    clip = np.concatenate([cycle] * repeats).astype(np.float64)
    xy, low = feet(clip)
    shift = np.zeros((len(clip), 2))
    for k in range(1, len(clip)):
        s = int(np.argmin(low[k]))
        shift[k] = shift[k - 1] - (xy[k, s] - xy[k - 1, s])
    clip[:, :, :2] += shift[:, None, :]
    return clip


def skate_mm(src: np.ndarray, out: np.ndarray) -> tuple[float, float, int]:
    """(the source's, the result's) mean horizontal foot move over the source's planted foot-frames,
    mm a frame, and how many."""
    sxy, slow = feet(src)
    oxy, _ = feet(out)
    smove = 1000 * np.linalg.norm(np.diff(sxy, axis=0), axis=-1)  # (T-1, 2)
    omove = 1000 * np.linalg.norm(np.diff(oxy, axis=0), axis=-1)
    floor = src[:, :, 2].min(1)[:, None]
    near = 1000 * (slow - floor) < NEAR_FLOOR_MM
    planted = (smove < PLANTED_MM) & near[1:] & near[:-1]
    return float(smove[planted].mean()), float(omove[planted].mean()), int(planted.sum())


def main() -> None:
    import nit_addon as nit
    from nit_addon.geometry import mean_vertex_error_mm
    from nit_addon.lab.dataset import load_dataset
    from nit_addon.placement import rot_z

    ds = load_dataset((sys.argv[1] if len(sys.argv) > 1 else "data/extanny") + "/motion")
    n_pairs = int(sys.argv[2]) if len(sys.argv) > 2 else 4
    n_ids = len(ds.meta["identities"])
    model = nit.load_model()
    turn, move = rot_z(0.7), np.array([1.5, -2.0, 0.3])
    print(
        "clip  source -> identity   skate mm/frame (source / result, frames)   lowest point off"
        " mm (mean / max)   aligned mm   ms a frame"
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
            err = mean_vertex_error_mm(out, truth).mean()
            print(
                f"{seq['family']:5s} {a} -> {b} {s_src:25.2f} / {s_out:5.2f} ({n:3d}){err:18.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
