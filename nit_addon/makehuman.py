"""MakeHuman / MPFB characters: their 19,158-vertex base mesh carries helper geometry (clothes and
hair proxies, joint cubes) that the 13,718-vertex template lacks. A result on the template is
written back to all 19,158 vertices, the helpers following their nearest template vertices."""

from __future__ import annotations

import numpy as np

from .template import N_BASE_MESH_VERTICES, Template, load_template

K_NEIGHBOURS = 4


class HelperFollower:
    """Built from the character's own 19,158-vertex mesh; ``apply`` maps a template result back.

    Each helper vertex stores its offset from each of its 4 nearest template vertices, in that
    vertex's local frame (normal, tangent, bitangent), and is placed at the inverse-distance blend
    of those offsets carried by the result's frames: it moves with the surface under it, rigidly
    where the surface moves rigidly.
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
        self._ref = _lowest_neighbour(self.t.faces, self.t.n_vertices)
        dist, self.nearest = _nearest(body, base[self.helpers], K_NEIGHBOURS)
        w = 1.0 / np.maximum(dist, 1e-6)
        self.weights = w / w.sum(axis=1, keepdims=True)
        frames = self._frames(body)[self.nearest]  # (H, K, 3, 3) rows t, b, n
        self.local = np.einsum(
            "hkij,hkj->hki", frames, base[self.helpers][:, None, :] - body[self.nearest]
        )

    def _frames(self, verts: np.ndarray) -> np.ndarray:
        """Per-vertex frames, rows (tangent, bitangent, normal): the area-weighted normal, and the
        direction to the vertex's lowest-index neighbour in the tangent plane (the frames of
        ``geometry.local_frames``, here in numpy so that this runs without torch)."""
        f = self.t.faces
        face_n = np.cross(verts[f[:, 1]] - verts[f[:, 0]], verts[f[:, 2]] - verts[f[:, 0]])
        n = np.stack(
            [np.bincount(f.ravel(), np.repeat(face_n[:, i], 3), len(verts)) for i in range(3)],
            axis=1,
        )
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        e = verts[self._ref] - verts
        t = e - (e * n).sum(1, keepdims=True) * n
        t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
        return np.stack([t, np.cross(n, t), n], axis=1)

    def apply(self, result: np.ndarray) -> np.ndarray:
        """(13718, 3) template result -> (19158, 3) base mesh, helpers following. float32."""
        r = np.asarray(result, dtype=np.float64)
        out = np.empty_like(self.base)
        out[self.map] = r
        frames = self._frames(r)[self.nearest]
        # frames are orthonormal: inverse = transpose
        world = np.einsum("hkji,hkj->hki", frames, self.local)
        out[self.helpers] = ((r[self.nearest] + world) * self.weights[:, :, None]).sum(axis=1)
        return out.astype(np.float32)


def _lowest_neighbour(faces: np.ndarray, n: int) -> np.ndarray:
    """(n,) each vertex's lowest-index 1-ring neighbour (``geometry.reference_neighbors``, numpy
    only)."""
    a = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    a = np.concatenate([a, a[:, ::-1]])
    out = np.full(n, n, dtype=np.int64)
    np.minimum.at(out, a[:, 0], a[:, 1])
    return out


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
