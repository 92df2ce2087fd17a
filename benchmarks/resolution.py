"""The resolution comparison of issue 3: the shipped network's level-1 prediction carried to 13,718
vertices two ways, on the same test triplets. Prints a markdown table and writes JSON.

    python benchmarks/resolution.py [--dataset data/extanny] [--max-triplets 40] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--dataset", default="data/extanny")
    p.add_argument("--max-triplets", type=int, default=40)
    p.add_argument("--json")
    a = p.parse_args()
    from nit_addon import load_model, transfer
    from nit_addon.lab.dataset import load_dataset
    from nit_addon.lab.evaluate import evaluate, markdown_table, triplets
    from nit_addon.lab.upsample import LaplacianUpsampler

    ds, model, up = load_dataset(a.dataset), load_model(), LaplacianUpsampler()

    def ours(ident):
        return lambda src, _rest: transfer(src, ident, finetune_steps=0, model=model, refine=False)

    def paper(ident):
        return lambda src, _rest: up(
            transfer(src, ident, finetune_steps=0, model=model, refine=False)[up.kept], ident
        )

    methods = {
        "barycentric offsets on the full-resolution prior (shipped)": ours,
        "paper: level-1 vertices + identity's local Laplacian coordinates": paper,
    }
    by_set = {
        s: evaluate(triplets(ds, s, a.max_triplets), methods) for s in ("pose-test", "id-test")
    }
    print(markdown_table(by_set))
    # the ceiling of any level-1 prediction: the true residual over the prior at the 2,297 level-1
    # vertices, carried up by the shipped barycentric up-sampling. What a full-resolution last
    # decoder stage could gain over it is bounded by this figure.
    import numpy as np

    from nit_addon.geometry import per_vertex_error_mm
    from nit_addon.prior import RotationPrior
    from nit_addon.template import load_template

    t = load_template()
    kept, upm = t.levels[1].down.indices, t.levels[1].up.astype(np.float64)
    ceiling = {}
    for s in ("pose-test", "id-test"):
        errs, priors = [], {}
        for c in triplets(ds, s, a.max_triplets):
            prior = priors.setdefault(c.identity_key, RotationPrior(c.identity))
            base = prior.pose_like(c.source)
            errs.append(per_vertex_error_mm(base + upm @ (c.truth - base)[kept], c.truth).mean())
        ceiling[s] = float(np.mean(errs))
        print(
            f"{s}: ideal level-1 offsets on the prior, barycentric up-sampling: {ceiling[s]:.2f} mm"
        )
    if a.json:
        slim = {
            s: {m: {k: v for k, v in r.items() if k != "per_vertex_mm"} for m, r in res.items()}
            for s, res in by_set.items()
        }
        slim["ideal level-1 offsets (mean mm)"] = ceiling
        with open(a.json, "w") as f:
            json.dump(slim, f, indent=1)


if __name__ == "__main__":
    main()
