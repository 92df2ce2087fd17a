"""The checks every entry point runs on a body before any work: shape, topology, NaNs, units."""

from __future__ import annotations

import numpy as np

from .template import N_BASE_MESH_VERTICES, N_VERTICES, load_template

MAX_BODY_EXTENT_M = 3.0  # the tallest anny body is about 2.1 m; anything over 3 m is not metres


class TopologyError(ValueError):
    """A mesh that is not on the NIT template topology."""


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
        raise ValueError(
            f"{what} is {extent:.1f} units across; NIT works in metres and a human body is "
            f"under {MAX_BODY_EXTENT_M:.0f} m. If it is in centimetres, multiply it by 0.01"
        )
    if extent < 0.3:
        raise ValueError(
            f"{what} is only {extent:.3f} units across: not a human body in metres "
            "(decimetres or a scaled-down object?)"
        )
    return v.astype(np.float32)
