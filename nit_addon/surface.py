"""Points on and near triangle meshes of any topology: closest points on triangles, vertex frames,
and ``Follower``, points that ride on a surface as it deforms. numpy (and scipy's k-d tree where
given many points); no torch.
"""

from __future__ import annotations

import numpy as np


def face_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(F, 3) unnormalised triangle normals (their length is twice the area)."""
    v0 = verts[faces[:, 0]]
    return np.cross(verts[faces[:, 1]] - v0, verts[faces[:, 2]] - v0)


def vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) area-weighted unit vertex normals (a vertex in no triangle gets a zero normal)."""
    fn = face_normals(verts, faces)
    n = np.stack(
        [np.bincount(faces.ravel(), np.repeat(fn[:, i], 3), len(verts)) for i in range(3)], axis=1
    )
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """(E, 2) the edges of (F, 3) triangles, each once, lower index first; none from a vertex to
    itself (a degenerate triangle's)."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    return e[e[:, 0] != e[:, 1]]


def lowest_neighbour(faces: np.ndarray, n: int) -> np.ndarray:
    """(n,) each vertex's lowest-index 1-ring neighbour (``geometry.reference_neighbors``, numpy
    only); n for a vertex in no triangle."""
    a = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    a = np.concatenate([a, a[:, ::-1]])
    out = np.full(n, n, dtype=np.int64)
    np.minimum.at(out, a[:, 0], a[:, 1])
    return out


def vertex_frames(verts: np.ndarray, faces: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """(V, 3, 3) per-vertex frames, rows (tangent, bitangent, normal): the area-weighted normal,
    and the direction to the vertex's reference neighbour ``ref`` in the tangent plane."""
    n = vertex_normals(verts, faces)
    padded = np.concatenate([verts, verts[:1]])  # a vertex in no triangle refers to vertex 0
    e = padded[np.minimum(ref, len(verts))] - verts
    t = e - (e * n).sum(1, keepdims=True) * n
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    return np.stack([t, np.cross(n, t), n], axis=1)


class Follower:
    """Points bound to a surface's vertices: each stores its offset from each of its k nearest
    vertices in that vertex's frame (``vertex_frames``), and ``apply`` places it at the
    inverse-distance blend of those offsets carried by a deformed surface's frames. It moves with
    the surface under it, rigidly where the surface moves rigidly, and lands exactly where it was on
    the surface it was bound to.

    surface: (V, 3) the surface it is bound on; faces its triangles; points (P, 3); dist, nearest
    (P, k) the distances to and indices of each point's k nearest surface vertices, nearest first.
    """

    def __init__(self, surface, faces, points, dist, nearest):
        self.faces = np.asarray(faces, dtype=np.int64)
        surface = np.asarray(surface, dtype=np.float64)
        self.ref = lowest_neighbour(self.faces, len(surface))
        self.nearest = nearest
        w = 1.0 / np.maximum(dist, 1e-6)
        self.weights = w / w.sum(axis=1, keepdims=True)
        frames = vertex_frames(surface, self.faces, self.ref)[nearest]  # (P, k, 3, 3)
        self.local = np.einsum(
            "hkij,hkj->hki", frames, np.asarray(points, np.float64)[:, None, :] - surface[nearest]
        )

    @classmethod
    def restored(cls, faces, n_vertices: int, nearest, weights, local) -> Follower:
        """A follower from the arrays of one built before on a surface of ``n_vertices`` with these
        faces (a saved registration's)."""
        f = cls.__new__(cls)
        f.faces = np.asarray(faces, dtype=np.int64)
        f.ref = lowest_neighbour(f.faces, n_vertices)
        f.nearest, f.weights, f.local = nearest, weights, local
        return f

    def apply(self, surface: np.ndarray) -> np.ndarray:
        """(P, 3) float64: the points on the deformed ``surface`` (V, 3)."""
        r = np.asarray(surface, dtype=np.float64)
        frames = vertex_frames(r, self.faces, self.ref)[self.nearest]
        world = np.einsum("hkji,hkj->hki", frames, self.local)  # orthonormal: inverse = transpose
        return ((r[self.nearest] + world) * self.weights[:, :, None]).sum(axis=1)


