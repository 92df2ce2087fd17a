"""Contact sheets: identities x poses of a dataset, drawn with the numpy rasteriser and laid out with
matplotlib (the `train` extra)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .dataset import load_dataset
from .render import fit_extent, render


def preview_dataset(path: str | Path, out_png: str | Path, max_identities: int = 8, max_poses: int = 10,
                    cell: tuple[int, int] = (110, 165)) -> Path:  # fmt: skip
    """Draw identities (rows) x poses (columns) of the labelled part, then one row of weak meshes
    from as many weak identities, and the extreme and dressed subsets when present. Writes a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ds = load_dataset(path)
    meta = ds.meta
    n_lab = meta["labelled_identities"]
    n_poses = len(meta["poses"])
    ids = np.linspace(0, n_lab - 1, min(max_identities, n_lab)).round().astype(int)
    pose_ids = np.linspace(0, n_poses - 1, min(max_poses, n_poses)).round().astype(int)
    rows: list[tuple[str, list[tuple[int, str]], object]] = []
    test_ids = set(meta["test_identities"])
    test_poses = set(meta["test_poses"])
    for i in ids:
        kind = meta["identities"][i]["kind"]
        cells = []
        for p in pose_ids:
            fam = meta["poses"][p]["family"] + (" (test)" if p in test_poses else "")
            cells.append((ds.find(i, p), fam))
        rows.append((f"id {i} {kind}" + (" (test)" if i in test_ids else ""), cells, ds))
    weak = np.flatnonzero(ds.pose < 0)
    if len(weak):
        pick = weak[np.linspace(0, len(weak) - 1, len(pose_ids)).round().astype(int)]
        wp = meta["weak_poses"]
        first_weak = len(ds.pose) - len(weak)
        rows.append(("weak (id-only)", [(int(k), wp[k - first_weak]["family"]) for k in pick], ds))
    for sub in ("extreme", "dressed"):
        if (ds.path / sub / "meta.json").is_file():
            sd = load_dataset(ds.path / sub)
            for i in range(min(2, len(sd.meta["identities"]))):
                ident = sd.meta["identities"][i]
                label = f"{sub} {i}" + (" " + "+".join(ident["garments"]) if "garments" in ident else "")
                cells = [(sd.find(i, p), sd.meta["poses"][p]["family"]) for p in range(len(sd.meta["poses"]))]
                rows.append((label, cells[: len(pose_ids)], sd))

    extent = fit_extent(np.asarray(ds.vertices[:: max(1, len(ds.vertices) // 200)]), "front", pad=0.05)
    n_cols = max(len(r[1]) for r in rows)
    w, h = cell
    fig, axes = plt.subplots(len(rows), n_cols, figsize=(n_cols * w / 80, len(rows) * (h + 22) / 80), squeeze=False)
    for r, (label, cells, src) in enumerate(rows):
        for c in range(n_cols):
            ax = axes[r, c]
            ax.axis("off")
            if c >= len(cells):
                continue
            k, title = cells[c]
            ax.imshow(render(np.asarray(src.vertices[k]), src.faces, view="front", size=cell, extent=extent))
            ax.set_title(title, fontsize=6)
        axes[r, 0].text(-0.05, 0.5, label, transform=axes[r, 0].transAxes, fontsize=6, rotation=90,
                        ha="right", va="center")  # fmt: skip
    fig.suptitle(f"ExtAnny {ds.path.name}: seed {meta['seed']}, {len(ds.vertices)} meshes", fontsize=8)
    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=80)
    plt.close(fig)
    return out_png
