"""Fine-tuning against another reference than the default consensus, on the same 40 triplets per set
as `nit evaluate --max-triplets 40` (fine-tuned, not refined); writes docs/eval_ft_REFERENCE.json.
"identity" is eq. 8 as written (the identity target as given), "prior" compares with M_init.

    python benchmarks/finetune_reference.py identity|prior [WEIGHTS] [SET ...]
"""

from __future__ import annotations

import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main() -> None:
    from nit_addon import load_model, transfer
    from nit_addon.finetune import REFERENCES
    from nit_addon.lab.dataset import load_dataset
    from nit_addon.lab.evaluate import evaluate, triplets

    reference = sys.argv[1]
    if reference not in REFERENCES:
        raise SystemExit(f"reference must be one of {', '.join(REFERENCES)}")
    weights = sys.argv[2] if len(sys.argv) > 2 and sys.argv[2].endswith(".safetensors") else None
    sets = [a for a in sys.argv[2:] if not a.endswith(".safetensors")] or [
        "pose-test",
        "id-test",
        "extreme",
        "dressed",
    ]
    model, ds = load_model(weights), load_dataset("data/extanny")

    def tuned(ident):
        return lambda src, _: transfer(
            src, ident, finetune_steps=50, model=model, refine=False, finetune_reference=reference
        )

    methods = {"fine-tuned": tuned}
    out = {}
    for name in sets:
        res = evaluate(triplets(ds, name, 40), methods)
        out[name] = {
            m: {k: r[k] for k in ("mean_mm", "median_mm", "pmd_e4", "per_family_mm")}
            for m, r in res.items()
        }
        for m, r in res.items():
            print(
                name,
                m,
                round(r["mean_mm"], 2),
                round(r["median_mm"], 2),
                round(r["pmd_e4"], 2),
                flush=True,
            )
    with open(f"docs/eval_ft_{reference}.json", "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
