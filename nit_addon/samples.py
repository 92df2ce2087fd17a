"""Bundled sample characters and a walk animation for the demo and the Blender extension, built once
from anny (``python -m nit_addon.samples``) and shipped as ``assets/samples.npz``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .template import ASSETS

SAMPLES_PATH = ASSETS / "samples.npz"
N_FRAMES = 24


def build(out: Path = SAMPLES_PATH) -> dict:
    from . import poses as P
    from . import synth

    body = synth.BodyModel()
    characters = {
        "Ada": synth.Identity(
            {"gender": 1.0, "age": 0.6, "weight": 0.35, "height": 0.6, "muscle": 0.5}, {}
        ),
        "Bruno": synth.Identity(
            {"gender": 0.0, "age": 0.7, "weight": 0.9, "height": 0.4, "muscle": 0.3},
            {"stomach-pregnant-incr": 0.4},
        ),
        "Chloe": synth.Identity(
            {"gender": 0.8, "age": 0.45, "weight": 0.2, "height": 0.95, "muscle": 0.7}, {}
        ),
    }
    rest = dict.fromkeys(P.DOFS, 0.0)
    names = list(characters)
    rest_verts = body.generate([characters[n] for n in names], [rest] * len(names))
    rng = np.random.default_rng(0)
    walk = [
        P.family_pose("walk", rng, strength=0.9, phase=2 * np.pi * k / N_FRAMES)
        for k in range(N_FRAMES)
    ]
    walker = characters["Ada"]
    frames = body.generate([walker] * N_FRAMES, walk)
    meta = {
        "characters": {n: characters[n].to_json() for n in names},
        "walker": "Ada",
        "frames": N_FRAMES,
        "walk_dofs": walk,
    }
    arrays = {f"rest_{n}": v for n, v in zip(names, rest_verts, strict=True)} | {"walk": frames}
    arrays = {k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()}
    arrays["meta_json"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    tmp = out.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(out)
    return meta


def load_samples(path: Path = SAMPLES_PATH) -> dict:
    """{'rest': {name: (13718, 3)}, 'walk': (T, 13718, 3) Ada's walk, 'meta': dict}."""
    with np.load(path) as z:
        meta = json.loads(z["meta_json"].tobytes().decode())
        return {
            "rest": {n: z[f"rest_{n}"] for n in meta["characters"]},
            "walk": z["walk"],
            "meta": meta,
        }


if __name__ == "__main__":
    print(json.dumps(build(), indent=1))
