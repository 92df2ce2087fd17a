"""The offline commands of `nit`: datasets, training, evaluation, benchmarks and the demo sheet.
They need the ``train`` extra (anny, matplotlib, tqdm); ``nit_addon.cli`` adds them where this
package is installed (a source checkout or the Python package, not the Blender extension)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def _make_dataset(a: argparse.Namespace) -> None:
    from .dataset import make_dataset

    t = time.time()
    out = make_dataset(
        a.out,
        identities=a.identities,
        poses=a.poses,
        weak_identities=a.weak_identities,
        weak_poses_per_identity=a.weak_poses_per_identity,
        seed=a.seed,
        test_identities=a.test_identities,
        test_poses=a.test_poses,
        extreme_identities=a.extreme_identities,
        dressed_identities=a.dressed_identities,
        motion_frames=a.motion_frames,
        pose_set=a.pose_set,
        wide_identities=a.wide_identities,
        girdle=a.girdle,
        dressed=a.dressed,
        free_turns=a.free_turns,
        overwrite=a.overwrite,
        progress=not a.quiet,
    )
    n = a.identities * a.poses + a.weak_identities * a.weak_poses_per_identity
    dt = time.time() - t
    print(f"wrote {out}: {n} meshes (+ OOD sets) in {dt:.1f} s ({n / dt:.0f} bodies/s overall)")


def _preview_dataset(a: argparse.Namespace) -> None:
    from .preview import preview_dataset

    print(
        "wrote "
        f"{preview_dataset(a.dataset, a.output, max_identities=a.identities, max_poses=a.poses)}"
    )


def _dataset_stats(a: argparse.Namespace) -> None:
    import json

    from .dataset import load_dataset
    from .evaluate import delta_loc_variation

    ds = load_dataset(a.dataset)
    stats = {
        "meshes": len(ds.vertices),
        "labelled": int((ds.pose >= 0).sum()),
        "identities": int(len(set(ds.identity.tolist()))),
        "rejections": ds.meta.get("rejections"),
        "delta_loc": delta_loc_variation(ds),
    }
    print(json.dumps(stats, indent=1))


def _evaluate(a: argparse.Namespace) -> None:
    import json

    from .dataset import load_dataset
    from .evaluate import (
        POSED_IDENTITY,
        baseline_methods,
        cumulative_plot,
        evaluate,
        markdown_table,
        result_sheet,
        triplets,
    )

    ds = load_dataset(a.dataset)
    sets = a.set or ["pose-test", "id-test", "extreme", "dressed"]
    methods = baseline_methods()
    model = None
    if not a.baselines_only:
        from ..weights import load_model
        from .evaluate import network_methods

        model = load_model(a.weights)
        methods |= network_methods(model, a.finetune_steps)

    def per_set(path: Path, name: str) -> Path:
        return path if len(sets) == 1 else path.with_name(f"{path.stem}_{name}{path.suffix}")

    by_set = {}
    if "motion" in sets:
        from .evaluate import motion_evaluation

        sets = [x for x in sets if x != "motion"]
        motion = motion_evaluation(ds, model, finetune_steps=a.finetune_steps)
        for m, r in motion.items():
            print(
                f"motion    {m:10s} error {r['error_mm']:6.1f} mm  jitter {r['jitter_mm']:5.2f} "
                f"mm/frame²  {r['ms_per_frame']:7.1f} ms/frame  ({r['sequences']} sequences)"
            )
        if a.json:
            Path(a.json).with_name(Path(a.json).stem + "_motion.json").write_text(
                json.dumps(motion, indent=1)
            )
    for name in sets:
        cases = triplets(ds, name, max_triplets=a.max_triplets)
        asked = methods
        if name == POSED_IDENTITY:  # the oracle's deformation transfer needs a rest identity
            asked = {k: v for k, v in methods.items() if not k.startswith("oracle")}
        by_set[name] = evaluate(cases, asked, progress=name)
        for m, r in by_set[name].items():
            fam = ", ".join(f"{f} {e:.1f}" for f, e in r["per_family_mm"].items())
            print(
                f"{name:9s} {m:28s} mean {r['mean_mm']:6.1f} mm  median {r['median_mm']:5.1f}  "
                f"PMD {r['pmd_e4']:6.1f}e-4  ({r['triplets']} triplets)  per family: {fam}"
            )
        if a.plot:
            cumulative_plot(by_set[name], per_set(a.plot, name), title=f"ExtAnny {name}")
            print(f"wrote {per_set(a.plot, name)}")
        if a.sheet:
            result_sheet(
                cases,
                {k: v for k, v in asked.items() if k != "copy source"},
                per_set(a.sheet, name),
            )
            print(f"wrote {per_set(a.sheet, name)}")
    if by_set:
        print(markdown_table(by_set))
    if a.json and by_set:
        slim = {
            s: {m: {k: v for k, v in r.items() if k != "per_vertex_mm"} for m, r in res.items()}
            for s, res in by_set.items()
        }
        Path(a.json).write_text(json.dumps(slim, indent=1))


def _bench(a: argparse.Namespace) -> None:
    from .bench import run

    run(a.weights, blender=a.blender)


def _train(a: argparse.Namespace) -> None:
    import json

    from .train import TrainConfig, train

    d = json.loads(Path(a.config).read_text()) if a.config else {}
    for key in (
        "dataset",
        "epochs",
        "batch_size",
        "max_steps",
        "max_minutes",
        "seed",
        "labelled_fraction",
    ):
        if getattr(a, key) is not None:
            d[key] = getattr(a, key)
    if a.base:
        d.setdefault("model", {})["base"] = a.base
    summary = train(TrainConfig.from_dict(d), a.out, progress=not a.quiet)
    print(json.dumps({k: v for k, v in summary.items() if k != "checksums"}))
    if summary["out_of_time"] and d.get("max_steps") is not None:
        # a chain of runs (make train) must not go on from a run cut short by its clock
        raise RuntimeError(
            f"{a.out} stopped at its time limit ({d['max_minutes']} minutes) at step "
            f"{summary['global_step']} of {d['max_steps']}; run the same command again to resume "
            "it from its checkpoint"
        )


def _export(a: argparse.Namespace) -> None:
    import csv
    import json

    import torch

    from ..weights import model_card, new_model, save_model
    from .bench import machine
    from .dataset import load_dataset
    from .train import TrainConfig, Triplets, data_summary

    cfg = TrainConfig.from_dict(json.loads((a.run / "config.json").read_text()))
    ck = torch.load(a.run / "checkpoint.pt", weights_only=True)
    model = new_model(cfg.model)
    model.load_state_dict(ck["model"])
    rows = list(csv.DictReader((a.run / "log.csv").open()))
    secs, last = 0.0, 0.0
    for r in rows:  # the clock restarts with every resumed chunk
        t = float(r["seconds"])
        secs += t - last if t >= last else t
        last = t
    data_path = a.run / "data.json"
    if data_path.is_file():  # written by the run: the dataset need not be here
        data = json.loads(data_path.read_text())
    else:  # a run from before data.json: its dataset must be here, where the config says
        try:
            ds = load_dataset(cfg.dataset)
        except FileNotFoundError as e:
            raise FileNotFoundError(
                f"{e}; {a.run} has no data.json (runs before 2026-12-21 wrote none), so the model "
                "card needs the dataset it trained on"
            ) from None
        data = data_summary(ds, Triplets(ds, cfg))
    card = {
        "method": "Basset et al., Neural Human Deformation Transfer (3DV 2021), offsets on the "
        "rotation prior"
        if cfg.model.base == "prior"
        else "Basset et al. 2021, offsets on the pose source (eq. 2)",
        "data": data,
        "config": cfg.to_dict(),
        "training": {
            "steps": int(ck["global_step"]),
            "epochs_completed": int(ck["epoch"]),
            "hours": round(secs / 3600, 2),
            "machine": a.machine or machine(),
        },
        "metrics": _metrics(a.metrics),
    }
    if cfg.init:  # the run started from other weights: their card's history, recursively
        before = model_card(cfg.init)
        card["training"]["started_from"] = {
            "weights": cfg.init,
            **{k: before.get(k) for k in ("data", "training")},
            # weights that were themselves an average say so
            **({"averaged": before["averaged"]} if before.get("averaged") else {}),
        }
    if a.average_with:
        average_into(model, card, a.average_with, a.average_weight)
    print(f"wrote {save_model(model, a.output, card)}")


def _metrics(path: Path | None) -> dict | None:
    """The figures of ``nit evaluate --json PATH`` for a model card, with its clips' figures
    (PATH's ``_motion.json`` beside it) where they were measured."""
    import json

    if path is None:
        return None
    metrics = json.loads(Path(path).read_text())
    motion = Path(path).with_name(Path(path).stem + "_motion.json")
    if motion.is_file():
        metrics["motion"] = json.loads(motion.read_text())
    return metrics


def _set_metrics(a: argparse.Namespace) -> None:
    """A weights file's card with its figures measured again (the tensors as they were)."""
    from ..weights import load_model, model_card, save_model

    card = model_card(a.weights)
    card["metrics"] = _metrics(a.metrics)
    card["metrics_measured"] = a.note
    print(f"wrote {save_model(load_model(a.weights), a.output or a.weights, card)}")


def average_into(model, card: dict, other: Path, weight: float) -> None:
    """The run's weights averaged with another NIT weights file of the same architecture (a
    "model soup": runs of one lineage average well), ``weight`` being the other file's share; the
    card records it and the other file's own card."""
    from ..weights import load_model, model_card

    if not 0.0 < weight < 1.0:
        raise ValueError(f"--average-weight is the other file's share, in (0, 1): got {weight}")
    theirs = load_model(other).state_dict()
    mine = model.state_dict()
    if set(theirs) != set(mine) or any(theirs[k].shape != mine[k].shape for k in mine):
        raise ValueError(f"{other}: not the same network as the run's; cannot average them")
    model.load_state_dict({k: (1 - weight) * mine[k] + weight * theirs[k] for k in mine})
    before = model_card(other)
    card["averaged"] = {
        "with": str(other),
        "their_share": weight,
        "their_training": before.get("training"),
        "their_data": before.get("data"),
        **({"their_averaging": before["averaged"]} if before.get("averaged") else {}),
    }


def _demo(a: argparse.Namespace) -> None:
    from .demo import run_demo

    print(f"wrote {run_demo(a.output, weights=a.weights)}")


def _needs(func, *modules: str, when=lambda a: True):
    """``func``, refused up front with the extra to install where one of ``modules`` is missing
    (and ``when(args)`` says the run would use it), so that nothing fails after the work."""
    import importlib.util

    def run(a: argparse.Namespace) -> None:
        missing = [m for m in modules if when(a) and importlib.util.find_spec(m) is None]
        if missing:
            raise ValueError(
                f"this needs {', '.join(missing)}, which is not installed: "
                "pip install 'nit-addon[train]' (or make demo, which installs everything)"
            )
        func(a)

    return run


def add_commands(sub) -> None:
    """Add the offline subcommands to the `nit` parser's subparsers."""
    p = sub.add_parser("make-dataset", help="generate the ExtAnny synthetic dataset from anny")
    p.add_argument("out", type=Path, help="output folder (must not exist unless --overwrite)")
    p.add_argument(
        "--identities", type=int, default=24, help="labelled identities (every one in every pose)"
    )
    p.add_argument(
        "--poses", type=int, default=32, help="labelled poses, pose 0 being the rest A-pose"
    )
    p.add_argument(
        "--weak-identities", type=int, default=64, help="identities with identity labels only"
    )
    p.add_argument("--weak-poses-per-identity", type=int, default=16)
    p.add_argument(
        "--test-identities", type=int, default=None, help="default: 4/21 of --identities"
    )
    p.add_argument("--test-poses", type=int, default=None, help="default: 4/27 of --poses")
    p.add_argument("--extreme-identities", type=int, default=4)
    p.add_argument("--dressed-identities", type=int, default=4)
    p.add_argument(
        "--motion-frames", type=int, default=16, help="frames per gait cycle of the motion set"
    )
    p.add_argument(
        "--pose-set",
        choices=("families", "hard", "mixed"),
        default="families",
        help="labelled poses: the families; the hard validation set (each hard family at the joint "
        "limits once, MPFB's pose library, then random poses; the first --test-poses held out); "
        "or families and hard families mixed",
    )
    p.add_argument(
        "--girdle",
        type=float,
        default=0.0,
        help="share of the labelled poses whose shoulder girdle (clavicles, shoulder blades) moves "
        "with the arms, as real bodies and MPFB's T-poses move it",
    )
    p.add_argument(
        "--free-turns",
        type=float,
        default=0.0,
        help="share of the labelled poses that also turn a foot about the vertical, an arm bone "
        "about its length, a wrist to the side (turns the anatomical angles hold still and rigs' "
        "IK makes)",
    )
    p.add_argument(
        "--dressed",
        type=float,
        default=0.0,
        help="share of the labelled identities that wear garments (skirt, backpack, hat, jacket), "
        "so that training sees clothed pose sources",
    )
    p.add_argument(
        "--wide-identities",
        type=float,
        default=0.0,
        help="share of labelled identities drawn towards the corners of the identity space",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_needs(_make_dataset, "anny", "tqdm"))

    p = sub.add_parser("preview-dataset", help="draw a contact sheet of a dataset")
    p.add_argument("dataset", type=Path)
    p.add_argument("-o", "--output", type=Path, required=True, help="PNG to write")
    p.add_argument("--identities", type=int, default=8)
    p.add_argument("--poses", type=int, default=10)
    p.set_defaults(func=_needs(_preview_dataset, "matplotlib"))

    p = sub.add_parser(
        "dataset-stats", help="sizes and the Δ_loc pose-vs-identity variation of a dataset"
    )
    p.add_argument("dataset", type=Path)
    p.set_defaults(func=_dataset_stats)

    p = sub.add_parser("train", help="train (or resume) the network; works under torchrun")
    p.add_argument(
        "--config", type=Path, help="JSON file of TrainConfig fields (nit_addon/train.py)"
    )
    p.add_argument(
        "--out", type=Path, required=True, help="run folder: config, checkpoint, log.csv"
    )
    p.add_argument("--dataset", type=str)
    p.add_argument("--epochs", type=int)
    p.add_argument("--batch-size", dest="batch_size", type=int)
    p.add_argument(
        "--max-steps", dest="max_steps", type=int, help="stop after this many steps in total"
    )
    p.add_argument(
        "--max-minutes", dest="max_minutes", type=float, help="stop after this much wall time"
    )
    p.add_argument("--seed", type=int)
    p.add_argument("--labelled-fraction", dest="labelled_fraction", type=float)
    p.add_argument(
        "--base", choices=["prior", "source"], help="offsets on the prior or on the source"
    )
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_needs(_train, "tqdm", when=lambda a: not a.quiet))

    p = sub.add_parser(
        "export-weights", help="a training run's checkpoint as shippable safetensors + card"
    )
    p.add_argument("run", type=Path)
    p.add_argument("-o", "--output", type=Path, required=True)
    p.add_argument(
        "--metrics", type=Path, help="JSON from `nit evaluate --json` for the model card"
    )
    p.add_argument("--machine", help="where it trained, for the card")
    p.add_argument(
        "--average-with", type=Path, help="average the weights with this NIT weights file"
    )
    p.add_argument(
        "--average-weight", type=float, default=0.5, help="the other file's share (default 0.5)"
    )
    p.set_defaults(func=_export)

    p = sub.add_parser(
        "set-metrics",
        help="put figures measured again into a weights file's model card (tensors unchanged)",
    )
    p.add_argument("weights", type=Path)
    p.add_argument("--metrics", type=Path, required=True, help="JSON from `nit evaluate --json`")
    p.add_argument("--note", required=True, help="when and with what code they were measured")
    p.add_argument("-o", "--output", type=Path, help="write here instead of in place")
    p.set_defaults(func=_set_metrics)

    p = sub.add_parser(
        "evaluate", help="errors of the methods on the test sets (section 4 of the paper)"
    )
    p.add_argument("--dataset", type=Path, default=Path("data/extanny"), help="an ExtAnny folder")
    p.add_argument(
        "--set",
        action="append",
        choices=[
            "pose-test",
            "id-test",
            "extreme",
            "dressed",
            "dressed-source",
            "self",
            "posed-identity",
            "motion",
        ],
        help="repeat for several; default: pose-test, id-test, extreme and dressed",
    )
    p.add_argument("--max-triplets", type=int, default=200)
    p.add_argument("--plot", type=Path, help="cumulative error curve PNG (one per set)")
    p.add_argument("--json", type=Path, help="write the figures as JSON")
    p.add_argument("--sheet", type=Path, help="PNG of results coloured by error (one per set)")
    p.add_argument("--weights", type=Path, help="network weights (default: the shipped ones)")
    p.add_argument("--finetune-steps", dest="finetune_steps", type=int, default=50)
    p.add_argument(
        "--baselines-only",
        dest="baselines_only",
        action="store_true",
        help="copy, oracle and prior only: no network",
    )
    plots = _needs(_evaluate, "matplotlib", when=lambda a: bool(a.plot or a.sheet))
    p.set_defaults(func=_needs(plots, "tqdm"))

    p = sub.add_parser("bench", help="speed and memory figures on this machine")
    p.add_argument("--weights", type=Path)
    p.add_argument(
        "--blender",
        action="store_true",
        help="also retarget 100 frames in background Blender (needs the bpy wheel)",
    )
    p.set_defaults(func=_bench)

    p = sub.add_parser(
        "demo", help="retarget the bundled walk onto the bundled characters; writes a PNG"
    )
    p.add_argument("-o", "--output", type=Path, default=Path("demo/nit_demo.png"))
    p.add_argument("--weights", type=Path)
    p.set_defaults(func=_needs(_demo, "matplotlib"))
