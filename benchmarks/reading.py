"""How well weights read a posed body at rest (the reverse question that the rig route and the
unposing of a posed identity ask), and what that does to the result, on the validation sets of
``refine_gate.py`` (which share no body with any test set):

- reading: each triplet's source read at rest (``refine.read_at_rest``) against the source's own
  true rest body, mean mm after a rigid alignment;
- one pass: the network's single answer, aligned;
- default: ``transfer()``'s default, aligned, and without alignment against the truth stood on the
  source's floor (``ground="contact"``; as ``ground.py`` scores it), and the gap between the two.

No set's body is in the training data of nit-v7, the run that trained on the reverse question
(the seed-2 set); the "validation" set's identities are those nit-v1 and nit-v3 trained on.

    python benchmarks/reading.py [--max-triplets 20] [WEIGHTS ...]   (default: the shipped weights)
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from refine_gate import VALIDATION_SETS  # noqa: E402


def main() -> None:
    import numpy as np

    import nit_addon as nit
    from nit_addon.geometry import mean_vertex_error_mm, per_vertex_error_mm
    from nit_addon.lab.dataset import load_dataset
    from nit_addon.lab.evaluate import triplets
    from nit_addon.placement import to_canonical
    from nit_addon.refine import read_at_rest

    p = argparse.ArgumentParser()
    p.add_argument("weights", nargs="*", default=[None])
    p.add_argument("--dataset", default="data/extanny")
    p.add_argument("--max-triplets", type=int, default=20)
    a = p.parse_args()
    cases = {}
    for name in VALIDATION_SETS:
        path, which = name.rsplit(":", 1) if ":" in name else (a.dataset, name)
        cases[name] = triplets(load_dataset(path), which, a.max_triplets)
    print("| weights | set | reading | one pass | default | default, unaligned | gap |")
    print("|---|---|---|---|---|---|---|")
    for w in a.weights:
        model = nit.load_model(w)
        rows = []
        for name, cs in cases.items():
            read, one, full, un = [], [], [], []
            for c in cs:
                src = np.asarray(c.source, dtype=np.float64)
                truth = np.asarray(c.truth, dtype=np.float64)
                rest = read_at_rest(model, to_canonical(src)[0])
                read.append(mean_vertex_error_mm(rest, np.asarray(c.source_rest, np.float64)))
                single = nit.transfer(src, c.identity, refine=False, model=model)
                one.append(mean_vertex_error_mm(single, truth))
                out = nit.transfer(src, c.identity, model=model)
                full.append(mean_vertex_error_mm(out, truth))
                floored = truth.copy()
                floored[:, 2] += src[:, 2].min() - truth[:, 2].min()
                un.append(per_vertex_error_mm(out, floored, align=False).mean())
            row = [float(np.mean(x)) for x in (read, one, full, un)]
            rows.append(row + [row[3] - row[2]])
            print(
                f"| {w or 'shipped'} | {name} | " + " | ".join(f"{x:.2f}" for x in rows[-1]) + " |",
                flush=True,
            )
        mean = np.mean(rows, axis=0)
        print(f"| {w or 'shipped'} | mean | " + " | ".join(f"{x:.2f}" for x in mean) + " |")


if __name__ == "__main__":
    main()
