"""The checks every entry point runs on a body before any work: shape, topology, NaNs, units; and
``Body``, a body that passed them, so that nothing checks it twice."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .caches import LRUCache
from .template import N_BASE_MESH_VERTICES, N_VERTICES, load_template

MAX_BODY_EXTENT_M = 3.0  # the tallest anny body is about 2.1 m; anything over 3 m is not metres


class TopologyError(ValueError):
    """A mesh that is not on the NIT template topology."""


class UnitsError(ValueError):
    """A body far too large or too small to be measured in metres; ``factor`` is the scale that
    would fix it where that is clear (0.01 for centimetres), else None."""

    def __init__(self, message: str, factor: float | None = None):
        super().__init__(message)
        self.factor = factor


def _array(verts, what: str) -> np.ndarray:
    """The coordinates as a float64 (V, 3) array on the template, or a ValueError naming what is
    wrong with them: emptiness, type, shape, vertex count, NaN, units."""
    if hasattr(verts, "detach"):  # a torch tensor, perhaps one that requires grad
        verts = verts.detach().cpu().numpy()
    v = np.asarray(verts)
    if v.size == 0:
        raise ValueError(
            f"{what} is empty: expected ({N_VERTICES}, 3) vertex coordinates in metres"
        )
    if np.iscomplexobj(v):
        raise ValueError(f"{what}: expected real coordinates, got an array of {v.dtype}")
    if not np.issubdtype(v.dtype, np.number):
        raise ValueError(f"{what}: expected numbers, got an array of {v.dtype}")
    if np.issubdtype(v.dtype, np.integer):
        raise ValueError(
            f"{what}: expected floating-point coordinates in metres, got an array of {v.dtype} "
            "(whole metres cannot hold a body's shape)"
        )
    if v.ndim != 2 or v.shape[1] != 3:
        raise TopologyError(f"{what}: expected an array of shape (vertices, 3), got {v.shape}")
    if len(v) == N_BASE_MESH_VERTICES:
        v = v[load_template().base_mesh_vertex_indices]
    elif len(v) != N_VERTICES:
        raise TopologyError(
            f"{what} has {len(v)} vertices; NIT needs the anny/MakeHuman template topology: "
            f"{N_VERTICES} vertices in anny order, or the {N_BASE_MESH_VERTICES}-vertex "
            "MakeHuman/MPFB base mesh with helpers"
        )
    return finite_metres(v, what)


def finite_metres(v: np.ndarray, what: str) -> np.ndarray:
    """(V, 3) coordinates as float64, or a ValueError for NaN or infinite ones and a UnitsError
    for a size no human body has in metres (any topology: ``_array`` and registration share it)."""
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        raise ValueError(
            f"{what} has {int(bad.sum())} vertices with NaN or infinite coordinates "
            f"(first: vertex {int(np.flatnonzero(bad)[0])})"
        )
    v = v.astype(np.float64)
    extent = float(np.ptp(v, axis=0).max())
    if extent > MAX_BODY_EXTENT_M:
        raise UnitsError(
            f"{what} is {extent:.1f} units across; NIT works in metres and a human body is "
            f"under {MAX_BODY_EXTENT_M:.0f} m. If it is in centimetres, multiply it by 0.01",
            factor=0.01,
        )
    if extent < 0.3:
        raise UnitsError(
            f"{what} is only {extent:.3f} units across: not a human body in metres "
            "(decimetres or a scaled-down object?)"
        )
    return v


class _Shape:
    """What the template says a body looks like: the lengths of its triangles' edges on the
    neutral body, and which triangles are the body's own (for its volume)."""

    def __init__(self):
        t = load_template()
        self.faces = t.faces
        self.is_body = t.components[t.faces[:, 0]] == 0
        # a fixed sample of triangles for the edge statistics: as telling, a sixth of the cost
        self.sample = np.sort(np.random.default_rng(0).permutation(len(t.faces))[:4096])
        self.rest = _edge_lengths(*_corners(t.neutral.astype(np.float32), t.faces[self.sample]))


def _corners(v: np.ndarray, faces: np.ndarray):
    """(first corner, first edge, second edge) of every triangle, (F, 3) each."""
    v0 = v[faces[:, 0]]
    return v0, v[faces[:, 1]] - v0, v[faces[:, 2]] - v0


