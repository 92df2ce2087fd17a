"""Fine-tuning with eq. 8 as written (reference = the identity as given) on the same 40 triplets per set
as `nit evaluate --max-triplets 40`; writes docs/eval_eq8.json.

    python benchmarks/finetune_eq8.py WEIGHTS
"""

from __future__ import annotations

import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main() -> None:
    import nit_addon.api as api
    from nit_addon.api import load_model, transfer
    from nit_addon.dataset import load_dataset
    from nit_addon.evaluate import evaluate, triplets
    from nit_addon.finetune import FinetuneConfig

    model, ds = load_model(sys.argv[1]), load_dataset("data/extanny")
    api.FinetuneConfig = lambda steps: FinetuneConfig(steps=steps, reference="identity")
    methods = {"eq8": lambda ident: (lambda src, rest: transfer(src, ident, finetune_steps=50, model=model,
                                                                        refine=False))}  # fmt: skip
    out = {}
    for name in sys.argv[2:] or ["pose-test", "id-test", "extreme", "dressed"]:
        r = evaluate(triplets(ds, name, 40), methods)["eq8"]
        out[name] = {k: r[k] for k in ("mean_mm", "median_mm", "pmd_e4", "per_family_mm")}
        print(name, round(r["mean_mm"], 2), round(r["median_mm"], 2), round(r["pmd_e4"], 2), flush=True)
    with open("docs/eval_eq8.json", "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
