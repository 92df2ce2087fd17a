"""MakeHuman / MPFB characters: their 19,158-vertex base mesh carries helper geometry (clothes and
hair proxies, joint cubes) that the 13,718-vertex template lacks. A result on the template is
written back to all 19,158 vertices, the helpers following their nearest template vertices."""

from __future__ import annotations

import numpy as np

from .surface import Follower
from .template import N_BASE_MESH_VERTICES, Template, load_template

K_NEIGHBOURS = 4


class HelperFollower:
    """Built from the character's own 19,158-vertex mesh; ``apply`` maps a template result back.

    Each helper vertex follows its 4 nearest template vertices (``surface.Follower``): it moves
    with the surface under it, rigidly where the surface moves rigidly.
    """

    def __init__(self, base_mesh: np.ndarray, template: Template | None = None):
        self.t = template or load_template()
        base = np.asarray(base_mesh, dtype=np.float64)
        if base.shape != (N_BASE_MESH_VERTICES, 3):
            raise ValueError(
                f"expected the ({N_BASE_MESH_VERTICES}, 3) MakeHuman base mesh, got {base.shape}"
            )
        self.map = self.t.base_mesh_vertex_indices
        self.helpers = np.setdiff1d(np.arange(N_BASE_MESH_VERTICES), self.map)
        self.base = base
        body = base[self.map]
        dist, nearest = _nearest(body, base[self.helpers], K_NEIGHBOURS)
        self.follower = Follower(body, self.t.faces, base[self.helpers], dist, nearest)

    def apply(self, result: np.ndarray) -> np.ndarray:
        """(13718, 3) template result -> (19158, 3) base mesh, helpers following. float32."""
        r = np.asarray(result, dtype=np.float64)
        out = np.empty_like(self.base)
        out[self.map] = r
        out[self.helpers] = self.follower.apply(r)
        return out.astype(np.float32)


def _nearest(
    points: np.ndarray, queries: np.ndarray, k: int, chunk: int = 256
) -> tuple[np.ndarray, np.ndarray]:
    """(distances, indices), each (Q, k), of the k nearest points to every query, nearest first: a
    brute-force search in chunks (numpy only; ~0.5 s for 5,440 helpers on 13,718 vertices)."""
    dist = np.empty((len(queries), k))
    idx = np.empty((len(queries), k), dtype=np.int64)
    sq = (points**2).sum(1)
    for s in range(0, len(queries), chunk):
        q = queries[s : s + chunk]
        d2 = sq[None, :] - 2.0 * q @ points.T + (q**2).sum(1)[:, None]
        part = np.argpartition(d2, k, axis=1)[:, :k]
        order = np.argsort(np.take_along_axis(d2, part, 1), axis=1)
        idx[s : s + chunk] = np.take_along_axis(part, order, 1)
        dist[s : s + chunk] = np.sqrt(
            np.maximum(np.take_along_axis(d2, idx[s : s + chunk], 1), 0.0)
        )
    return dist, idx
