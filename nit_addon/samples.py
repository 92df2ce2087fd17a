"""Bundled sample characters and a walk animation for the demo, the benchmarks and the tests, built
once from anny (``python -m nit_addon.lab.samples``) and shipped as ``assets/samples.npz``."""

from __future__ import annotations

import json
from pathlib import Path

from .template import ASSETS, read_asset

SAMPLES_PATH = ASSETS / "samples.npz"


def load_samples(path: Path = SAMPLES_PATH) -> dict:
    """{'rest': {name: (13718, 3)}, 'walk': (T, 13718, 3) Ada's walk, 'meta': dict}. The file is in
    a source checkout and the Python package, not in the Blender extension."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"no sample characters at {path}: they come with a source checkout")
    z = read_asset(path)
    meta = json.loads(z["meta_json"].tobytes().decode())
    return {
        "rest": {n: z[f"rest_{n}"] for n in meta["characters"]},
        "walk": z["walk"],
        "meta": meta,
    }
