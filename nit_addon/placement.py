"""Where a body stands and which way it faces: the canonical frame that the network works in
(facing -Y, pelvis at the origin), and the way back to the pose source's place. numpy only."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .prior import neutral_frames_inv, polar_rotation, rotation_from_vector, triangle_frames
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
    axis = np.cross(up, [0.0, 0.0, 1.0])
    s = np.linalg.norm(axis)
    if s < 1e-9:  # upside down: half a turn about X
        return np.diag([1.0, -1.0, -1.0])
    return rotation_from_vector(axis / s * np.arctan2(s, up[2]))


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


# body triangles sampled to measure how a result is turned against its pose source (their turn
# differs from all 26,692's by 0.2 degrees, the unaligned error on pose-test and extreme by 0.3 mm
# or less, at 2.7 against 40 ms), and how far from its rest a triangle of the identity may be
# turned to take part
STANCE_TRIANGLES = 1000
STANCE_REST_DEG = 20.0
# an identity with fewer of its body triangles than this near their rest is taken as posed: its
# rest is unknown, so a result on it is moved to the source's pelvis but not turned
STANCE_REST_SHARE = 0.8
# turned from a source's build (``skinning.build``), the triangles whose area there is within this
# factor of the neutral body's (about 1,000 of the 26,692 body triangles are not, in the head, hands
# and feet, where the build is a coarse body up-sampled): replayed on one set of results, the
# default stood 10.63 mm from the truth without alignment (five validation sets) with every body
# triangle and with these, and the turn no longer moves by 1e-4 for a change of 1e-8 m in the build
BUILD_AREA_RATIO = 2.0


class Stance:
    """Stands a result on one identity where the pose source stands, as posing a body does: its
    pelvis joint on the source's, and turned as the source is turned.

    The network's answer is right in shape but only roughly placed (it was trained against truths
    aligned onto the prior, and the prior's own placement drifts with the source's build): its
    pelvis sat 11 mm off the truth's on pose-test, and its turn 0.8 degrees off, which the
    unaligned error shows. Two measures that a posed body keeps:
    - the turn: each body triangle of the result against the identity at rest, and of the source
      against its rest, turn alike once the body is placed right; the mean of the difference
      over the triangles near their rest on the identity is the correction. The source's rest is
      its build where the refinement read one (``skinning.build``), over the body triangles that
      keep their size there (BUILD_AREA_RATIO; sampled, the turn from a build was noisy), else
      the neutral body, over sampled triangles. From the build the default stood 10.72 mm from
      the truth without alignment on five validation sets (20 triplets each), against 11.06
      from the neutral body;
    - the pelvis joint: the identity's, carried by the rigid fit of its hip vertices onto the
      result's (the affine pelvis regressor reads a noisy result's hips 11 mm off; it is exact on
      the source, an anny body or a body read through its registration).
    """

    def __init__(self, identity: np.ndarray):
        t = load_template()
        ident = np.asarray(identity, dtype=np.float64)
        self._ident = ident
        self._body = np.flatnonzero(t.components[t.faces[:, 0]] == 0)
        pick = np.random.default_rng(0).choice(self._body, STANCE_TRIANGLES, replace=False)
        self._sampled = _Triangles.of(ident, np.sort(pick))
        self._all = None  # every body triangle's, made when first asked for (a build)
        self._rest = self._sampled.near_rest.mean() >= STANCE_REST_SHARE
        self._hips = np.flatnonzero(t.part_labels == t.part_names.index("hips"))
        self._ident_hips = ident[self._hips]
        self._ident_pelvis = t.pelvis(ident)

    def turn(
        self, result: np.ndarray, source: np.ndarray, build: np.ndarray | None = None
    ) -> np.ndarray:
        """(3, 3) the rotation (column vectors) that turns ``result`` as ``source`` is turned; the
        identity for an identity given posed. ``build``: the source's build at rest in the
        canonical frame (``skinning.build``), which its turn is measured from, over the body
        triangles that keep their size there; None or non-finite: the neutral body, over the
        sampled ones."""
        if not self._rest:
            return np.eye(3)
        tri = self._sampled
        faces, ident_inv, rest_inv = tri.faces, tri.ident_inv32, tri.neutral_inv32
        near = tri.near_rest
        if build is not None and np.isfinite(build).all():
            if self._all is None:
                self._all = _Triangles.of(self._ident, self._body)
            tri = self._all
            frames = _frames32(build, tri.faces)
            # a coarse body up-sampled: fine triangles of the head, hands and feet collapse in
            # it, and their frames, near singular, moved the turn by 1e-4 for 1e-8 m in the build
            ratio = _area(frames) / tri.neutral_area
            kept = tri.near_rest & (ratio > 1.0 / BUILD_AREA_RATIO) & (ratio < BUILD_AREA_RATIO)
            faces, ident_inv = tri.faces[kept], tri.ident_inv32[kept]
            rest_inv = _inverses(frames[kept])  # 26,692 in 2 ms, against np.linalg.inv's 24
            near = slice(None)  # every triangle kept is near its rest
        # float32, as the prior's rotations (to 2e-7; half the time of float64)
        mine = polar_rotation(_frames32(result, faces) @ ident_inv)
        theirs = polar_rotation(_frames32(source, faces) @ rest_inv)
        diff = theirs[near] @ np.swapaxes(mine[near], -1, -2)
        return polar_rotation(diff.mean(0, keepdims=True, dtype=np.float64))[0]

    def place(
        self, result: np.ndarray, source: np.ndarray, build: np.ndarray | None = None
    ) -> np.ndarray:
        """(V, 3) float64: the (V, 3) result on this identity turned and moved so that it stands
        where the (V, 3) pose source stands (both in one frame); ``build`` as for ``turn``."""
        out = np.asarray(result, dtype=np.float64) @ self.turn(result, source, build).T
        pelvis = _rigid_carry(self._ident_hips, out[self._hips], self._ident_pelvis)
        return out + (load_template().pelvis(source) - pelvis)


class _Triangles(NamedTuple):
    """The template triangles that ``Stance`` turns a result by, with what it keeps of them."""

    faces: np.ndarray  # (n, 3)
    ident_inv32: np.ndarray  # (n, 3, 3) float32 inverses of the identity's frames
    neutral_inv32: np.ndarray  # (n, 3, 3) float32 inverses of the neutral body's
    near_rest: np.ndarray  # (n,) bool: turned less than STANCE_REST_DEG on the identity
    neutral_area: np.ndarray  # (n,) float64 m^2 on the neutral body

    @classmethod
    def of(cls, identity: np.ndarray, pick: np.ndarray) -> _Triangles:
        t = load_template()
        faces, neutral_inv = t.faces[pick], neutral_frames_inv(t)[pick]
        frames = triangle_frames(identity, faces)
        turned = polar_rotation(frames @ neutral_inv)
        cos = (np.trace(turned, axis1=-2, axis2=-1) - 1.0) / 2.0
        near = cos > np.cos(np.radians(STANCE_REST_DEG))
        inv32 = np.linalg.inv(frames).astype(np.float32)
        area = _area(triangle_frames(t.neutral.astype(np.float64), faces))
        return cls(faces, inv32, neutral_inv.astype(np.float32), near, area)


def _area(frames: np.ndarray) -> np.ndarray:
    """(...,) the areas of triangles from their (..., 3, 3) frames (``triangle_frames``: the third
    column's squared length is twice the area)."""
    return 0.5 * (frames[..., 2] ** 2).sum(-1)


def _inverses(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) inverses of (..., 3, 3) matrices: the cross products of their columns (the rows
    of det(m) m^-1) over the determinant."""
    a, b, c = m[..., 0], m[..., 1], m[..., 2]
    bc = np.cross(b, c)
    det = (a * bc).sum(-1)[..., None, None]
    return np.stack([bc, np.cross(c, a), np.cross(a, b)], axis=-2) / det


def _frames32(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    return triangle_frames(np.asarray(verts, dtype=np.float32), faces)


def _rigid_carry(a: np.ndarray, b: np.ndarray, point: np.ndarray) -> np.ndarray:
    """``point`` carried by the least-squares rigid motion of the points ``a`` onto ``b`` (its
    rotation: the polar rotation of their cross-covariance, Kabsch's)."""
    ca, cb = a.mean(0), b.mean(0)
    r = polar_rotation(((b - cb).T @ (a - ca))[None])[0]
    return r @ (point - ca) + cb


# a source's foot is held still between two frames when its centroid moves less than PLANTED_MM
# over the floor and its lowest point is within NEAR_FLOOR_MM of the floor (the source's lowest
# point) at the second (a foot that lands and stays is held from its landing); the hold fades out
# linearly to the second bound of each (a foot rolling off or landing is held in part)
PLANTED_MM = (2.0, 8.0)
NEAR_FLOOR_MM = (20.0, 40.0)


def fade(x, bounds: tuple[float, float]):
    """1 up to bounds[0], 0 from bounds[1], linear between (elementwise)."""
    lo, hi = bounds
    return np.clip((hi - x) / (hi - lo), 0.0, 1.0)


def feet(verts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Of (..., 13718, 3) bodies: (..., 2, 2) each foot's centroid over the floor and (..., 2) its
    lowest height (left, right)."""
    t = load_template()
    idx = [np.flatnonzero(t.part_labels == t.part_names.index(n)) for n in ("foot.L", "foot.R")]
    xy = np.stack([verts[..., i, :2].mean(-2) for i in idx], -2)
    return xy, np.stack([verts[..., i, 2].min(-1) for i in idx], -1)


class Planting:
    """Over a clip, a foot that the pose source holds on its floor stays where it is on the result:
    each frame's result is moved over the floor so that such a foot moves as the source's does.

    A result stands at its source's pelvis, so an identity with longer or shorter legs than the
    source's would slide its planted foot by the difference of their steps (6-77 mm a frame on a
    planted walk, ``benchmarks/footskate.py``). The move carries over to the next frames, so the
    result covers its own ground. One per clip, fed the frames in order (``place``)."""

    def __init__(self):
        self._shift = np.zeros(2)
        self._last = None  # the previous frame's (source feet, result feet as placed)

    def place(self, result: np.ndarray, source: np.ndarray) -> np.ndarray:
        """(V, 3) float64: this frame's result moved over the floor; ``source`` is the frame's
        pose source, in the same frame and units (metres)."""
        src_xy, src_low = feet(np.asarray(source, dtype=np.float64))
        out_xy, _ = feet(np.asarray(result, dtype=np.float64))
        near = fade(1000.0 * (src_low - float(np.min(source[:, 2]))), NEAR_FLOOR_MM)
        if self._last is not None:
            last_src, last_out = self._last
            step = src_xy - last_src
            held = fade(1000.0 * np.linalg.norm(step, axis=1), PLANTED_MM) * near
            # the foot held firmer where it was, moved as the source's moved (both alike: between
            # them), and as far as it is held
            firm = held >= held.max()
            if held.max() > 0.0:
                want = (last_out + step - out_xy - self._shift)[firm].mean(0)
                self._shift = self._shift + held.max() * want
        self._last = (src_xy, out_xy + self._shift)
        out = np.array(result, dtype=np.float64)
        out[:, :2] += self._shift
        return out
