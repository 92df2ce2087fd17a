"""Fit the corrector of a network's reading of a source at rest (``assets/turn_corrector.npz``,
``skinning.corrected_turns``).

The rig route turns the identity as the source's bones turn, fitted from the source's body at rest
as the network reads it and settled into the space of bodies (``refine.source_at_rest``,
``skinning.settled_rest``). That reading errs in a way that repeats (the research log: averaging
readings of the source turned does not remove it), so it can be learned: on ExtAnny sets that no
network trained on, each posed body's turns are fitted from its settled reading and from its true
rest, and a ridge regression maps the first (each body bone's turn from its parent, and the body's
coefficients in the space of bodies) to the difference, each bone's in its own frame.

    python -m nit_addon.lab.build_corrector data/extanny-corr data/extanny-corr2 \
        data/extanny-corr3 data/extanny-corr4

(``make data`` builds the four sets: 48 identities in 40 poses each, seeds 21-24; the fourth's
poses also make free turns, ``poses.with_free_turns``, as MPFB's IK does.) About 0.35 s a body on
2 CPU cores: 7,619 bodies used (of 7,680: a body whose reading the space of bodies does not hold
is left out), 44 minutes. The corrector belongs to the weights it read with
(their ``weights.digest`` is stored): with other weights the refinement runs without it.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from ..files import atomic_path
from ..fitting import load_rig
from ..placement import to_canonical
from ..prior import polar_rotation, vector_from_rotation
from ..template import load_template
from ..weights import WEIGHTS_PATH, digest, load_model
from .dataset import load_dataset

# the body bones corrected; the fingers, toes and eyes turn with their nearest one of them
BONES = (
    "root",
    *[
        f"{b}.{s}"
        for s in "LR"
        for b in ("pelvis", "upperleg01", "upperleg02", "lowerleg01", "lowerleg02", "foot")
    ],
    "spine05",
    "spine04",
    "spine03",
    "spine02",
    "spine01",
    *[
        f"{b}.{s}"
        for s in "LR"
        for b in (
            "clavicle",
            "shoulder01",
            "upperarm01",
            "upperarm02",
            "lowerarm01",
            "lowerarm02",
            "wrist",
        )
    ],
    "neck01",
    "neck02",
    "neck03",
    "head",
)
SHAPE_COMPONENTS = 32  # the body space's components among the features (all of them)
# the ridge, as a share of the bodies' count on standardised features: on bodies of identities
# held out of the fit (a sixth of 3,840) the turns were 2.98 degrees off the true rest's as read,
# 1.79 / 1.78 / 1.81 / 1.89 corrected at 0.01 / 0.03 / 0.1 / 0.3 (the hard set, all of it: 1.99 ->
# 1.50 / 1.49 / 1.47 / 1.47)
RIDGE = 0.05


def pairs(path: str | Path, model, log=print) -> dict[str, np.ndarray]:
    """Each labelled posed body of an ExtAnny set: the rig's turns fitted from its settled
    reading (``Rs``) and from its true rest (``Rt``), the settled reading's features."""
    from .. import refine, skinning

    ds = load_dataset(path)
    t = load_template()
    bones = bone_indices()
    rs, rt, x = [], [], []
    t0 = time.time()
    for a in range(ds.meta["labelled_identities"]):
        rest = np.asarray(ds.vertices[ds.find(a, 0)], dtype=np.float64)
        rest = rest - t.pelvis(rest)
        for p in range(1, len(ds.meta["poses"])):
            try:
                posed = np.asarray(ds.vertices[ds.find(a, p)], dtype=np.float64)
            except KeyError:  # a pose the set rejected for this identity
                continue
            can = to_canonical(posed)[0]
            read = refine.source_at_rest(can, refine.read_at_rest(model, can))
            settled = skinning.settled_rest(can, read)
            if np.shares_memory(settled, read):  # not a body the space holds: never corrected
                continue
            fit = skinning.bone_turns(can, settled)
            rs.append(fit.rotation)
            rt.append(skinning.bone_turns(can, rest).rotation)
            x.append(skinning.corrector_features(fit.rotation, settled, bones, SHAPE_COMPONENTS))
        log(f"{path}: identity {a + 1}, {len(rs)} bodies, {time.time() - t0:.0f} s")
    return {"Rs": np.asarray(rs), "Rt": np.asarray(rt), "x": np.asarray(x)}


def bone_indices() -> np.ndarray:
    names = list(load_rig().bones)
    return np.array([names.index(b) for b in BONES], dtype=np.intp)


def carriers(bones: np.ndarray) -> np.ndarray:
    """(rig bones,) each rig bone's nearest ancestor (or itself) among ``bones``, as an index."""
    from ..skinning import _tables

    parents = _tables().parents
    where = {int(b): k for k, b in enumerate(bones)}
    out = np.zeros(len(parents), dtype=np.intp)
    for j in range(len(parents)):
        k = j
        while k not in where:
            k = int(parents[k])
        out[j] = where[k]
    return out


def local_errors(rs: np.ndarray, rt: np.ndarray, bones: np.ndarray) -> np.ndarray:
    """(n, 3k): each bone's turn from the fitted rotation to the true one, in its own frame."""
    d = np.swapaxes(rs[:, bones], -1, -2) @ rt[:, bones]
    return vector_from_rotation(polar_rotation(d)).reshape(len(rs), -1)


def fit(x: np.ndarray, y: np.ndarray, ridge: float = RIDGE):
    """(mean, scale, weights (f + 1, outputs)) of the ridge regression of y on standardised x."""
    mean, scale = x.mean(0), x.std(0) + 1e-9
    z = np.concatenate([(x - mean) / scale, np.ones((len(x), 1))], 1)
    reg = ridge * len(z) * np.eye(z.shape[1])
    reg[-1, -1] = 0.0  # the constant is not shrunk
    return mean, scale, np.linalg.solve(z.T @ z + reg, z.T @ y)


def build(sets, out: Path, weights: Path = WEIGHTS_PATH, ridge: float = RIDGE) -> dict:
    model = load_model(weights)
    bones = bone_indices()
    got = [pairs(s, model) for s in sets]
    rs, rt, x = (np.concatenate([g[k] for g in got]) for k in ("Rs", "Rt", "x"))
    # a fit that diverged would make the whole solution NaN
    ok = np.isfinite(rs).all((1, 2, 3)) & np.isfinite(rt).all((1, 2, 3)) & np.isfinite(x).all(1)
    rs, rt, x = rs[ok], rt[ok], x[ok]
    mean, scale, w = fit(x, local_errors(rs, rt, bones), ridge)
    with atomic_path(out) as tmp:
        np.savez_compressed(
            tmp,
            bones=bones.astype(np.int32),
            carrier=carriers(bones).astype(np.int32),
            mean=mean.astype(np.float32),
            scale=scale.astype(np.float32),
            weights=w.astype(np.float32),
            shape_components=np.int32(SHAPE_COMPONENTS),
            digest=np.array(digest(model)),
        )
    return {"out": str(out), "bodies": len(x), "features": x.shape[1], "ridge": ridge}


def main(argv=None) -> None:
    from ..skinning import CORRECTOR_PATH

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("sets", nargs="+", help="ExtAnny sets that the weights never trained on")
    p.add_argument("--weights", type=Path, default=WEIGHTS_PATH)
    p.add_argument("--ridge", type=float, default=RIDGE)
    p.add_argument("-o", "--out", type=Path, default=CORRECTOR_PATH)
    a = p.parse_args(argv)
    print(json.dumps(build(a.sets, a.out, a.weights, a.ridge), indent=1))


if __name__ == "__main__":
    main()
