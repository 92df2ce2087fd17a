"""The paper's up-sampling (section 3.4), for the resolution comparison of the README.

The network predicts the 2,297 level-1 vertices. The paper then places the other vertices at the
centroid of their neighbours and moves them to the identity target's local Laplacian coordinates
while the predicted vertices stay put. NIT instead adds the level-1 offsets, carried by barycentric
up-sampling, to the full-resolution base (the rotation prior). ``LaplacianUpsampler`` is the paper's
way, so that both can be measured on the same outputs.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla
import torch

from ..geometry import LocalLaplacian, local_frames, reference_neighbors, uniform_laplacian
from ..template import Template, load_template


class LaplacianUpsampler:
    """Level-1 vertices (2,297, 3) -> the full template (13,718, 3): the level-1 vertices fixed, the
    others solving min Σ_i |(L X)_i - R_i δ_i|² with L the uniform Laplacian, δ the identity
    target's local Laplacian coordinates and R_i the result's own vertex frames (re-estimated
    ``iters`` times, starting from barycentric up-sampling, as the paper's centroid step).
    Factorised once per template."""

    def __init__(self, template: Template | None = None):
        t = template or load_template()
        n = t.n_vertices
        self.kept = t.levels[1].down.indices.astype(np.int64)
        self.free = np.setdiff1d(np.arange(n), self.kept)
        lap = uniform_laplacian(t.faces, n).tocsc()
        self.l_free, self.l_kept = lap[:, self.free].tocsr(), lap[:, self.kept].tocsr()
        self.lu = spla.splu((self.l_free.T @ self.l_free).tocsc())
        self.local = LocalLaplacian(t.faces, n)
        self.faces_t = torch.as_tensor(t.faces)
        self.ref = torch.as_tensor(reference_neighbors(t.faces, n))
        self.up = t.levels[1].up

    def __call__(self, level1: np.ndarray, identity: np.ndarray, iters: int = 2) -> np.ndarray:
        level1 = np.asarray(level1, dtype=np.float64)
        delta = self.local(torch.from_numpy(np.asarray(identity, dtype=np.float64))[None])[
            0
        ].numpy()
        x = self.up @ level1
        fixed = self.l_kept @ level1
        for _ in range(iters):
            frames = local_frames(torch.from_numpy(x)[None], self.faces_t, self.ref)[
                0
            ].numpy()  # rows t, b, n
            # δ back in world axes, in the result's frames
            target = np.einsum("vji,vj->vi", frames, delta)
            x[self.free] = self.lu.solve(self.l_free.T @ (target - fixed))
            x[self.kept] = level1
        return x.astype(np.float32)
