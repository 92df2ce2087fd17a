"""The `nit` command line."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def _make_dataset(a: argparse.Namespace) -> None:
    from .dataset import make_dataset

    t = time.time()
    out = make_dataset(a.out, identities=a.identities, poses=a.poses, weak_identities=a.weak_identities,
                       weak_poses_per_identity=a.weak_poses_per_identity, seed=a.seed,
                       test_identities=a.test_identities, test_poses=a.test_poses,
                       extreme_identities=a.extreme_identities, dressed_identities=a.dressed_identities,
                       overwrite=a.overwrite, progress=not a.quiet)  # fmt: skip
    n = a.identities * a.poses + a.weak_identities * a.weak_poses_per_identity
    dt = time.time() - t
    print(f"wrote {out}: {n} meshes (+ OOD sets) in {dt:.1f} s ({n / dt:.0f} bodies/s overall)")


def _preview_dataset(a: argparse.Namespace) -> None:
    from .preview import preview_dataset

    print(f"wrote {preview_dataset(a.dataset, a.output, max_identities=a.identities, max_poses=a.poses)}")


def _dataset_stats(a: argparse.Namespace) -> None:
    import json

    from .dataset import load_dataset
    from .evaluate import delta_loc_variation

    ds = load_dataset(a.dataset)
    stats = {"meshes": len(ds.vertices), "labelled": int((ds.pose >= 0).sum()),
             "identities": int(len(set(ds.identity.tolist()))), "rejections": ds.meta.get("rejections"),
             "delta_loc": delta_loc_variation(ds)}  # fmt: skip
    print(json.dumps(stats, indent=1))


def _evaluate(a: argparse.Namespace) -> None:
    import json

    from .dataset import load_dataset
    from .evaluate import baseline_methods, cumulative_plot, evaluate, markdown_table, result_sheet, triplets

    ds = load_dataset(a.dataset)
    sets = a.set or ["pose-test", "id-test", "extreme", "dressed"]
    by_set = {}
    for name in sets:
        cases = triplets(ds, name, max_triplets=a.max_triplets)
        by_set[name] = evaluate(cases, baseline_methods())
        for m, r in by_set[name].items():
            fam = ", ".join(f"{f} {e:.1f}" for f, e in r["per_family_mm"].items())
            print(f"{name:9s} {m:28s} mean {r['mean_mm']:6.1f} mm  median {r['median_mm']:5.1f}  "
                  f"PMD {r['pmd_e4']:6.1f}e-4  ({r['triplets']} triplets)  per family: {fam}")  # fmt: skip
        if a.plot:
            stem = Path(a.plot)
            path = stem if len(sets) == 1 else stem.with_name(f"{stem.stem}_{name}{stem.suffix}")
            cumulative_plot(by_set[name], path, title=f"ExtAnny {name}")
            print(f"wrote {path}")
        if a.sheet:
            stem = Path(a.sheet)
            path = stem if len(sets) == 1 else stem.with_name(f"{stem.stem}_{name}{stem.suffix}")
            methods = {k: v for k, v in baseline_methods().items() if k != "copy source"}
            result_sheet(cases, methods, path)
            print(f"wrote {path}")
    print(markdown_table(by_set))
    if a.json:
        slim = {s: {m: {k: v for k, v in r.items() if k != "per_vertex_mm"} for m, r in res.items()}
                for s, res in by_set.items()}  # fmt: skip
        Path(a.json).write_text(json.dumps(slim, indent=1))


def _bench(a: argparse.Namespace) -> None:
    from .bench import run

    run()


def _train(a: argparse.Namespace) -> None:
    import json

    from .train import TrainConfig, train

    d = json.loads(Path(a.config).read_text()) if a.config else {}
    for key in ("dataset", "epochs", "batch_size", "max_steps", "max_minutes", "seed", "labelled_fraction"):
        if getattr(a, key) is not None:
            d[key] = getattr(a, key)
    if a.base:
        d.setdefault("model", {})["base"] = a.base
    summary = train(TrainConfig.from_dict(d), a.out, progress=not a.quiet)
    print(json.dumps({k: v for k, v in summary.items() if k != "checksums"}))


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="nit", description="Neural Identity Transfer for human meshes")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("make-dataset", help="generate the ExtAnny synthetic dataset from anny")
    p.add_argument("out", type=Path, help="output folder (must not exist unless --overwrite)")
    p.add_argument("--identities", type=int, default=24, help="labelled identities (every one in every pose)")
    p.add_argument("--poses", type=int, default=32, help="labelled poses, pose 0 being the rest A-pose")
    p.add_argument("--weak-identities", type=int, default=64, help="identities with identity labels only")
    p.add_argument("--weak-poses-per-identity", type=int, default=16)
    p.add_argument("--test-identities", type=int, default=None, help="default: 4/21 of --identities")
    p.add_argument("--test-poses", type=int, default=None, help="default: 4/27 of --poses")
    p.add_argument("--extreme-identities", type=int, default=4)
    p.add_argument("--dressed-identities", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_make_dataset)

    p = sub.add_parser("preview-dataset", help="draw a contact sheet of a dataset")
    p.add_argument("dataset", type=Path)
    p.add_argument("-o", "--output", type=Path, required=True, help="PNG to write")
    p.add_argument("--identities", type=int, default=8)
    p.add_argument("--poses", type=int, default=10)
    p.set_defaults(func=_preview_dataset)

    p = sub.add_parser("evaluate", help="errors of the methods on the test sets (section 4 of the paper)")
    p.add_argument("--dataset", type=Path, default=Path("data/extanny"), help="an ExtAnny folder")
    p.add_argument("--set", action="append", choices=["pose-test", "id-test", "extreme", "dressed"],
                   help="repeat for several; default all")  # fmt: skip
    p.add_argument("--max-triplets", type=int, default=200)
    p.add_argument("--plot", type=Path, help="cumulative error curve PNG (one per set)")
    p.add_argument("--json", type=Path, help="write the figures as JSON")
    p.add_argument("--sheet", type=Path, help="PNG of results coloured by error (one per set)")
    p.set_defaults(func=_evaluate)

    p = sub.add_parser("train", help="train (or resume) the network; works under torchrun")
    p.add_argument("--config", type=Path, help="JSON file of TrainConfig fields (nit_addon/train.py)")
    p.add_argument("--out", type=Path, required=True, help="run folder: config, checkpoint, log.csv")
    p.add_argument("--dataset", type=str)
    p.add_argument("--epochs", type=int)
    p.add_argument("--batch-size", dest="batch_size", type=int)
    p.add_argument("--max-steps", dest="max_steps", type=int, help="stop after this many steps in total")
    p.add_argument("--max-minutes", dest="max_minutes", type=float, help="stop after this much wall time")
    p.add_argument("--seed", type=int)
    p.add_argument("--labelled-fraction", dest="labelled_fraction", type=float)
    p.add_argument("--base", choices=["prior", "source"], help="offsets on the prior or on the source")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_train)

    p = sub.add_parser("bench", help="speed and memory figures on this machine")
    p.set_defaults(func=_bench)

    p = sub.add_parser("dataset-stats", help="sizes and the Δ_loc pose-vs-identity variation of a dataset")
    p.add_argument("dataset", type=Path)
    p.set_defaults(func=_dataset_stats)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (ValueError, FileNotFoundError, FileExistsError) as e:
        print(f"nit {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"nit {args.command}: interrupted; nothing was written", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
