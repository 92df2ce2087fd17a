"""Intrinsic landmarks of a humanoid mesh, the same in any pose: its five extremities (head top,
hands, feet) found by geodesic farthest points, and rings of equal geodesic distance from each of
them, whose centroids run along the limbs and up the trunk (a level-set skeleton).

Geodesic distances barely change when a body bends, so the rings of a sitting or crouching mesh
are the same pieces of body as the template's rings at rest: their centroids tell the rig's fit
where each limb went (``fitting`` uses them to get past poses far from its A- and T-pose starts).

numpy and scipy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from .surface import face_normals, unique_edges

# extremity order: head, left hand, right hand, left foot, right foot
HEAD, HAND_L, HAND_R, FOOT_L, FOOT_R = range(5)
# ring levels as fractions of each extremity's reference distance (see ``_references``): from a
# hand up the arm to the shoulder, from a foot up the leg to the hip, from the head down the trunk
FRACTIONS = {
    HEAD: (0.04, 0.08, 0.13, 0.2, 0.28, 0.36, 0.45),
    HAND_L: (0.05, 0.12, 0.19, 0.26, 0.33, 0.4, 0.46),
    HAND_R: (0.05, 0.12, 0.19, 0.26, 0.33, 0.4, 0.46),
    FOOT_L: (0.04, 0.09, 0.15, 0.21, 0.27, 0.33, 0.39),
    FOOT_R: (0.04, 0.09, 0.15, 0.21, 0.27, 0.33, 0.39),
}
BAND = 0.012  # a ring's half-width, as a fraction of its reference distance
MIN_HAND_MARGIN = 0.8  # a hand must be nearer the head than this share of a foot's distance
N_CANDIDATES = 8  # geodesic farthest points among which the five extremities are chosen
NEAR_TIP = 0.35  # an extremity moves to the most extreme vertex this near (share of the median)
MAX_PATTERN_MISMATCH = 0.25  # mean relative mismatch of their distances to the template's
ARM_SHARE = 0.5  # a hand's arm: within this share of its reference length of it
LEG_SHARE = 0.45  # a foot's leg, likewise
WELD_M = 1e-5  # vertices this near are one place
MIN_PIECE = 0.3  # the largest piece must hold this share of the mesh's places
DESCRIPTOR_REACH = 0.25  # the share of a reference length over which a descriptor flattens


class NoLandmarks(ValueError):
    """The mesh's extremities do not look like a head, two hands and two feet."""


@dataclass
class Rings:
    """Ring centroids of one mesh: ``points`` (R, 3), and how each is made of the mesh's vertices
    (``weights``: a sparse (R, V) matrix whose rows sum to one)."""

    points: np.ndarray
    weights: sp.csr_matrix
    extremities: np.ndarray  # (5,) vertex indices, in the order above
    distances: np.ndarray  # (5, V) each vertex's geodesic distance to them (inf off the body)
    references: np.ndarray  # (5,) each extremity's reference length (``_references``)


