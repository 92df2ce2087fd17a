"""Where results stand: the lowest point and the error without rigid alignment, for the pelvis
placement and for feet-on-the-floor contact, on the same triplets as `nit evaluate
--max-triplets 40` (refined, no fine-tune).

ExtAnny places every body with its pelvis at the origin, so the truth is first stood on the
source's floor (its lowest point moved to the source's lowest point): the identity in the
source's pose on the same floor.

    python benchmarks/ground.py [DATASET=data/extanny]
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
    model = nit.load_model()
    print(
        "set        lowest point off (mm, pelvis: mean / max)   unaligned mean mm "
        "(pelvis / contact)   aligned mean mm"
    )
    for name in ("pose-test", "id-test", "extreme", "dressed"):
        low, un_p, un_c, al = [], [], [], []
        for c in triplets(ds, name, 40):
            src = np.asarray(c.source, dtype=np.float64)
            truth = np.asarray(c.truth, dtype=np.float64).copy()
            truth[:, 2] += src[:, 2].min() - truth[:, 2].min()  # on the source's floor
            out = nit.transfer(src, c.identity, finetune_steps=0, ground="pelvis", model=model)
            feet = out.astype(np.float64)
            feet[:, 2] += src[:, 2].min() - feet[:, 2].min()  # what ground="contact" does
            low.append(1000 * abs(out[:, 2].min() - truth[:, 2].min()))
            un_p.append(per_vertex_error_mm(out, truth, align=False).mean())
            un_c.append(per_vertex_error_mm(feet, truth, align=False).mean())
            al.append(per_vertex_error_mm(out, truth).mean())
        print(
            f"{name:10s} {np.mean(low):6.1f} / {np.max(low):5.1f}"
            f"{np.mean(un_p):30.1f} / {np.mean(un_c):5.1f}{np.mean(al):20.1f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
