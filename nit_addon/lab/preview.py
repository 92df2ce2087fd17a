"""Contact sheets: identities x poses of a dataset, drawn with the numpy rasteriser and laid out
with matplotlib (the `train` extra)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .dataset import load_dataset
from .render import fit_extent, render


def preview_dataset(
    path: str | Path,
    out_png: str | Path,
    max_identities: int = 8,
    max_poses: int = 10,
    cell: tuple[int, int] = (110, 165),
) -> Path:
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
                label = f"{sub} {i}" + (
                    " " + "+".join(ident["garments"]) if "garments" in ident else ""
                )
                cells = [
                    (sd.find(i, p), sd.meta["poses"][p]["family"])
                    for p in range(len(sd.meta["poses"]))
                ]
                rows.append((label, cells[: len(pose_ids)], sd))

    extent = fit_extent(
        np.asarray(ds.vertices[:: max(1, len(ds.vertices) // 200)]), "front", pad=0.05
    )
    n_cols = max(len(r[1]) for r in rows)
    w, h = cell
    label_w, title_h, top = 90, 14, 18
    canvas = np.ones((top + len(rows) * (h + title_h), label_w + n_cols * w, 3))
    for r, (_, cells, src) in enumerate(rows):
        for c, (k, _) in enumerate(cells):
            y, x = top + r * (h + title_h) + title_h, label_w + c * w
            canvas[y : y + h, x : x + w] = render(
                np.asarray(src.vertices[k]), src.faces, view="front", size=cell, extent=extent
            )
    dpi = 100
    fig = plt.figure(figsize=(canvas.shape[1] / dpi, canvas.shape[0] / dpi), dpi=dpi)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.imshow(canvas, interpolation="nearest")
    ax.axis("off")
    for r, (label, cells, _) in enumerate(rows):
        y0 = top + r * (h + title_h)
        ax.text(4, y0 + title_h + h / 2, label, fontsize=6, va="center", ha="left", wrap=True)
        for c, (_, title) in enumerate(cells):
            ax.text(
                label_w + c * w + w / 2,
                y0 + title_h - 2,
                title,
                fontsize=5.5,
                ha="center",
                va="bottom",
            )
    ax.text(
        4, 10, f"ExtAnny {ds.path.name}: seed {meta['seed']}, {len(ds.vertices)} meshes", fontsize=6
    )
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=dpi)
    plt.close(fig)
    return out_png