def _edge_lengths(_v0, e1, e2) -> np.ndarray:
    """(F, 3) the lengths of every triangle's three edges."""
    return np.sqrt(np.stack([(e1 * e1).sum(1), (e2 * e2).sum(1), ((e2 - e1) ** 2).sum(1)], 1))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of (N, 3) rows (np.cross is several times slower on many short rows)."""
    return np.stack(
        [
            a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
        ],
        axis=1,
    )


_SHAPE: list[_Shape] = []

# bounds, with room, around what anny's bodies measure: edge lengths against the neutral body's,
# 0.8-1.6 for 98% of the edges of ordinary bodies in ordinary poses
EDGE_RATIO_BOUNDS = (0.25, 4.0)  # the median edge's
EDGE_SPREAD_MAX = 20.0  # the 99th percentile over the median
MIN_THICKNESS_M = 0.02  # the smallest standard deviation of the vertices along any axis
MIN_TRIANGLE_AREA_M2 = 1e-12


def _shape(v: np.ndarray, what: str) -> bool:
    """Check that ``v`` (template order, float64, any frame) looks like a body and not only like
    its vertex count; returns whether it is mirrored (inside out, as x -> -x makes it)."""
    if not _SHAPE:
        _SHAPE.append(_Shape())
    s = _SHAPE[0]
    centred = (v - v.mean(axis=0)).astype(np.float32)
    v0, e1, e2 = _corners(centred, s.faces)
    ratio = (_edge_lengths(v0[s.sample], e1[s.sample], e2[s.sample]) / s.rest).ravel()
    k50, k99 = len(ratio) // 2, int(0.99 * len(ratio))
    part = np.partition(ratio, (k50, k99))
    median, p99 = float(part[k50]), float(part[k99])
    lo, hi = EDGE_RATIO_BOUNDS
    if not lo <= median <= hi or p99 > EDGE_SPREAD_MAX * median:
        raise TopologyError(
            f"{what} has the template's vertex count but not its shape: its edges are "
            f"{median:.1f} times the template's in the median and {p99:.0f} times at the 99th "
            "percentile. Its vertices are in another order (a re-exported or re-meshed body?); "
            "NIT needs anny's vertex order or the MakeHuman base mesh's"
        )
    spread = np.linalg.eigvalsh(centred.T.astype(np.float64) @ centred / len(v))
    thickness = float(np.sqrt(max(spread[0], 0.0)))
    if thickness < MIN_THICKNESS_M:
        raise ValueError(
            f"{what} is flat: {1000 * thickness:.1f} mm thick along its thinnest axis, where a "
            "body is tens of centimetres (a scale of 0 on one axis?)"
        )
    normal = _cross(e1, e2)  # |normal| is twice the area; v0 . normal six times the volume
    area = 0.5 * np.sqrt((normal * normal).sum(1))
    degenerate = area < MIN_TRIANGLE_AREA_M2
    if degenerate.any():
        raise ValueError(
            f"{what} has {int(degenerate.sum())} degenerate triangles (vertices merged onto each "
            f"other, first: triangle {int(np.flatnonzero(degenerate)[0])}): NIT needs every "
            "triangle of the template with some area"
        )
    return float((v0[s.is_body] * normal[s.is_body]).sum()) < 0.0


def as_body(verts, what: str = "mesh") -> np.ndarray:
    """Return verts as a (13718, 3) float32 array in metres on the template, or raise ValueError.

    A 19,158-vertex MakeHuman/MPFB base mesh is mapped through the shipped index map. Empty,
    complex or integer arrays, wrong shapes or vertex counts (TopologyError), NaN or infinite
    coordinates, bodies measured in centimetres (UnitsError), vertices in another order, flat
    bodies, degenerate triangles and mirrored (inside-out) bodies each get a message that says what
    is wrong. ``body`` takes mirrored bodies too.
    """
    v = _array(verts, what)
    if _shape(v, what):
        raise ValueError(
            f"{what} is mirrored (inside out, as a scale of -1 makes it): mirror it back, or give "
            "it to nit_addon.body, which reads it mirrored"
        )
    return v.astype(np.float32)


@dataclass(frozen=True, eq=False)
class Body:
    """A checked body. ``vertices`` (13718, 3) float32 metres on the template, in a local frame:
    the body is at ``origin`` (3,) float64 plus them, so that nothing depends on how far from the
    scene's origin it stands. ``given`` is the array it was made from, as given (19,158 vertices
    for a MakeHuman base mesh, whose helpers a result gets back from it). A ``mirrored`` body
    (inside out, as a scale of -1 leaves it) is read as the proper body that it shows: its
    left-right vertex labels are swapped (``Template.mirror``), so ``vertices`` holds a valid body
    in the same place. ``key`` names it in the caches of its derived work."""

    vertices: np.ndarray
    origin: np.ndarray
    given: np.ndarray
    name: str
    mirrored: bool = False

    @cached_property
    def key(self) -> bytes:
        return array_key(self.given)

    @property
    def is_base_mesh(self) -> bool:
        return len(self.given) == N_BASE_MESH_VERTICES


def array_key(given: np.ndarray) -> bytes:
    """Body.key of an array: its bytes' SHA-1 and its dtype (a cache key for any array)."""
    return hashlib.sha1(np.ascontiguousarray(given).tobytes()).digest() + str(given.dtype).encode()


# the last few bodies checked with ``remember``, by their key, shape and name: an identity given
# again (transfer() after transfer()) skips the 5 ms of checks
_REMEMBERED: LRUCache[Body] = LRUCache(4)


def body(verts, name: str = "mesh", remember: bool = False) -> Body:
    """``verts`` checked once (``as_body``'s checks) as a Body; a Body is returned as it is.
    ``name`` is how error messages call it, for example "pose source 'Ada'". ``remember``: keep
    the Body (made from a copy of ``verts``) for the next call with equal values and name, which
    returns it without checking again (for identities, given again and again)."""
    if isinstance(verts, Body):
        return verts
    if hasattr(verts, "detach"):
        verts = verts.detach().cpu().numpy()
    given = np.asarray(verts)
    if remember and given.dtype.kind == "f":
        digest = array_key(given)

        def make() -> Body:
            made = body(given.copy(), name)  # a copy: the caller may change its array later
            made.__dict__["key"] = digest  # cached_property's slot: not hashed again
            return made

        return _REMEMBERED.get((digest, given.shape, name), make)
    v = _array(given, name)
    mirrored = _shape(v, name)
    if mirrored:
        v = v[load_template().mirror]
    origin = v.mean(axis=0)
    return Body((v - origin).astype(np.float32), origin, given, name, mirrored)


def checked_result(out: np.ndarray, what: str) -> np.ndarray:
    """``out`` if every coordinate is finite, else a ValueError: no front end hands out NaN."""
    bad = ~np.isfinite(out).all(axis=-1)
    if bad.any():
        raise ValueError(
            f"{what} has {int(bad.sum())} vertices with NaN or infinite coordinates: the network "
            "gave no usable answer (are its weights finite?)"
        )
    return out
