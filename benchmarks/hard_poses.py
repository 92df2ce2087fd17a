"""The hard validation set (issue 15): poses at the edges of the joint ranges on held-out and
extreme identities, scored per pose family and per body part, with an error sheet of the worst
families.

    python benchmarks/hard_poses.py                       # the shipped weights
    python benchmarks/hard_poses.py --weights W.safetensors
    python benchmarks/hard_poses.py --run runs/nit-v6      # a run's latest checkpoint
    python benchmarks/hard_poses.py --sheet docs/sheet_hard.png --json docs/eval_hard.json

The set is `data/extanny-hard` (`make data`): 8 regular identities (6 held out), 4 extreme ones, and
16 held-out poses: each of `poses.VALIDATION_FAMILIES` once (arms overhead by abduction and by
flexion, deep squat, kneeling upright, seiza, cross-legged, high kick, twist with a side bend, arms
folded, stride, sprint, lean back), the T-poses of MPFB's pose library (three rigs) and one random
pose; seed 13. The triplets are drawn evenly over the poses (4 of each for the held-out identities,
3 for the extreme ones). No training run reads it: the training sets are seeds 0, 1 and 2. Choices
are made on it; the README's test sets stay the judges.
"""

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _model(a):
    from nit_addon import load_model, new_model

    if not a.run:
        return load_model(a.weights)
    import torch

    from nit_addon.lab.train import TrainConfig

    cfg = TrainConfig.from_dict(json.load(open(os.path.join(a.run, "config.json"))))
    ck = torch.load(os.path.join(a.run, "checkpoint.pt"), weights_only=True)
    model = new_model(cfg.model)
    model.load_state_dict(ck["model"])
    print(f"{a.run}: step {int(ck['global_step'])}")
    return model.eval().requires_grad_(False)


def per_part(cases, out_errors, names) -> dict:
    """Mean error (mm) per body part over the cases."""
    from nit_addon.template import load_template

    t = load_template()
    err = np.stack(out_errors)  # (cases, V)
    return {
        t.part_names[p]: float(err[:, t.part_labels == p].mean()) for p in range(len(t.part_names))
    }


def even(cases: list, n_poses: int, per_pose: int, seed: int = 0) -> list:
    """per_pose cases of each of the n_poses held-out poses, drawn with a fixed seed: a family of
    m poses (the set's cases come in equal numbers per pose) gets m * per_pose."""
    fam = np.array([c.family for c in cases])
    rng = np.random.default_rng(seed)
    keep = []
    for f in dict.fromkeys(fam):
        idx = np.flatnonzero(fam == f)
        m = max(1, round(len(idx) * n_poses / len(cases)))
        keep += rng.choice(idx, min(len(idx), per_pose * m), replace=False).tolist()
    return [cases[i] for i in sorted(keep)]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dataset", default="data/extanny-hard")
    p.add_argument("--weights", help="NIT safetensors (default: the shipped weights)")
    p.add_argument("--run", help="a training run folder: its latest checkpoint")
    p.add_argument(
        "--per-pose",
        type=int,
        default=4,
        help="triplets of each held-out pose (extreme: 3/4 of it)",
    )
    p.add_argument(
        "--methods",
        default="prior,ff,refined",
        help="of prior, ff, refined, finetuned, finetuned+refined",
    )
    p.add_argument("--sheet", help="PNG: the worst families' cases coloured by error")
    p.add_argument("--json", help="write the figures here")
    a = p.parse_args()

    import torch

    torch.set_num_threads(int(os.environ.get("NIT_THREADS", "2")))
    from nit_addon.geometry import per_vertex_error_mm
    from nit_addon.lab.dataset import load_dataset
    from nit_addon.lab.evaluate import baseline_methods, network_methods, result_sheet, triplets

    model = _model(a)
    net = network_methods(model)
    every = {
        "prior": baseline_methods()["rotation prior"],
        "ff": net["NIT feed-forward"],
        "refined": net["NIT refined"],
        "finetuned": net["NIT fine-tuned (50 steps)"],  # a clip's default: once per identity
        "finetuned+refined": net["NIT fine-tuned (50 steps) + refined"],
    }
    methods = {m: every[m] for m in a.methods.split(",")}
    ds = load_dataset(a.dataset)
    report = {}
    for which, k in (("pose-test", a.per_pose), ("extreme", max(1, a.per_pose * 3 // 4))):
        cases = even(triplets(ds, which, 10**9), len(ds.meta["test_poses"]), k)
        report[which] = {}
        for name, factory in methods.items():
            errs, cache = [], {}
            for c in cases:
                if c.identity_key not in cache:
                    cache = {c.identity_key: factory(np.asarray(c.identity, dtype=np.float64))}
                out = cache[c.identity_key](np.asarray(c.source, np.float64), c.source_rest)
                errs.append(per_vertex_error_mm(out, np.asarray(c.truth)))
            fam = np.array([c.family for c in cases])
            means = np.array([e.mean() for e in errs])
            report[which][name] = {
                "mean_mm": round(float(means.mean()), 2),
                "triplets": len(cases),
                "per_family_mm": {
                    f: round(float(means[fam == f].mean()), 2) for f in sorted(set(fam))
                },
                "per_part_mm": {k: round(v, 2) for k, v in per_part(cases, errs, None).items()},
            }
            print(f"{which:9s} {name:9s} {means.mean():6.2f} mm ({len(cases)} triplets)")
        if a.sheet and which == "pose-test":
            last = list(methods)[-1]
            worst = sorted(report[which][last]["per_family_mm"].items(), key=lambda kv: -kv[1])[:3]
            pick = [c for f, _ in worst for c in cases if c.family == f][::2][:6]
            result_sheet(pick, methods, a.sheet, n=len(pick))
            print(f"wrote {a.sheet} (worst families: {', '.join(f for f, _ in worst)})")
    for which, by in report.items():
        names = list(by)
        fams = sorted(by[names[0]]["per_family_mm"])
        print(f"\n{which}: per family (mm), {' / '.join(names)}")
        for f in fams:
            print(f"  {f:20s} " + " / ".join(f"{by[m]['per_family_mm'][f]:5.1f}" for m in names))
        print(f"{which}: per part (mm), {' / '.join(names)}")
        for part in by[names[0]]["per_part_mm"]:
            print(
                f"  {part:20s} " + " / ".join(f"{by[m]['per_part_mm'][part]:5.1f}" for m in names)
            )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