def nearest_vertices(points: np.ndarray, queries: np.ndarray, k: int):
    """(distances, indices), each (Q, k), of the k nearest ``points`` to every query (scipy)."""
    from scipy.spatial import cKDTree

    dist, idx = cKDTree(points).query(queries, k=k)
    return dist.reshape(len(queries), k), idx.reshape(len(queries), k).astype(np.int64)


def closest_on_triangles(a: np.ndarray, b: np.ndarray, c: np.ndarray, p: np.ndarray):
    """Barycentric coordinates (N, 3) of the closest point to each p on triangle (a, b, c), all
    (N, 3) (Ericson, Real-Time Collision Detection, 5.1.5, vectorised)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
    bp = p - b
    d3, d4 = (ab * bp).sum(1), (ac * bp).sum(1)
    cp = p - c
    d5, d6 = (ab * cp).sum(1), (ac * cp).sum(1)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 1 / 3)
        w = np.where(denom != 0, vc / denom, 1 / 3)
        bary = np.stack([1 - v - w, v, w], 1)
        # edge and corner regions, the first that holds wins: written last
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
        bary[m] = np.stack([0 * t[m], 1 - t[m], t[m]], 1)
        t = d2 / (d2 - d6)
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        bary[m] = np.stack([1 - t[m], 0 * t[m], t[m]], 1)
        m = (d6 >= 0) & (d5 <= d6)
        bary[m] = (0.0, 0.0, 1.0)
        t = d1 / (d1 - d3)
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        bary[m] = np.stack([1 - t[m], t[m], 0 * t[m]], 1)
        m = (d3 >= 0) & (d4 <= d3)
        bary[m] = (0.0, 1.0, 0.0)
        m = (d1 <= 0) & (d2 <= 0)
        bary[m] = (1.0, 0.0, 0.0)
    return np.nan_to_num(bary, nan=1 / 3)


class Surface:
    """A fixed triangle mesh that answers closest-point queries: (face, barycentric, point,
    distance) for each query, from the ``candidates`` triangles whose centroids are nearest."""

    def __init__(self, verts: np.ndarray, faces: np.ndarray, candidates: int = 12):
        from scipy.spatial import cKDTree

        self.verts = np.asarray(verts, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.k = min(candidates, len(self.faces))
        self.tree = cKDTree(self.verts[self.faces].mean(axis=1))

    def closest(self, queries: np.ndarray, chunk: int = 20000):
        q = np.asarray(queries, dtype=np.float64)
        face = np.empty(len(q), dtype=np.int64)
        bary = np.empty((len(q), 3))
        for s in range(0, len(q), chunk):
            qc = q[s : s + chunk]
            _, cand = self.tree.query(qc, k=self.k)
            cand = cand.reshape(len(qc), self.k)
            tri = self.verts[self.faces[cand]]  # (n, k, 3 corners, 3)
            flat = [tri[:, :, i].reshape(-1, 3) for i in range(3)]
            pq = np.repeat(qc, self.k, axis=0)
            b = closest_on_triangles(*flat, pq)
            pts = b[:, :1] * flat[0] + b[:, 1:2] * flat[1] + b[:, 2:] * flat[2]
            d2 = ((pts - pq) ** 2).sum(1).reshape(len(qc), self.k)
            best = d2.argmin(1)
            rows = np.arange(len(qc))
            face[s : s + chunk] = cand[rows, best]
            bary[s : s + chunk] = b.reshape(len(qc), self.k, 3)[rows, best]
        points = np.einsum("ni,nij->nj", bary, self.verts[self.faces[face]])
        return face, bary, points, np.linalg.norm(points - q, axis=1)
