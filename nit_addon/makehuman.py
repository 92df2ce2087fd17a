"""MakeHuman / MPFB characters: their 19,158-vertex base mesh carries helper geometry (clothes and
hair proxies, joint cubes) that the 13,718-vertex template lacks. A result on the template is written
back to all 19,158 vertices, the helpers following their nearest template vertices."""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree

from .geometry import local_frames, reference_neighbors
from .template import N_BASE_MESH_VERTICES, Template, load_template

K_NEIGHBOURS = 4


class HelperFollower:
    """Built from the character's own 19,158-vertex mesh; ``apply`` maps a template result back.

    Each helper vertex stores its offset from each of its 4 nearest template vertices, in that
    vertex's local frame (normal, tangent, bitangent), and is placed at the inverse-distance blend of
    those offsets carried by the result's frames: it moves with the surface under it, rigidly where
    the surface moves rigidly.
    """

    def __init__(self, base_mesh: np.ndarray, template: Template | None = None):
        self.t = template or load_template()
        base = np.asarray(base_mesh, dtype=np.float64)
        if base.shape != (N_BASE_MESH_VERTICES, 3):
            raise ValueError(f"expected the ({N_BASE_MESH_VERTICES}, 3) MakeHuman base mesh, got {base.shape}")
        self.map = self.t.base_mesh_vertex_indices
        self.helpers = np.setdiff1d(np.arange(N_BASE_MESH_VERTICES), self.map)
        self.base = base
        body = base[self.map]
        self._faces = torch.as_tensor(self.t.faces)
        self._ref = torch.as_tensor(reference_neighbors(self.t.faces, self.t.n_vertices))
        dist, self.nearest = cKDTree(body).query(base[self.helpers], k=K_NEIGHBOURS)
        w = 1.0 / np.maximum(dist, 1e-6)
        self.weights = w / w.sum(axis=1, keepdims=True)
        frames = self._frames(body)[self.nearest]  # (H, K, 3, 3) rows t, b, n
        self.local = np.einsum("hkij,hkj->hki", frames, base[self.helpers][:, None, :] - body[self.nearest])

    def _frames(self, verts: np.ndarray) -> np.ndarray:
        return local_frames(torch.from_numpy(verts)[None], self._faces, self._ref)[0].numpy()

    def apply(self, result: np.ndarray) -> np.ndarray:
        """(13718, 3) template result -> (19158, 3) base mesh, helpers following. float32."""
        r = np.asarray(result, dtype=np.float64)
        out = np.empty_like(self.base)
        out[self.map] = r
        frames = self._frames(r)[self.nearest]
        world = np.einsum("hkji,hkj->hki", frames, self.local)  # frames are orthonormal: inverse = transpose
        out[self.helpers] = ((r[self.nearest] + world) * self.weights[:, :, None]).sum(axis=1)
        return out.astype(np.float32)
