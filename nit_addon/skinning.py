"""The rig route of the refinement: a pose read as the shipped rig's bone turns, and put on the
identity by linear blend skinning.

Where two bodies share a rig, posing one as the other is exact. NIT is given meshes, not rigs, but
every body it reads is on the MakeHuman template (directly, or through its registration), and the
shipped rig (``assets/rig.npz``: anny's bone tree, skinning weights and bone heads as a linear
function of a 32-component shape space) skins that template. So:

1. **The source's rest** is the network's reading of it, N(neutral, S): the refinement's reverse
   question already asks it (``refine.answers``). Its joints are the rig's bone heads for its
   projection onto the shape space (``joints``).
2. **The bone turns** (``bone_turns``): each bone's world rotation from the rest vertices it
   dominates to the posed ones (Kabsch), in tree order, as a start; then all of them and a
   translation by L-BFGS on FIT_VERTICES of the body, the posed source against the skinned rest.
3. **The identity** at rest is skinned with those turns about its own joints (``skinned``): its
   own vertices, so its shape is kept exactly and only the pose comes from the fit.

Without the network's rest (the rig's shape fitted together with the turns) the turns absorb the
build: a fit 2.4 mm from the source on pose-test, posed onto the source's own true rest body 8-17
mm off. Measured in the README. torch and numpy; no anny.
"""

from __future__ import annotations

from functools import cache
from typing import NamedTuple

import numpy as np
import torch

from .fitting import Rig, load_rig
from .prior import polar_rotation

FIT_VERTICES = 3000  # body vertices the L-BFGS fit compares (every vertex: the same to 0.1 mm)
FIT_STEPS = 30  # its iterations (100: 0.3 mm better on pose-test, three times the time)
DOMINANT = 0.6  # a vertex belongs to a bone's Kabsch start where its weight is at least this
MIN_DOMINATED = 12  # a bone with fewer such vertices starts with its parent's rotation


class _RigTables(NamedTuple):
    """What the route takes from the rig, made once."""

    rig: Rig
    project: np.ndarray  # (32, 3V) float64: rest vertices minus the mean -> shape coefficients
    mean: np.ndarray  # (V, 3) float64
    heads_mean: np.ndarray  # (bones, 3) float64
    heads_basis: np.ndarray  # (32, bones, 3) float64
    dominated: list[np.ndarray]  # each bone's vertices (DOMINANT)
    order: np.ndarray  # bones, parents before children
    subset: torch.Tensor  # FIT_VERTICES vertex indices


@cache
def _tables() -> _RigTables:
    rig = load_rig()
    basis = rig.basis.double().numpy().reshape(rig.n_components, -1)
    weights = rig.weights.numpy()
    depth: list[int] = []
    for p in rig.parents:
        depth.append(0 if p < 0 else depth[p] + 1)
    n = len(weights)
    pick = np.sort(np.random.default_rng(0).choice(n, min(FIT_VERTICES, n), replace=False))
    return _RigTables(
        rig,
        np.linalg.pinv(basis.T),
        rig.mean.double().numpy(),
        rig.heads_mean.double().numpy(),
        rig.heads_basis.double().numpy(),
        [np.flatnonzero(weights[:, k] >= DOMINANT) for k in range(len(rig.parents))],
        np.argsort(depth, kind="stable"),
        torch.from_numpy(pick),
    )


def joints(rest: np.ndarray) -> np.ndarray:
    """(bones, 3) float64: the rig's bone heads for a (V, 3) body at rest, through its projection
    onto the rig's shape space."""
    t = _tables()
    beta = t.project @ (np.asarray(rest, dtype=np.float64) - t.mean).ravel()
    return t.heads_mean + np.einsum("k,kbi->bi", beta, t.heads_basis)


def _log(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) of rotation matrices (..., 3, 3)."""
    cos = np.clip((np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    v = np.stack(
        [r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1
    )
    s = np.sin(theta)
    f = np.where(s > 1e-6, theta / (2.0 * np.maximum(s, 1e-12)), 0.5)
    return v * f[..., None]


def _start(posed: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """(bones, 3) local turns as a start: each bone's world rotation by Kabsch of the vertices it
    dominates, rest onto posed, in tree order (a bone dominating too few takes its parent's)."""
    t = _tables()
    parents = t.rig.parents
    world = np.zeros((len(parents), 3, 3))
    for k in t.order:
        idx = t.dominated[k]
        if len(idx) >= MIN_DOMINATED:
            a = rest[idx] - rest[idx].mean(0)
            b = posed[idx] - posed[idx].mean(0)
            world[k] = polar_rotation((b.T @ a)[None])[0]
        else:
            world[k] = world[parents[k]] if parents[k] >= 0 else np.eye(3)
    local = np.stack([world[k] if p < 0 else world[p].T @ world[k] for k, p in enumerate(parents)])
    return _log(local)


class Turns(NamedTuple):
    """A pose as the rig's bone turns."""

    rotvec: np.ndarray  # (bones, 3) float64, local turns (``Rig.transforms``)
    trans: np.ndarray  # (3,) float64, added after skinning
    residual_mm: (
        float  # mean distance of the skinned rest from the posed body, on the fit's vertices
    )


def bone_turns(posed: np.ndarray, rest: np.ndarray, steps: int = FIT_STEPS) -> Turns:
    """The rig's bone turns that skin ``rest`` (V, 3, the same body at rest, about its
    ``joints``) onto ``posed`` (V, 3)."""
    t = _tables()
    posed = np.array(posed, dtype=np.float64)  # copies: torch takes writable arrays only
    rest = np.array(rest, dtype=np.float64)
    heads = torch.from_numpy(joints(rest))
    sub = t.subset
    rest_sub = torch.from_numpy(rest)[sub]
    target = torch.from_numpy(posed)[sub]
    rv = torch.from_numpy(_start(posed, rest)).requires_grad_(True)
    trans = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([rv, trans], lr=1, max_iter=steps, line_search_fn="strong_wolfe")

    def skinned_sub() -> torch.Tensor:
        return t.rig.skin(rest_sub, *t.rig.transforms(rv, heads), sub) + trans

    def closure():
        opt.zero_grad()
        loss = ((skinned_sub() - target) ** 2).sum(-1).mean() * 1e4  # cm^2: a well-scaled loss
        loss.backward()
        return loss

    with torch.enable_grad():
        opt.step(closure)
    with torch.no_grad():
        residual = float((skinned_sub() - target).norm(dim=-1).mean()) * 1000.0
    return Turns(rv.detach().numpy(), trans.detach().numpy(), residual)


def skinned(rest: np.ndarray, turns: Turns) -> np.ndarray:
    """(V, 3) float64: a (V, 3) body at rest posed by ``turns`` about its own ``joints``."""
    rig = _tables().rig
    rest = np.array(rest, dtype=np.float64)  # a copy: torch takes writable arrays only
    with torch.no_grad():
        rw, tw = rig.transforms(torch.from_numpy(turns.rotvec), torch.from_numpy(joints(rest)))
        out = rig.skin(torch.from_numpy(rest), rw, tw).numpy()
    return out + turns.trans


def transfer(source: np.ndarray, source_rest: np.ndarray, identity: np.ndarray) -> np.ndarray:
    """(V, 3) float64: ``identity`` (at rest) in the pose of ``source``, whose body at rest is
    (estimated as) ``source_rest``."""
    return skinned(identity, bone_turns(source, source_rest))