def descriptors(distances: np.ndarray, references: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """(V, 5) pose-blind coordinates of the vertices: their geodesic distances to the extremities
    as shares of each reference length, flattened with distance (a bent hip or knee stretches the
    skin and the far paths with it; near a tip the distance is trustworthy), in metres of
    ``scale`` (the reference lengths of the mesh the descriptors are compared on)."""
    t = distances / references[:, None]
    d = scale[:, None] * DESCRIPTOR_REACH * (1 - np.exp(-t / DESCRIPTOR_REACH))
    return np.where(np.isfinite(distances), d, 1e3).T  # off the body: paired with nothing


def edge_graph(verts: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """The mesh's edges weighted by their lengths (shortest paths on them zigzag a little longer
    than the surface's; adding the lines across pairs of triangles measured worse: 12.4 against
    11.3 mm read-back on five hard poses)."""
    e = unique_edges(faces)
    w = np.linalg.norm(verts[e[:, 0]] - verts[e[:, 1]], axis=1) + 1e-9
    n = len(verts)
    g = sp.coo_matrix((w, (e[:, 0], e[:, 1])), shape=(n, n))
    return (g + g.T).tocsr()


def largest_piece(graph: sp.csr_matrix) -> np.ndarray:
    """The vertices of the mesh's largest connected piece (the body; not eyes or teeth)."""
    _, label = connected_components(graph, directed=False)
    return label == np.bincount(label).argmax()


def vertex_areas(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    a = 0.5 * np.linalg.norm(face_normals(verts, faces), axis=1)
    out = np.zeros(len(verts))
    np.add.at(out, faces.ravel(), np.repeat(a / 3, 3))
    return out


def extremities(graph: sp.csr_matrix, piece: np.ndarray, pattern=None):
    """Five geodesic extremities of the piece, labelled (head, hands, feet up to left and right:
    hands[0] and feet[0] are only "one side"), and their (5, V) geodesic distances.

    Farthest-point sampling gives ``N_CANDIDATES`` tips (the hands, feet and head, and others
    such as the buttocks of a sitting body); the five whose distances between them best match
    ``pattern`` (the template's (5, 5) distances, up to scale) are taken. Without a pattern the
    first five are, the head the one nearest the others."""
    start = int(np.flatnonzero(piece)[0])
    d0 = dijkstra(graph, indices=start)
    d0[~piece] = -1
    chosen = [int(np.argmax(d0))]
    dist = [dijkstra(graph, indices=chosen[0])]
    for _ in range(N_CANDIDATES - 1 if pattern is not None else 4):
        near = np.min(dist, axis=0)
        near[~piece] = -1
        chosen.append(int(np.argmax(near)))
        dist.append(dijkstra(graph, indices=chosen[-1]))
    dist = np.asarray(dist)
    between = dist[:, chosen]
    if pattern is None:
        head = int(np.argmin(between.sum(1)))
        others = sorted((k for k in range(5) if k != head), key=lambda k: between[head, k])
        order = [head, *others]
    else:
        order, score = _match(between, pattern)
        if score > MAX_PATTERN_MISMATCH:
            raise NoLandmarks(
                f"no five extremities look like a head, hands and feet (mismatch {score:.2f})"
            )
    chosen, dist = _tips(graph, piece, dist[order], [chosen[k] for k in order])
    between = dist[:, chosen]
    if not max(between[0, 1:3]) < MIN_HAND_MARGIN * min(between[0, 3:]):
        raise NoLandmarks("the extremities are no head, hands and feet")
    return np.asarray(chosen), dist


def _tips(graph, piece, dist: np.ndarray, chosen: list[int]) -> tuple[list[int], np.ndarray]:
    """Each of the five extremities moved to the most extreme vertex near it: the one with the
    largest summed distance to the other four, within ``NEAR_TIP`` of it (the top of the head
    rather than the inside of a mouth, which is a geodesic tip too; the longest finger's tip)."""
    chosen, dist = list(chosen), dist.copy()
    scale = np.median(dist[:, chosen][np.triu_indices(5, 1)])
    for k in range(5):
        others = [j for j in range(5) if j != k]
        score = np.where(piece & (dist[k] < NEAR_TIP * scale), dist[others].sum(0), -np.inf)
        best = int(np.argmax(score))
        if best != chosen[k]:
            chosen[k] = best
            dist[k] = dijkstra(graph, indices=best)
    return chosen, dist


def _match(between: np.ndarray, pattern: np.ndarray) -> tuple[list[int], float]:
    """The candidates (head, hand, hand, foot, foot) whose distances best match the pattern up
    to scale, and the mean relative mismatch."""
    from itertools import combinations, permutations

    iu = np.triu_indices(5, 1)
    target = pattern[iu]
    best, best_score = None, np.inf
    for subset in combinations(range(len(between)), 5):
        for perm in permutations(subset):
            if perm[1] > perm[2] or perm[3] > perm[4]:  # left and right are not told apart here
                continue
            d = between[np.ix_(perm, perm)][iu]
            ratio = d / target
            score = float(np.abs(ratio / np.median(ratio) - 1).mean())
            if score < best_score:
                best, best_score = list(perm), score
    return best, best_score


def _references(dist: np.ndarray, ext: np.ndarray) -> np.ndarray:
    """Each extremity's reference length: hands and feet their distance to the head, the head
    the mean of its distances to the feet."""
    d = dist[:, ext]
    return np.array([0.5 * (d[0, 3] + d[0, 4]), d[0, 1], d[0, 2], d[0, 3], d[0, 4]])


def rings(verts, faces, piece, ext, dist, order=(0, 1, 2, 3, 4)) -> Rings:
    """The ring centroids, with the extremities taken in ``order`` (a relabelling of left and
    right)."""
    ext, dist = ext[list(order)], dist[list(order)]
    ref = _references(dist, ext)
    area = vertex_areas(verts, faces) * piece
    # the head's rings run down the trunk alone: the arms and legs are cut off them (a ring that
    # took in the arms would move with them)
    limbs = np.zeros(len(verts), dtype=bool)
    for e, share in (
        (HAND_L, ARM_SHARE),
        (HAND_R, ARM_SHARE),
        (FOOT_L, LEG_SHARE),
        (FOOT_R, LEG_SHARE),
    ):
        limbs |= dist[e] < share * ref[e]
    rows, cols, vals = [], [], []
    r = 0
    for e in range(5):
        band = BAND * ref[e]
        for f in FRACTIONS[e]:
            off = np.abs(dist[e] - f * ref[e])
            on = piece & ~limbs if e == HEAD else piece
            near = np.flatnonzero((off < band) & on)
            if len(near) < 3:  # too coarse a mesh for this band: take the nearest few vertices
                near = np.argsort(np.where(on, off, np.inf))[:6]
                w = area[near] + 1e-12
            else:
                w = area[near] * (1 - off[near] / band) + 1e-12
            rows.append(np.full(len(near), r))
            cols.append(near)
            vals.append(w / w.sum())
            r += 1
    weights = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(r, len(verts)),
    )
    dist = np.where(piece, dist, np.inf)
    return Rings(np.asarray(weights @ verts), weights, ext, dist, ref)


LABELLINGS = ((0, 1, 2, 3, 4), (0, 2, 1, 3, 4), (0, 1, 2, 4, 3), (0, 2, 1, 4, 3))


def mesh_rings(verts, faces, pattern: np.ndarray, labellings=LABELLINGS) -> list[Rings]:
    """The mesh's ring centroids under each of ``labellings``, the four ways to call its hands and
    feet left and right (which is which is not intrinsic: the rig's fit tells). Vertices at one
    place (a mesh split along its UV seams or its parts) are one for the distances."""
    _, first, inverse = np.unique(
        np.round(verts / WELD_M), axis=0, return_index=True, return_inverse=True
    )
    inverse = inverse.ravel()
    graph = edge_graph(verts[first], inverse[faces])
    piece = largest_piece(graph)
    if piece.sum() < MIN_PIECE * len(first):
        raise NoLandmarks(f"the largest piece is {piece.sum()} of {len(first)} vertices")
    ext, dist = extremities(graph, piece, pattern)
    ext, dist, piece = first[ext], dist[:, inverse], piece[inverse]
    return [rings(verts, faces, piece, ext, dist, o) for o in labellings]


def template_rings(rest: np.ndarray, faces: np.ndarray, body: np.ndarray, left_hand, left_foot):
    """The template's rings at rest, its extremities labelled by which side they are on."""
    keep = np.all(body[faces], axis=1)
    graph = edge_graph(rest, faces[keep])
    piece = largest_piece(graph) & body
    ext, dist = extremities(graph, piece)
    order = [0, 1, 2, 3, 4]
    if np.linalg.norm(rest[ext[2]] - left_hand) < np.linalg.norm(rest[ext[1]] - left_hand):
        order[1], order[2] = 2, 1
    if np.linalg.norm(rest[ext[4]] - left_foot) < np.linalg.norm(rest[ext[3]] - left_foot):
        order[3], order[4] = 4, 3
    ext, dist = ext[order], dist[order]
    return rings(rest, faces[keep], piece, ext, dist), dist[:, ext]
