"""Bodies on meshes of our own making, with exact ground truth in every pose: each new vertex is a
fixed combination of template vertices, so the same map applied to any posed template body gives
the body on the new mesh exactly (anny's own retopologies are ``BodyModel(topology=...)``).

- ``coarse``: the template's hierarchy level 1 (2,297 vertices, the paper's working resolution),
  vertices shuffled;
- ``subdivided``: every triangle split in four at its edges' midpoints (about 55k vertices),
  vertices shuffled.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..template import load_template


@dataclass(frozen=True)
class Remesh:
    faces: np.ndarray  # (F, 3) int64 on the new mesh
    weights: sp.csr_matrix  # (V_new, 13718): new vertices from template vertices

    def apply(self, verts: np.ndarray) -> np.ndarray:
        """(..., 13718, 3) template bodies -> (..., V_new, 3) on this mesh, float64."""
        v = np.asarray(verts, dtype=np.float64)
        if v.ndim == 2:
            return np.asarray(self.weights @ v)
        return np.stack([np.asarray(self.weights @ x) for x in v])

    @property
    def n_vertices(self) -> int:
        return self.weights.shape[0]


def _shuffled(faces: np.ndarray, weights: sp.csr_matrix, seed: int) -> Remesh:
    n = weights.shape[0]
    perm = np.random.default_rng(seed).permutation(n)  # new vertex k is old vertex perm[k]
    inverse = np.empty(n, dtype=np.int64)
    inverse[perm] = np.arange(n)
    return Remesh(inverse[faces], weights[perm].tocsr())


def coarse(seed: int = 0) -> Remesh:
    t = load_template()
    kept = t.arrays["kept_1"].astype(np.int64)
    w = sp.csr_matrix(
        (np.ones(len(kept)), (np.arange(len(kept)), kept)), shape=(len(kept), t.n_vertices)
    )
    return _shuffled(t.levels[1].faces.astype(np.int64), w, seed)


def subdivided(seed: int = 0) -> Remesh:
    t = load_template()
    f = t.faces
    n = t.n_vertices
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    uniq, inv = np.unique(edges, axis=0, return_inverse=True)
    inv = inv.reshape(3, -1).T + n  # (F, 3) midpoint vertex of edges 01, 12, 20
    rows = np.concatenate([np.arange(n), np.repeat(np.arange(len(uniq)) + n, 2)])
    cols = np.concatenate([np.arange(n), uniq.ravel()])
    vals = np.concatenate([np.ones(n), np.full(2 * len(uniq), 0.5)])
    w = sp.csr_matrix((vals, (rows, cols)), shape=(n + len(uniq), n))
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    ab, bc, ca = inv[:, 0], inv[:, 1], inv[:, 2]
    faces = np.concatenate(
        [np.stack(x, 1) for x in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))]
    )
    return _shuffled(faces, w, seed)
