"""Builds the bundled sample characters and their walk (``assets/samples.npz``) from anny:
``python -m nit_addon.lab.samples``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..files import atomic_path
from ..samples import SAMPLES_PATH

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
        P.family_pose("walk", rng, strength=0.9, phase=2 * np.pi * k / N_FRAMES, jitter=0.0)
        for k in range(N_FRAMES)
    ]
    walker = characters["Ada"]
    # one smooth gait cycle (no per-frame jitter) walked forward, the feet planted as a walk plants
    # them (in place, as anny poses it, the feet slid 27-259 mm a frame: the demo never showed
    # Planting at work)
    frames = P.planted_walk(body.generate([walker] * N_FRAMES, walk), repeats=1)
    meta = {
        "characters": {n: characters[n].to_json() for n in names},
        "walker": "Ada",
        "frames": N_FRAMES,
        "walk_dofs": walk,
        "walk_note": "feet planted: each frame moved so that the lower foot stays",
    }
    arrays = {f"rest_{n}": v for n, v in zip(names, rest_verts, strict=True)} | {"walk": frames}
    arrays = {k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()}
    arrays["meta_json"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    with atomic_path(out, suffix=".npz") as tmp:
        np.savez_compressed(tmp, **arrays)
    return meta


if __name__ == "__main__":
    print(json.dumps(build(), indent=1))
