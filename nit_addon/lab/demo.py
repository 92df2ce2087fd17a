"""`nit demo`: the bundled walk retargeted onto the bundled characters, drawn as one picture."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def run_demo(out_png: str | Path, weights=None, n_show: int = 6) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .. import load_model, transfer_sequence
    from ..samples import load_samples
    from ..template import load_template
    from .render import fit_extent, render

    s = load_samples()
    model = load_model(weights)
    walk = s["walk"]
    targets = [n for n in s["rest"] if n != s["meta"]["walker"]]
    results = {
        n: transfer_sequence(walk, s["rest"][n], finetune="identity", model=model) for n in targets
    }
    faces = load_template().faces
    show = np.linspace(0, len(walk) - 1, n_show).round().astype(int)
    rows = [(f"{s['meta']['walker']} (pose source)", walk)] + [
        (f"{n} (identity) in the walk", results[n]) for n in targets
    ]
    # one box per frame, all of one size: the walk moves forward, so each column follows it
    boxes = np.array([fit_extent(np.stack([v[f] for _, v in rows]), "side") for f in show])
    half = np.max(boxes[:, [1, 3]] - boxes[:, [0, 2]], axis=0) / 2
    mid = (boxes[:, [0, 2]] + boxes[:, [1, 3]]) / 2
    exts = [(m[0] - half[0], m[0] + half[0], m[1] - half[1], m[1] + half[1]) for m in mid]
    fig, axes = plt.subplots(
        len(rows), n_show + 1, figsize=(1.6 * (n_show + 1), 2.6 * len(rows)), dpi=100
    )
    for r, (label, verts) in enumerate(rows):
        name = label.split(" ")[0]
        rest = s["rest"][name]
        axes[r, 0].imshow(render(rest, faces, view="front"))
        axes[r, 0].set_title(f"{name}, rest", fontsize=7)
        for c, f in enumerate(show):
            axes[r, c + 1].imshow(render(verts[f], faces, view="side", extent=exts[c]))
            axes[r, c + 1].set_title(f"frame {f}" if r == 0 else "", fontsize=7)
        # above the frame numbers on the first row
        axes[r, 1].text(
            -0.1,
            1.25 if r == 0 else 1.12,
            label,
            transform=axes[r, 1].transAxes,
            fontsize=8,
            weight="bold",
        )
        for ax in axes[r]:
            ax.axis("off")
    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png)
    plt.close(fig)
    np.savez_compressed(out_png.with_suffix(".npz"), walk=walk, **results)
    return out_png
