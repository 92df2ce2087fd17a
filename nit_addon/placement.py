"""Where a body stands and which way it faces: the canonical frame that the network works in
(facing -Y, pelvis at the origin), and the way back to the pose source's place. numpy only."""

from __future__ import annotations

import numpy as np

from .prior import neutral_frames_inv, polar_rotation, triangle_frames
from .template import load_template


def rot_z(angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` radians about Z, for column vectors."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pelvis_rotation(verts: np.ndarray) -> np.ndarray:
    """(3, 3) the mean rotation of a (13718, 3) body's hip and belly triangles against the
    neutral body's: how its pelvis is turned."""
    t = load_template()
    names = t.part_names
    parts = [names.index(p) for p in ("hips", "belly")]
    tri = np.flatnonzero(np.isin(t.part_labels[t.faces[:, 0]], parts))
    f = triangle_frames(np.asarray(verts, dtype=np.float64), t.faces[tri])
    return polar_rotation((f @ neutral_frames_inv(t)[tri]).mean(0, keepdims=True))[0]


def facing(verts: np.ndarray) -> tuple[float, np.ndarray]:
    """(yaw about Z in radians, pelvis joint (3,)) of a (13718, 3) body: where its pelvis faces,
    from the mean rotation of the hip and belly triangles against the neutral body. Pitch and roll
    do not disturb it."""
    return _yaw(pelvis_rotation(verts)), load_template().pelvis(verts)


def _yaw(rotation: np.ndarray) -> float:
    """The yaw about Z, radians, of where a pelvis turned by ``rotation`` faces."""
    fwd = rotation @ np.array([0.0, -1.0, 0.0])
    return float(np.arctan2(fwd[0], -fwd[1]))


# a pelvis tipped further than this from upright is a body lying down (or upside down), which the
# canonical frame stands up first; the network never saw bodies lying
MAX_TILT_DEG = 45.0


def uprighting(rotation: np.ndarray) -> np.ndarray:
    """(3, 3) the rotation that stands up a body whose pelvis is turned by ``rotation``
    (``pelvis_rotation``), as column vectors: the identity within MAX_TILT_DEG of upright (every
    pose of the training set), else the smallest rotation that takes the pelvis's up axis to +Z."""
    up = rotation @ np.array([0.0, 0.0, 1.0])
    if up[2] >= np.cos(np.radians(MAX_TILT_DEG)):
        return np.eye(3)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(up, z)
    s, c = np.linalg.norm(axis), float(up @ z)
    if s < 1e-9:  # upside down: half a turn about X
        return np.diag([1.0, -1.0, -1.0])
    k = axis / s
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * kx + (1.0 - c) * kx @ kx


def to_canonical(verts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(the body stood up if it lies, turned to face -Y with its pelvis at the origin; the
    rotation back (3, 3); the pelvis (3,)) for one (13718, 3) float64 body; ``from_canonical``
    undoes it."""
    rotation = pelvis_rotation(verts)  # once: both the tilt and the yaw come from it
    tilt = uprighting(rotation)
    pelvis = load_template().pelvis(verts)
    if not np.array_equal(tilt, np.eye(3)):
        upright = (verts - pelvis) @ tilt.T + pelvis
        back = tilt.T @ rot_z(_yaw(pelvis_rotation(upright)))  # canonical -> upright -> world
        return (verts - pelvis) @ back, back, pelvis
    back = rot_z(_yaw(rotation))  # canonical -> world, as column vectors
    return (verts - pelvis) @ back, back, pelvis  # row vectors: x @ back == back.T @ x


def from_canonical(verts: np.ndarray, back: np.ndarray, pelvis: np.ndarray) -> np.ndarray:
    """(..., V, 3) canonical bodies placed back with ``to_canonical``'s rotation and pelvis."""
    return verts @ back.T + pelvis
