"""Mesh geometry on the fixed template topology: Laplacian, local frames, local Laplacian
coordinates (paper section 3.2), Procrustes alignment and the error metrics of section 4.

Everything that the losses differentiate through is torch; the rest is numpy. Shapes are given as
(B, V, 3) with V the vertex count of whatever level of the hierarchy the faces describe.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import torch


def vertex_adjacency(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Symmetric 0/1 vertex adjacency, (V, V) csr, from (F, 3) int triangles."""
    f = np.asarray(faces, dtype=np.int64)
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
    adj = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_vertices, n_vertices)).tocsr()
    adj.data[:] = 1.0
    return adj


def connected_components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """(V,) int component label per vertex, labels ordered by decreasing component size."""
    _, labels = sp.csgraph.connected_components(vertex_adjacency(faces, n_vertices), directed=False)
    sizes = np.bincount(labels)
    rank = np.empty_like(sizes)
    rank[np.argsort(-sizes, kind="stable")] = np.arange(len(sizes))
    return rank[labels]


def uniform_laplacian(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """L = I - D^-1 A, so that (L @ X)_i = x_i - mean of x_j over the 1-ring of i. (V, V) csr."""
    adj = vertex_adjacency(faces, n_vertices)
    deg = np.asarray(adj.sum(axis=1)).ravel()
    if np.any(deg == 0):
        raise ValueError(f"{int(np.sum(deg == 0))} vertices belong to no triangle")
    return (sp.identity(n_vertices, format="csr") - sp.diags(1.0 / deg) @ adj).tocsr()


def scipy_to_torch(m: sp.spmatrix, dtype=torch.float32) -> torch.Tensor:
    """A scipy sparse matrix as a coalesced torch sparse COO tensor."""
    coo = m.tocoo()
    idx = torch.from_numpy(np.vstack([coo.row, coo.col]).astype(np.int64))
    return torch.sparse_coo_tensor(
        idx, torch.from_numpy(coo.data).to(dtype), coo.shape, check_invariants=False
    ).coalesce()


def sparse_apply(m: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Apply a sparse (V', V) matrix to every mesh of a batch: (B, V, C) -> (B, V', C)."""
    b, v, c = x.shape
    flat = x.permute(1, 0, 2).reshape(v, b * c)
    return torch.sparse.mm(m, flat).reshape(m.shape[0], b, c).permute(1, 0, 2)


def vertex_normals(verts: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Area-weighted unit vertex normals. verts (B, V, 3), faces (F, 3) long -> (B, V, 3)."""
    v0, v1, v2 = (verts[:, faces[:, k]] for k in range(3))
    face_n = torch.cross(v1 - v0, v2 - v0, dim=-1)  # length = 2 * area: area weighting for free
    n = torch.zeros_like(verts)
    for k in range(3):
        n = n.index_add(1, faces[:, k], face_n)
    return torch.nn.functional.normalize(n, dim=-1, eps=1e-12)


def reference_neighbors(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """For each vertex, one fixed 1-ring neighbour (the lowest index) that orients its tangent
    frame."""
    adj = vertex_adjacency(faces, n_vertices)
    return np.array(
        [adj.indices[adj.indptr[i] : adj.indptr[i + 1]].min() for i in range(n_vertices)]
    )


def local_frames(verts: torch.Tensor, faces: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Per-vertex orthonormal frames with rows (tangent, bitangent, normal). (B, V, 3) -> (B, V, 3,
    3).

    The normal is the area-weighted vertex normal; the tangent is the direction to the vertex's
    reference neighbour projected into the tangent plane. Both move with the surface, so any rigid
    motion of the mesh rotates every frame with it.
    """
    n = vertex_normals(verts, faces)
    e = verts[:, ref] - verts
    t = torch.nn.functional.normalize(e - (e * n).sum(-1, keepdim=True) * n, dim=-1, eps=1e-12)
    b = torch.cross(n, t, dim=-1)
    return torch.stack([t, b, n], dim=-2)


class LocalLaplacian:
    """Local Laplacian coordinates Δ_loc (section 3.2): Δ = L M expressed in per-vertex local
    frames.

    Δ_loc is invariant to rigid motions and changes little under near-isometric deformation (pose),
    so it measures identity. Call it on (B, V, 3) float tensors in metres; returns (B, V, 3).
    """

    def __init__(self, faces: np.ndarray, n_vertices: int):
        self.n_vertices = n_vertices
        self.faces = torch.as_tensor(np.asarray(faces, dtype=np.int64))
        self.ref = torch.as_tensor(reference_neighbors(faces, n_vertices))
        # L M = M - (A M) / deg with a 0/1 adjacency A: exact in any float type, so that a
        # translation cancels to rounding error (a float32 copy of L's 1/deg entries would not sum
        # rows to zero)
        adj = vertex_adjacency(faces, n_vertices)
        self.adjacency = scipy_to_torch(adj)
        self.inv_degree = torch.from_numpy(1.0 / np.asarray(adj.sum(axis=1), dtype=np.float64))

    def to(self, device) -> LocalLaplacian:
        """Its index and matrix tensors on ``device`` (in place); returns self."""
        self.faces, self.ref = self.faces.to(device), self.ref.to(device)
        self.adjacency, self.inv_degree = self.adjacency.to(device), self.inv_degree.to(device)
        return self

    def __call__(self, verts: torch.Tensor) -> torch.Tensor:
        mean = sparse_apply(self.adjacency.to(verts.dtype), verts) * self.inv_degree.to(verts.dtype)
        lap = verts - mean
        frames = local_frames(verts, self.faces, self.ref)
        return torch.einsum("bvij,bvj->bvi", frames, lap)


def procrustes_align(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Rigidly align each src mesh onto its dst (rotation + translation, no scale, no reflection).

    src, dst: (B, V, 3) or (V, 3) in metres. Returns src aligned, same shape, float64.
    """
    single = np.ndim(src) == 2
    a = np.asarray(src, dtype=np.float64).reshape(-1, *np.shape(src)[-2:])
    b = np.asarray(dst, dtype=np.float64).reshape(a.shape)
    ca, cb = a.mean(axis=1, keepdims=True), b.mean(axis=1, keepdims=True)
    h = np.einsum("bvi,bvj->bij", a - ca, b - cb)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("bij,bjk->bik", u, vt)))
    fix = np.ones((len(a), 3))
    fix[:, 2] = d
    r = np.einsum("bij,bj,bjk->bik", u, fix, vt)  # rotation applied as row vectors: x @ r
    out = np.einsum("bvi,bij->bvj", a - ca, r) + cb
    return out[0] if single else out


def per_vertex_error_mm(pred: np.ndarray, gt: np.ndarray, align: bool = True) -> np.ndarray:
    """Per-vertex L2 error in millimetres after Procrustes alignment of pred onto gt. (B, V) or
    (V,)."""
    p = procrustes_align(pred, gt) if align else np.asarray(pred, dtype=np.float64)
    return 1000.0 * np.linalg.norm(p - np.asarray(gt, dtype=np.float64), axis=-1)


def mean_vertex_error_mm(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """The paper's metric (section 4): mean per-vertex L2 distance after Procrustes, mm. (B,) or
    scalar."""
    return per_vertex_error_mm(pred, gt).mean(axis=-1)


def pmd(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """NPT's Pointwise Mesh Euclidean Distance (Wang et al., CVPR 2020): the mean squared vertex
    distance in m², each mesh first centred on its bounding-box centre as NPT's evaluation does (no
    rotation). NPT reports it multiplied by 1e4. (B,) or scalar.
    """
    p, g = (np.asarray(x, dtype=np.float64) for x in (pred, gt))
    centre = lambda x: x - 0.5 * (x.max(axis=-2, keepdims=True) + x.min(axis=-2, keepdims=True))  # noqa: E731
    return ((centre(p) - centre(g)) ** 2).sum(axis=-1).mean(axis=-1)
