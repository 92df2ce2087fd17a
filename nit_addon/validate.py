"""The checks every entry point runs on a body before any work: shape, topology, NaNs, units; and
``Body``, a body that passed them, so that nothing checks it twice."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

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


def as_body(verts, what: str = "mesh") -> np.ndarray:
    """Return verts as a (13718, 3) float32 array in metres on the template, or raise ValueError.

    A 19,158-vertex MakeHuman/MPFB base mesh is mapped through the shipped index map. Empty arrays,
    wrong shapes or vertex counts (TopologyError), NaN or infinite coordinates, and bodies measured
    in centimetres each get a message that says what is wrong.
    """
    v = np.asarray(verts)
    if v.size == 0:
        raise ValueError(
            f"{what} is empty: expected ({N_VERTICES}, 3) vertex coordinates in metres"
        )
    if not np.issubdtype(v.dtype, np.number):
        raise ValueError(f"{what}: expected numbers, got an array of {v.dtype}")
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
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        raise ValueError(
            f"{what} has {int(bad.sum())} vertices with NaN or infinite coordinates "
            f"(first: vertex {int(np.flatnonzero(bad)[0])})"
        )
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
    return v.astype(np.float32)


@dataclass(frozen=True, eq=False)
class Body:
    """A checked body: ``vertices`` (13718, 3) float32 metres on the template, and ``given``, the
    array it was made from as it was given (19,158 vertices for a MakeHuman base mesh, whose helpers
    a result gets back from it). ``key`` names it in the caches of its derived work."""

    vertices: np.ndarray
    given: np.ndarray
    name: str
    key: bytes = field(repr=False)

    @property
    def is_base_mesh(self) -> bool:
        return len(self.given) == N_BASE_MESH_VERTICES


def body(verts, name: str = "mesh") -> Body:
    """``verts`` checked once (``as_body``) as a Body; a Body is returned as it is. ``name`` is how
    error messages call it, for example "pose source 'Ada'"."""
    if isinstance(verts, Body):
        return verts
    given = np.asarray(verts)
    checked = as_body(given, name)
    key = hashlib.sha1(np.ascontiguousarray(given).tobytes()).digest()
    return Body(checked, given, name, key + str(given.dtype).encode())
