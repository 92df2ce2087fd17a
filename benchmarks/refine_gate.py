"""How the refinement's gate and the rig route's share were chosen: the routes of
``refine.answers`` on validation triplets, then the consensus error for a grid of gate thresholds,
powers and largest shares, ungated and without the cycle, each with the rig route's share
RIG_WEIGHTS (0: the network's routes alone, as before the rig route). The choice is the lowest
mean over the validation sets, which share no body with any test set: the training identities of
data/extanny in its held-out poses ("validation"), the extreme identities of a separate small
ExtAnny, seed 11 ("data/extanny-val:extreme"), and the hard set's held-out and extreme identities
in its hard poses (data/extanny-hard, seed 13; all made by ``make data``). Their identities are at
rest, so this chooses GATE_REST_MM (the cycle's reverse question reads the neutral body),
RIG_WEIGHT and RIG_REST_SHARE. Test sets can be added as columns (to look after choosing, not to
choose).

    python benchmarks/refine_gate.py [--dataset data/extanny] [--max-triplets 200] [SET | PATH:SET
    ...]
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# the gate is chosen on these alone: the training identities in held-out poses, two sets of
# extreme identities, and the hard poses
VALIDATION_SETS = (
    "validation",
    "data/extanny-val:extreme",
    "data/extanny-hard:pose-test",
    "data/extanny-hard:extreme",
)
GATES_MM = (8.0, 12.0, 20.0)
POWERS = (1.0, 2.0)
MOSTS = (0.5, 0.7, 1.0)  # the cycle's largest share
RIG_WEIGHTS = (0.0, 1.0 / 3.0, 0.5, 0.6, 0.7, 0.8)  # the rig route's share (refine.RIG_WEIGHT)
REST_SHARES = (0.0, 0.5, 0.7, 1.0)  # its share from anny's own rest (refine.RIG_REST_SHARE)


def main() -> None:
    import numpy as np

    from nit_addon import load_model
    from nit_addon.geometry import mean_vertex_error_mm
    from nit_addon.lab.dataset import load_dataset
    from nit_addon.lab.evaluate import triplets
    from nit_addon.placement import to_canonical
    from nit_addon.prior import RotationPrior
    from nit_addon.refine import answers, cycle_weight, rig_route

    p = argparse.ArgumentParser()
    p.add_argument("sets", nargs="*", default=list(VALIDATION_SETS))
    p.add_argument("--dataset", default="data/extanny")
    p.add_argument("--max-triplets", type=int, default=200)
    a = p.parse_args()
    model = load_model()
    columns = {}
    for name in a.sets:
        path, which = name.rsplit(":", 1) if ":" in name else (a.dataset, name)
        routes, truths = [], []
        for c in triplets(load_dataset(path), which, a.max_triplets):
            src = to_canonical(np.asarray(c.source, dtype=np.float64))[0][None]
            ident = to_canonical(np.asarray(c.identity, dtype=np.float64))[0]
            prior = RotationPrior(ident)
            r = answers(model, src, ident, prior, prior.pose_like(src[0])[None])
            if r.skinned is None or not r.rig_fitted[0]:
                raise SystemExit(f"{name}: an identity not at rest, or a source the rig misses")
            rigs = [rig_route(r, share)[0] for share in REST_SHARES]
            routes.append([r.direct[0], r.mirrored[0], r.cycle[0], np.stack(rigs)])
            truths.append(np.asarray(c.truth, dtype=np.float64))
        direct, mirrored, cycle, rigs = (np.stack(r) for r in zip(*routes, strict=True))
        answer, truth = 0.5 * (direct + mirrored), np.stack(truths)

        def err(w, a_rig, rig, answer=answer, cycle=cycle, truth=truth):
            w = np.broadcast_to(w, len(truth))[:, None, None]
            network = (1 - w) * answer + w * cycle
            out = (1 - a_rig) * network + a_rig * rig
            return float(mean_vertex_error_mm(out, truth).mean())

        col = {}
        for k, share in enumerate(REST_SHARES):
            rig, from_rest = rigs[:, k], f", {share:g} of it from anny's rest"
            col[f"the rig route alone{from_rest}"] = err(0.0, 1.0, rig)
            for a_rig in RIG_WEIGHTS:
                rig_ = f", rig {a_rig:.2g}" + from_rest
                col[f"without the cycle{rig_}"] = err(0.0, a_rig, rig)
                for most in MOSTS:
                    col[f"ungated, w = {most:g}{rig_}"] = err(most, a_rig, rig)
                    for g in GATES_MM:
                        for pw in POWERS:
                            col[f"gate {g:g} mm, power {pw:g}, at most {most:g}{rig_}"] = err(
                                cycle_weight(answer, cycle, g, pw, most), a_rig, rig
                            )
        columns[name] = col
        print(f"{name}: {len(truth)} triplets", file=sys.stderr, flush=True)
    chosen_by = [n for n in columns if n in VALIDATION_SETS]
    print("| consensus | " + " | ".join(columns) + " | mean of the validation sets |")
    print("|---|" + "---|" * (len(columns) + 1))
    for row in next(iter(columns.values())):
        mean = np.mean([columns[n][row] for n in chosen_by]) if chosen_by else float("nan")
        print(
            f"| {row} | "
            + " | ".join(f"{col[row]:.2f}" for col in columns.values())
            + f" | {mean:.2f} |"
        )


if __name__ == "__main__":
    main()
