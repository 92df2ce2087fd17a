"""The mesh hierarchy the network pools over, built once from the template (CoMA, Ranjan et al.
2018): quadric-error edge collapses that keep original vertices, a 0/1 down-sampling matrix that
selects them, barycentric up-sampling onto the coarse surface, and fixed-length spiral
neighbourhoods per level (SpiralNet++, Gong et al. 2019).

numpy + scipy only; run by ``build_assets`` and never at inference time.
"""

from __future__ import annotations

import heapq

import numpy as np
import scipy.sparse as sp

from ..geometry import connected_components, vertex_adjacency


def _plane_quadrics(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 4, 4) sum of the (area-weighted) plane quadrics of each vertex's faces, plus strong
    constraint planes through boundary edges so that holes and open rims keep their outline."""
    v0, v1, v2 = (verts[faces[:, k]] for k in range(3))
    n = np.cross(v1 - v0, v2 - v0)
    area2 = np.linalg.norm(n, axis=1, keepdims=True)
    n = n / np.maximum(area2, 1e-20)
    planes = np.concatenate([n, -(n * v0).sum(1, keepdims=True)], axis=1)
    kf = np.einsum("fi,fj->fij", planes, planes) * area2[:, :, None]
    q = np.zeros((len(verts), 4, 4))
    for k in range(3):
        np.add.at(q, faces[:, k], kf)

    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    uniq, inv, counts = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    face_of_edge = np.tile(np.arange(len(faces)), 3)
    boundary = np.flatnonzero(counts == 1)
    if len(boundary):
        first_face = np.empty(len(uniq), dtype=np.int64)
        first_face[inv.ravel()] = face_of_edge
        a, b = verts[uniq[boundary, 0]], verts[uniq[boundary, 1]]
        e = b - a
        bn = np.cross(e, n[first_face[boundary]])
        w = np.linalg.norm(bn, axis=1, keepdims=True)
        bn = bn / np.maximum(w, 1e-20)
        bp = np.concatenate([bn, -(bn * a).sum(1, keepdims=True)], axis=1)
        kb = np.einsum("fi,fj->fij", bp, bp) * (1e3 * w**2)[:, :, None]
        np.add.at(q, uniq[boundary, 0], kb)
        np.add.at(q, uniq[boundary, 1], kb)
    return q


def qem_decimate(
    verts: np.ndarray, faces: np.ndarray, n_target: int
) -> tuple[np.ndarray, np.ndarray]:
    """Collapse edges in order of quadric error until n_target vertices remain.

    Each collapse merges one endpoint into the other (no new positions), so the coarse vertices are
    a subset of the fine ones. Collapses that would break manifoldness (link condition), flip a
    triangle, or shrink a connected piece below a tetrahedron are skipped.

    verts (V, 3) float, faces (F, 3) int. Returns (kept (V',) int indices into verts, sorted;
    coarse faces (F', 3) int indexing the kept vertices).
    """
    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64).copy()
    nv = len(verts)
    quad = _plane_quadrics(verts, faces)
    comp = connected_components(faces, nv)
    comp_size = np.bincount(comp)
    vert_faces: list[set[int]] = [set() for _ in range(nv)]
    for f, tri in enumerate(faces):
        for v in tri:
            vert_faces[v].add(f)
    face_alive = np.ones(len(faces), dtype=bool)
    alive = np.ones(nv, dtype=bool)
    version = np.zeros(nv, dtype=np.int64)

    def neighbours(v: int) -> set[int]:
        return {int(w) for f in vert_faces[v] for w in faces[f]} - {v}

    def edge_cost(a: int, b: int) -> tuple[float, int, int]:
        q = quad[a] + quad[b]
        pa, pb = np.append(verts[a], 1.0), np.append(verts[b], 1.0)
        ca, cb = pa @ q @ pa, pb @ q @ pb
        return (ca, b, a) if ca <= cb else (cb, a, b)  # (cost, removed, kept)

    heap: list[tuple[float, int, int, int, int]] = []

    def push(a: int, b: int) -> None:
        cost, rem, keep = edge_cost(a, b)
        heapq.heappush(heap, (cost, rem, keep, version[rem], version[keep]))

    edges = np.unique(
        np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1), axis=0
    )
    for a, b in edges:
        push(int(a), int(b))

    def valid(rem: int, keep: int) -> bool:
        if comp_size[comp[rem]] <= 4:
            return False
        shared = vert_faces[rem] & vert_faces[keep]
        if len(neighbours(rem) & neighbours(keep)) != len(shared):
            return False  # link condition: collapsing would glue two sheets together
        p_new = verts[keep]
        for f in vert_faces[rem] - shared:
            tri = faces[f]
            p = verts[tri]
            n_old = np.cross(p[1] - p[0], p[2] - p[0])
            p = p.copy()
            p[tri == rem] = p_new
            n_new = np.cross(p[1] - p[0], p[2] - p[0])
            if (
                n_old @ n_new <= 0.05 * np.linalg.norm(n_old) * np.linalg.norm(n_new)
                or not n_new.any()
            ):
                return False
        return True

    n_alive = nv
    while n_alive > n_target and heap:
        cost, rem, keep, vr, vk = heapq.heappop(heap)
        if not (alive[rem] and alive[keep]) or vr != version[rem] or vk != version[keep]:
            continue
        if not vert_faces[rem] & vert_faces[keep] or not valid(rem, keep):
            continue
        for f in vert_faces[rem] & vert_faces[keep]:
            face_alive[f] = False
            for w in faces[f]:
                vert_faces[w].discard(f)
        for f in vert_faces[rem]:
            faces[f][faces[f] == rem] = keep
            vert_faces[keep].add(f)
        vert_faces[rem] = set()
        alive[rem] = False
        quad[keep] += quad[rem]
        comp_size[comp[rem]] -= 1
        n_alive -= 1
        version[keep] += 1
        for w in neighbours(keep):
            version[w] += 1
        touched = neighbours(keep)
        stale = {(min(w, x), max(w, x)) for w in touched for x in neighbours(w)}
        for a, b in stale:
            push(a, b)
    if n_alive > n_target:
        raise RuntimeError(f"decimation stalled at {n_alive} vertices (target {n_target})")
    kept = np.flatnonzero(alive)
    remap = -np.ones(nv, dtype=np.int64)
    remap[kept] = np.arange(len(kept))
    return kept, remap[faces[face_alive]]


def down_matrix(kept: np.ndarray, n_fine: int) -> sp.csr_matrix:
    """(V', V) 0/1 selection of the kept vertices: coarse = D @ fine."""
    n = len(kept)
    return sp.csr_matrix((np.ones(n), (np.arange(n), kept)), shape=(n, n_fine))


def closest_point_barycentric(
    points: np.ndarray, tris: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For each point, the closest point on each of its candidate triangles (Ericson, Real-Time
    Collision Detection 5.1.5). points (N, 3), tris (N, T, 3, 3). Returns (squared distances (N, T),
    barycentric coordinates (N, T, 3))."""
    p = points[:, None, :]
    a, b, c = tris[:, :, 0], tris[:, :, 1], tris[:, :, 2]
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    bp = p - b
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    cp = p - c
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    denom = va + vb + vc
    with np.errstate(divide="ignore", invalid="ignore"):
        v = vb / denom
        w = vc / denom
    bary = np.stack([1 - v - w, v, w], axis=-1)
    regions = [  # (condition, barycentric) for the vertex and edge regions, checked in order
        ((d1 <= 0) & (d2 <= 0), (1.0, 0.0, 0.0)),
        ((d3 >= 0) & (d4 <= d3), (0.0, 1.0, 0.0)),
        ((d6 >= 0) & (d5 <= d6), (0.0, 0.0, 1.0)),
    ]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    edge_regions = [
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), np.stack([1 - t_ab, t_ab, 0 * t_ab], -1)),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), np.stack([1 - t_ac, 0 * t_ac, t_ac], -1)),
        ((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), np.stack([0 * t_bc, 1 - t_bc, t_bc], -1)),
    ]
    done = np.zeros(d1.shape, dtype=bool)
    for cond, val in regions + edge_regions:
        m = cond & ~done
        bary[m] = val if isinstance(val, tuple) else val[m]
        done |= m
    closest = np.einsum("ntk,ntkj->ntj", bary, tris)
    return ((closest - p) ** 2).sum(-1), bary


def up_matrix(
    fine_verts: np.ndarray, fine_comp: np.ndarray, kept: np.ndarray, coarse_faces: np.ndarray
) -> sp.csr_matrix:
    """(V, V') barycentric up-sampling: each fine vertex is the projection onto the nearest coarse
    triangle of its own connected piece (an eye never projects onto an eyelid). Kept vertices map to
    themselves exactly."""
    coarse = fine_verts[kept]
    coarse_comp = fine_comp[kept]
    face_comp = coarse_comp[coarse_faces[:, 0]]
    rows, cols, vals = [], [], []
    for c in np.unique(fine_comp):
        pts_idx = np.flatnonzero(fine_comp == c)
        fidx = np.flatnonzero(face_comp == c)
        tris = coarse[coarse_faces[fidx]]
        for start in range(0, len(pts_idx), 256):
            chunk = pts_idx[start : start + 256]
            d2, bary = closest_point_barycentric(
                fine_verts[chunk], np.broadcast_to(tris, (len(chunk), *tris.shape))
            )
            best = np.argmin(d2, axis=1)
            b = bary[np.arange(len(chunk)), best]
            corners = coarse_faces[fidx[best]]
            rows.append(np.repeat(chunk, 3))
            cols.append(corners.ravel())
            vals.append(b.ravel())
    up = sp.coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(len(fine_verts), len(kept)),
    ).tocsr()
    up.eliminate_zeros()
    exact = sp.csr_matrix((np.ones(len(kept)), (kept, np.arange(len(kept)))), shape=up.shape)
    is_kept = np.zeros(len(fine_verts), dtype=bool)
    is_kept[kept] = True
    return (sp.diags((~is_kept).astype(float)) @ up + exact).tocsr()


def spiral_indices(verts: np.ndarray, faces: np.ndarray, length: int) -> np.ndarray:
    """(V, length) SpiralNet++ neighbourhoods: the vertex, then its 1-ring, 2-ring, ... each ring in
    counter-clockwise order about the vertex normal starting from the ring's vertex nearest the
    direction of the vertex's lowest-index neighbour. A piece too small to fill the spiral repeats
    it."""
    nv = len(verts)
    adj = vertex_adjacency(faces, nv)
    v0, v1, v2 = (verts[faces[:, k]] for k in range(3))
    fn = np.cross(v1 - v0, v2 - v0)
    normals = np.zeros_like(verts)
    for k in range(3):
        np.add.at(normals, faces[:, k], fn)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-20)
    out = np.empty((nv, length), dtype=np.int64)
    for i in range(nv):
        n = normals[i]
        ring1 = adj.indices[adj.indptr[i] : adj.indptr[i + 1]]
        ref = verts[ring1.min()] - verts[i]
        t = ref - (ref @ n) * n
        t /= max(np.linalg.norm(t), 1e-20)
        b = np.cross(n, t)
        spiral, seen, ring = [i], {i}, [i]
        while len(spiral) < length:
            nxt = {
                int(w) for v in ring for w in adj.indices[adj.indptr[v] : adj.indptr[v + 1]]
            } - seen
            if not nxt:
                break
            nxt = np.array(sorted(nxt))
            d = verts[nxt] - verts[i]
            ang = np.mod(np.arctan2(d @ b, d @ t), 2 * np.pi)
            ordered = nxt[np.argsort(ang, kind="stable")]
            spiral.extend(ordered.tolist())
            seen.update(ordered.tolist())
            ring = ordered
        reps = int(np.ceil(length / len(spiral)))
        out[i] = (spiral * reps)[:length]
    return out
