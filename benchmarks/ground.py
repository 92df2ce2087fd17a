"""Where results stand: the lowest point and the error without rigid alignment, for both
placements, on the same triplets as `nit evaluate --max-triplets 40` (refined, no fine-tune).

ExtAnny places every body with its pelvis joint at the origin, turned as its pose says. Two truths
follow: the identity in the source's pose as anny places it (its pelvis on the source's: what
ground="pelvis" aims at), and that body stood on the source's floor, its lowest point moved to
the source's (what ground="contact", the default, aims at). A result is scored against the truth
its placement aims at, without any alignment, and after a rigid alignment for comparison.

    python benchmarks/ground.py [DATASET=data/extanny] [SETS=pose-test,id-test,extreme,dressed]
"""

from __future__ import annotations

import sys

import numpy as np


def main() -> None:
    import nit_addon as nit
    from nit_addon.geometry import per_vertex_error_mm
    from nit_addon.lab.dataset import load_dataset
    from nit_addon.lab.evaluate import triplets

    ds = load_dataset(sys.argv[1] if len(sys.argv) > 1 else "data/extanny")
    sets = (
        sys.argv[2].split(",")
        if len(sys.argv) > 2
        else ["pose-test", "id-test", "extreme", "dressed"]
    )
    model = nit.load_model()
    print(
        "set        pelvis: lowest point off (mean / max mm), unaligned mm   "
        "contact: unaligned mm   aligned mm"
    )
    for name in sets:
        low, un_p, un_c, al = [], [], [], []
        for c in triplets(ds, name, 40):
            src = np.asarray(c.source, dtype=np.float64)
            truth = np.asarray(c.truth, dtype=np.float64)
            floored = truth.copy()
            floored[:, 2] += src[:, 2].min() - truth[:, 2].min()  # on the source's floor
            pelvis = nit.transfer(src, c.identity, ground="pelvis", model=model)
            contact = nit.transfer(src, c.identity, ground="contact", model=model)
            low.append(1000 * abs(pelvis[:, 2].min() - truth[:, 2].min()))
            un_p.append(per_vertex_error_mm(pelvis, truth, align=False).mean())
            un_c.append(per_vertex_error_mm(contact, floored, align=False).mean())
            al.append(per_vertex_error_mm(contact, truth).mean())
        print(
            f"{name:10s} {np.mean(low):10.1f} / {np.max(low):5.1f} {np.mean(un_p):19.1f}"
            f"{np.mean(un_c):22.1f}{np.mean(al):14.1f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
