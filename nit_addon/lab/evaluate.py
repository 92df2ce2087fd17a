"""Measurements on datasets and, later, on transfers (section 4 of the paper)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..geometry import LocalLaplacian
from .dataset import Dataset


def delta_loc_variation(ds: Dataset, batch: int = 32) -> dict[str, float]:
    """How much Δ_loc varies across the poses of one identity versus across identities in one pose,
    on the labelled part: RMS per-vertex deviation from the per-identity (resp. per-pose) mean, mm.
    Identity should dominate for l_lap to measure identity (section 3.2, Fig. 2a)."""
    lab = np.flatnonzero(ds.pose >= 0)
    ll = LocalLaplacian(ds.faces, ds.vertices.shape[1])
    d = np.empty((len(lab), ds.vertices.shape[1], 3), dtype=np.float64)
    for s in range(0, len(lab), batch):
        idx = lab[s : s + batch]
        d[s : s + len(idx)] = ll(
            torch.from_numpy(np.asarray(ds.vertices[idx], dtype=np.float64))
        ).numpy()
    ids, poses = ds.identity[lab], ds.pose[lab]

    def spread(groups: np.ndarray) -> float:
        dev = [d[groups == g] - d[groups == g].mean(axis=0) for g in np.unique(groups)]
        return float(np.sqrt(np.mean([np.mean(np.sum(x**2, axis=-1)) for x in dev])) * 1000)

    across_poses, across_ids = spread(ids), spread(poses)
    return {
        "across_poses_of_one_identity_mm": across_poses,
        "across_identities_in_one_pose_mm": across_ids,
        "ratio_identity_over_pose": across_ids / across_poses,
    }


SETS = ("pose-test", "id-test", "extreme", "dressed")
VALIDATION = "validation"  # for choosing test-time settings; shares no body with SETS
SELF = "self"  # self-consistency: a body as both its own pose source and identity
POSED_IDENTITY = "posed-identity"  # the identity given in another pose than its rest
DRESSED_SOURCE = "dressed-source"  # a clothed body as the pose source, a bare identity the target


@dataclass
class Triplet:
    """One evaluation case: source in a pose, identity target in its rest pose, and the ground
    truth."""

    source: np.ndarray  # (V, 3)
    # (V, 3) the source identity's rest pose: only the oracle may look at it
    source_rest: np.ndarray
    identity: np.ndarray  # (V, 3) the identity target in the rest pose
    truth: np.ndarray  # (V, 3) the identity in the source's pose
    identity_key: tuple  # caches per-identity work (a factorisation, a fine-tune)
    family: str


def triplets(ds: Dataset, which: str, max_triplets: int = 200, seed: int = 0) -> list[Triplet]:
    """All (source identity a, target identity b, pose p) cases of a set, a != b.

    pose-test: held-out identities in held-out poses. id-test: held-out identities in training
    poses. extreme / dressed: the OOD identity as target, the held-out labelled identities as
    sources, in the held-out poses (``OUT/extreme``, ``OUT/dressed``). validation: the training
    identities in the held-out poses (meshes that training never reads; no body of the test sets),
    for choosing test-time settings without looking at a test set. self: self-consistency, each
    held-out identity as both roles, its own posed body the source and its rest body the
    identity, so the truth is the source itself (issue 15: it should come back within 1-2 mm).
    posed-identity: pose-test's triplets with the identity given in a training pose instead of
    its rest (one per triplet, in turn), as a character is often given (``nit evaluate`` leaves
    the oracle out of it: its deformation transfer needs the identity at rest). dressed-source:
    the dressed set's roles swapped, a clothed body in a held-out pose as the pose source and a
    held-out bare identity at rest as the target (a scan or a capture of a clothed actor is
    such a source).
    """
    meta = ds.meta
    tids, tposes = meta["test_identities"], meta["test_poses"]
    v = ds.vertices
    out: list[Triplet] = []
    if which in ("pose-test", "id-test", VALIDATION):
        ids = (
            tids
            if which != VALIDATION
            else [i for i in range(meta["labelled_identities"]) if i not in tids]
        )
        poses = (
            tposes
            if which != "id-test"
            else [p for p in range(1, len(meta["poses"])) if p not in tposes]
        )
        for b in ids:
            for a in ids:
                if a == b:
                    continue
                for p in poses:
                    out.append(
                        Triplet(
                            v[ds.find(a, p)],
                            v[ds.find(a, 0)],
                            v[ds.find(b, 0)],
                            v[ds.find(b, p)],
                            ("main", b),
                            meta["poses"][p]["family"],
                        )
                    )
    elif which == POSED_IDENTITY:
        train_poses = [p for p in range(1, len(meta["poses"])) if p not in tposes]
        for b in tids:
            for a in tids:
                if a == b:
                    continue
                for p in tposes:
                    q = train_poses[len(out) % len(train_poses)]
                    out.append(
                        Triplet(
                            v[ds.find(a, p)],
                            v[ds.find(a, 0)],
                            v[ds.find(b, q)],
                            v[ds.find(b, p)],
                            ("posed", b, q),
                            meta["poses"][p]["family"],
                        )
                    )
    elif which == SELF:
        for a in tids:
            for p in tposes:
                posed = v[ds.find(a, p)]
                out.append(
                    Triplet(
                        posed,
                        v[ds.find(a, 0)],
                        v[ds.find(a, 0)],
                        posed,
                        ("self", a),
                        meta["poses"][p]["family"],
                    )
                )
    elif which in ("extreme", "dressed", DRESSED_SOURCE):
        from .dataset import load_dataset

        swapped = which == DRESSED_SOURCE
        sub = load_dataset(ds.path / ("dressed" if swapped else which))
        cases = [
            (b, j, a)
            for b in range(len(sub.meta["identities"]))
            for j in range(1, len(sub.meta["poses"]))
            for a in tids
        ]
        if swapped:  # the target's cases together: its per-identity work is done once
            cases.sort(key=lambda c: tids.index(c[2]))
        for b, j, a in cases:
            pose = sub.meta["poses"][j]
            k = pose["parent_pose"]
            ood = sub.vertices[sub.find(b, j)], sub.vertices[sub.find(b, 0)]
            bare = v[ds.find(a, k)], v[ds.find(a, 0)]
            src, ident = (ood, bare) if swapped else (bare, ood)
            key = ("main", a) if swapped else (which, b)
            out.append(Triplet(src[0], src[1], ident[1], ident[0], key, pose["family"]))
    else:
        raise ValueError(
            f"unknown evaluation set {which!r}; known: "
            f"{', '.join((*SETS, VALIDATION, SELF, POSED_IDENTITY, DRESSED_SOURCE))}"
        )
    if not out:
        raise ValueError(
            f"the {which} set of {ds.path} is empty (too few identities or poses for it)"
        )
    if len(out) > max_triplets:
        keep = np.sort(np.random.default_rng(seed).choice(len(out), max_triplets, replace=False))
        out = [out[i] for i in keep]
    return out


def baseline_methods() -> dict:
    """name -> factory(identity (V, 3)) -> callable(source, source_rest) -> result (V, 3)."""
    from ..prior import RotationPrior, deformation_transfer

    return {
        "copy source": lambda ident: lambda src, src_rest: src,
        "oracle deformation transfer": lambda ident: (
            lambda src, src_rest: deformation_transfer(src_rest, src, ident)
        ),
        "rotation prior": lambda ident: _bind(RotationPrior(ident)),
    }


def _bind(prior):
    return lambda src, src_rest: prior.pose_like(src)


def network_methods(model, finetune_steps: int = 50) -> dict:
    """The network feed-forward and fine-tuned, each alone and refined by consensus (``refine``), as
    evaluation methods (same factory shape as above). transfer()'s default is fine-tuned +
    refined."""
    from .. import transfer

    def make(steps, refine):
        return lambda ident: (
            lambda src, src_rest: transfer(
                src, ident, finetune_steps=steps, model=model, refine=refine
            )
        )

    return {
        "NIT feed-forward": make(0, False),
        f"NIT fine-tuned ({finetune_steps} steps)": make(finetune_steps, False),
        "NIT refined": make(0, True),
        f"NIT fine-tuned ({finetune_steps} steps) + refined": make(finetune_steps, True),
    }


def evaluate(cases: list[Triplet], methods: dict, progress: str | None = None) -> dict:
    """Per method: mean and median per-vertex error (mm, after Procrustes), PMD x 1e4 (NPT's unit),
    the mean per pose family, and the per-vertex errors for cumulative plots. ``progress``: a
    label for a progress bar per method (tqdm), none by default."""
    from ..geometry import per_vertex_error_mm, pmd

    results = {}
    for name, factory in methods.items():
        per_case, per_vertex, pmds, cache = [], [], [], {}
        shown = cases
        if progress:
            from tqdm import tqdm

            shown = tqdm(cases, desc=f"{progress} {name}", unit="triplet", leave=False)
        for c in shown:
            if c.identity_key not in cache:
                cache = {c.identity_key: factory(np.asarray(c.identity, dtype=np.float64))}
            out = cache[c.identity_key](
                np.asarray(c.source, dtype=np.float64), np.asarray(c.source_rest)
            )
            err = per_vertex_error_mm(out, np.asarray(c.truth))
            per_case.append(err.mean())
            per_vertex.append(err.astype(np.float32))
            pmds.append(pmd(out, np.asarray(c.truth)) * 1e4)
        fam = np.array([c.family for c in cases])
        pc = np.array(per_case)
        results[name] = {
            "mean_mm": float(pc.mean()),
            "median_mm": float(np.median(np.concatenate(per_vertex))),
            "pmd_e4": float(np.mean(pmds)),
            "triplets": len(cases),
            "per_family_mm": {f: float(pc[fam == f].mean()) for f in sorted(set(fam.tolist()))},
            "per_vertex_mm": np.concatenate(per_vertex),
        }
    return results


def cumulative_plot(results: dict, path, title: str = "") -> None:
    """Fig. 3 of the paper: the fraction of per-vertex errors below each error value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.4), dpi=110)
    for name, r in results.items():
        e = np.sort(r["per_vertex_mm"])
        ax.plot(e, np.arange(1, len(e) + 1) / len(e), label=f"{name} ({r['mean_mm']:.1f} mm)")
    ax.set_xlim(0, 60)
    ax.set_ylim(0, 1)
    ax.set_xlabel("per-vertex error after Procrustes (mm)")
    ax.set_ylabel("fraction of vertices")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def markdown_table(results_by_set: dict[str, dict]) -> str:
    """Every method of every set, a row each in the order first met; a set that did not run a
    method (the posed-identity set has no oracle) gets a dash."""
    methods = list(dict.fromkeys(m for res in results_by_set.values() for m in res))
    head = (
        "| method | " + " | ".join(f"{s} mean / median mm (PMD×1e4)" for s in results_by_set) + " |"
    )
    rows = [head, "|---|" + "---|" * len(results_by_set)]
    for m in methods:
        cells = [
            f"{r[m]['mean_mm']:.1f} / {r[m]['median_mm']:.1f} ({r[m]['pmd_e4']:.1f})"
            if m in r
            else "–"
            for r in results_by_set.values()
        ]
        rows.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def result_sheet(cases: list[Triplet], methods: dict, path, n: int = 6, vmax: float = 40.0) -> None:
    """A picture of n cases: source, identity, ground truth, then each method's result coloured by
    its per-vertex error (white-blue 0 mm, yellow vmax/2, red >= vmax)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..geometry import per_vertex_error_mm, procrustes_align
    from ..template import load_template
    from .render import error_colors, fit_extent, render

    faces = load_template().faces
    pick = [
        cases[i] for i in np.linspace(0, len(cases) - 1, min(n, len(cases))).round().astype(int)
    ]
    cols = ["pose source", "identity", "ground truth", *methods]
    fig, axes = plt.subplots(
        len(pick), len(cols), figsize=(1.5 * len(cols), 2.3 * len(pick)), dpi=100, squeeze=False
    )
    for r, c in enumerate(pick):
        truth = np.asarray(c.truth, dtype=np.float64)
        ext = fit_extent(np.stack([np.asarray(c.source), truth]), "front")
        imgs = [
            render(np.asarray(c.source), faces, extent=ext),
            render(np.asarray(c.identity), faces),
            render(truth, faces, extent=ext),
        ]
        titles = [c.family, "as given" if c.identity_key[0] == "posed" else "rest", ""]
        for factory in methods.values():
            out = factory(np.asarray(c.identity, dtype=np.float64))(
                np.asarray(c.source, dtype=np.float64), np.asarray(c.source_rest)
            )
            err = per_vertex_error_mm(out, truth)
            aligned = procrustes_align(out, truth)
            imgs.append(render(aligned, faces, extent=ext, colors=error_colors(err, vmax)))
            titles.append(f"{err.mean():.1f} mm")
        for k, (img, t) in enumerate(zip(imgs, titles, strict=True)):
            axes[r, k].imshow(img)
            axes[r, k].axis("off")
            axes[r, k].set_title(t, fontsize=7)
    for k, name in enumerate(cols):
        axes[0, k].text(
            0.5, 1.18, name, transform=axes[0, k].transAxes, ha="center", fontsize=7, weight="bold"
        )
    fig.text(
        0.5,
        0.005,
        f"error colour: white-blue 0 mm, yellow {vmax / 2:.0f} mm, red >= {vmax:.0f} mm",
        ha="center",
        fontsize=7,
    )
    fig.tight_layout(rect=(0, 0.02, 1, 0.97))
    fig.savefig(path)
    plt.close(fig)


def motion_evaluation(
    ds: Dataset, model=None, max_cases: int = 4, finetune_steps: int = 50
) -> dict:
    """Animation retargeting on the motion set: per mode, the mean per-vertex error over all frames
    (mm, after Procrustes per frame) and the temporal jitter, the mean per-vertex error of the
    acceleration x[t+1] - 2 x[t] + x[t-1] against the ground truth's (mm per frame²).

    Modes: the rotation prior per frame, and with a model the network with no fine-tuning, one
    fine-tune per identity ("identity"), a fine-tune per frame ("frame", the paper), and every frame
    refined by consensus with no fine-tuning ("refined")."""
    import time

    from ..geometry import mean_vertex_error_mm
    from ..prior import RotationPrior
    from .dataset import load_dataset

    sub = load_dataset(ds.path / "motion")
    n_ids = len(sub.meta["identities"])
    cases = [
        (b, a, seq)
        for seq in sub.meta["sequences"]
        for b in range(n_ids)
        for a in range(n_ids)
        if a != b
    ]
    cases = cases[:: max(1, len(cases) // max_cases)][:max_cases]
    modes = ["prior"] + (["none", "identity", "frame", "refined"] if model is not None else [])
    out: dict[str, dict] = {m: {"error_mm": [], "jitter_mm": [], "seconds": 0.0} for m in modes}
    for b, a, seq in cases:
        src = np.stack([sub.vertices[sub.find(a, p)] for p in seq["poses"]])
        truth = np.stack([sub.vertices[sub.find(b, p)] for p in seq["poses"]]).astype(np.float64)
        ident = np.asarray(sub.vertices[sub.find(b, 0)])
        for m in modes:
            t0 = time.time()
            if m == "prior":
                prior = RotationPrior(ident)
                pred = np.stack([prior.pose_like(f) for f in src])
            else:
                from .. import transfer_sequence

                refined = m == "refined"
                pred = transfer_sequence(
                    src,
                    ident,
                    finetune="none" if refined else m,
                    model=model,
                    refine=refined,
                    finetune_steps=finetune_steps,
                )
            out[m]["seconds"] += time.time() - t0
            pred = pred.astype(np.float64)
            out[m]["error_mm"].append(float(mean_vertex_error_mm(pred, truth).mean()))
            acc = lambda x: x[2:] - 2 * x[1:-1] + x[:-2]  # noqa: E731
            out[m]["jitter_mm"].append(
                float(1000 * np.linalg.norm(acc(pred) - acc(truth), axis=-1).mean())
            )
    n_frames = sum(len(c[2]["poses"]) for c in cases)
    return {
        m: {
            "error_mm": float(np.mean(r["error_mm"])),
            "jitter_mm": float(np.mean(r["jitter_mm"])),
            "ms_per_frame": 1000 * r["seconds"] / n_frames,
            "sequences": len(cases),
        }
        for m, r in out.items()
    }
