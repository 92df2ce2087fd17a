"""`nit demo`: the bundled walk retargeted and drawn (matplotlib)."""

import numpy as np
from PIL import Image


def test_demo_draws_the_retargeted_walk(tiny_model, tmp_path):
    from nit_addon.lab.demo import run_demo

    png = run_demo(tmp_path / "demo.png", weights=tiny_model[1], n_show=3)
    img = np.asarray(Image.open(png).convert("L"), dtype=float)
    assert img.std() > 10 and img.shape[1] > 400
