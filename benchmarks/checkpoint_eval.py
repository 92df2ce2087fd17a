"""Feed-forward error of a training run's latest checkpoint on the same 40 triplets per set as
`nit evaluate --max-triplets 40`: a quick look at a run in progress (about 30 s).

    python benchmarks/checkpoint_eval.py RUN_FOLDER_NAME pose-test id-test     # e.g. nit-v3
"""

import json
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main() -> None:
    from nit_addon import new_model
    from nit_addon.lab.dataset import load_dataset
    from nit_addon.lab.evaluate import evaluate, network_methods, triplets
    from nit_addon.lab.train import TrainConfig

    run, sets = sys.argv[1], sys.argv[2:] or ["pose-test", "id-test"]
    cfg = TrainConfig.from_dict(json.load(open(f"runs/{run}/config.json")))
    ck = torch.load(f"runs/{run}/checkpoint.pt", weights_only=True)
    model = new_model(cfg.model)
    model.load_state_dict(ck["model"])
    model.eval().requires_grad_(False)
    ds = load_dataset("data/extanny")
    methods = {"ff": network_methods(model)["NIT feed-forward"]}
    out = {"run": run, "step": int(ck["global_step"])}
    for name in sets:
        r = evaluate(triplets(ds, name, 40), methods)["ff"]
        out[name] = {"mean_mm": round(r["mean_mm"], 2), "median_mm": round(r["median_mm"], 2)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
