"""A geometric prior: rotation-only deformation transfer (after Sumner & Popović 2004).

Every triangle of the pose source is compared with the same triangle of a generic neutral body in
the rest pose. The rotation part of that deformation gradient is applied to the identity's own rest
triangles, and a sparse Poisson system on the identity's rest mesh glues the rotated triangles back
into a mesh. No training, full resolution. It throws away the stretch of the deformation (the
pose-dependent bulging that a network can learn) and compares against the neutral body rather than
the source's own rest shape (which NIT is never given).

The same solver with full deformation gradients from the source's *rest* mesh is classical
deformation transfer, used as an oracle baseline in evaluation.

numpy alone: the prior runs where neither torch nor scipy is installed (scipy's sparse LU is used
where it is, for speed), so that Blender can offer it before the dependencies are installed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .banded import BandedCholesky
from .caches import LRUCache
from .template import Template, load_template


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products along the last axis (np.cross is several times slower on many short
    vectors)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def triangle_frames(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Sumner-Popović frames [v2-v1, v3-v1, v4-v1] with v4 = v1 + c/sqrt(|c|), c = (v2-v1) x
    (v3-v1). verts (..., V, 3), faces (F, 3) -> (..., F, 3, 3), the three edge vectors as
    columns."""
    v1, v2, v3 = (verts[..., faces[:, k], :] for k in range(3))
    e1, e2 = v2 - v1, v3 - v1
    c = _cross(e1, e2)
    e3 = c / np.sqrt(np.maximum(np.linalg.norm(c, axis=-1, keepdims=True), 1e-30))
    return np.stack([e1, e2, e3], axis=-1)


def _cofactors(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For matrices stored component-major, r[i, j] = entry (i, j) of every matrix ((3, 3, N)):
    (the cofactor matrices, i.e. det · inverse transpose, and the determinants (N,)). Working on
    contiguous rows of N values is twice as fast in numpy as on (N, 3, 3) strided views."""
    (a0, b0, c0), (a1, b1, c1), (a2, b2, c2) = r  # columns a, b, c
    bc = (b1 * c2 - b2 * c1, b2 * c0 - b0 * c2, b0 * c1 - b1 * c0)
    ca = (c1 * a2 - c2 * a1, c2 * a0 - c0 * a2, c0 * a1 - c1 * a0)
    ab = (a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)
    det = a0 * bc[0] + a1 * bc[1] + a2 * bc[2]
    return np.array([[bc[k], ca[k], ab[k]] for k in range(3)]), det


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3, 3): the cross-product matrices [v]x of vectors (..., 3), [v]x w = v x w."""
    z = np.zeros_like(v[..., 0])
    return np.stack(
        [z, -v[..., 2], v[..., 1], v[..., 2], z, -v[..., 0], -v[..., 1], v[..., 0], z], -1
    ).reshape(v.shape[:-1] + (3, 3))


def rotation_from_vector(v: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3): about v, by |v| radians
    (Rodrigues)."""
    theta = np.linalg.norm(v, axis=-1)[..., None, None]
    kx = skew(v / np.maximum(theta[..., 0], 1e-12))
    return np.eye(3) + np.sin(theta) * kx + (1.0 - np.cos(theta)) * (kx @ kx)


def vector_from_rotation(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) of rotation matrices (..., 3, 3): ``rotation_from_vector``
    undone. Needs SciPy (imported here, not with this module, which runs on numpy alone)."""
    from scipy.spatial.transform import Rotation

    r = np.asarray(r)
    return Rotation.from_matrix(r.reshape(-1, 3, 3)).as_rotvec().reshape(*r.shape[:-2], 3)


def polar_rotation(f: np.ndarray, max_iters: int = 30, tol: float | None = None) -> np.ndarray:
    """The rotation R of the polar decomposition F = R S, for (..., 3, 3) matrices.

    Scaled Newton iteration (Higham 1986), R <- (g R + (g R)^-T) / 2 with g = |det R|^(-1/3): a few
    element-wise passes over the whole batch, where an SVD per matrix is the slow part. It stops
    once no entry moves by more than tol, by default the square root of the dtype's precision: the
    convergence is quadratic (a step of d leaves an error near d**2 / 5), so the last step lands
    within the precision (body deformations: 5 iterations in float32, 6 in float64). Matrices with
    det <= 0 (degenerate or reflected triangles) fall back to an SVD with the determinant fix.
    """
    f = np.asarray(f)
    if tol is None:
        tol = float(np.sqrt(np.finfo(f.dtype if f.dtype.kind == "f" else np.float64).eps))
    r = np.ascontiguousarray(np.moveaxis(f.reshape(-1, 3, 3), 0, -1))  # (3, 3, N)
    good = _cofactors(r)[1] > 1e-30
    r = np.where(good, r, np.eye(3, dtype=f.dtype)[:, :, None])
    for _ in range(max_iters):
        cof, det = _cofactors(r)
        g = np.maximum(np.abs(det), 1e-30) ** (-1.0 / 3.0)
        nxt = 0.5 * (g * r + cof / (det * g))
        done = bool(np.abs(nxt - r).max() < tol)
        r = nxt
        if done:
            break
    out = np.ascontiguousarray(np.moveaxis(r, -1, 0)).reshape(f.shape)
    if not good.all():
        bad = ~good.reshape(f.shape[:-2])
        u, _, vt = np.linalg.svd(f[bad])
        u[..., :, 2] *= np.sign(np.linalg.det(u @ vt))[..., None]
        out[bad] = u @ vt
    return out


@dataclass
class _Anchor:
    piece: np.ndarray  # vertex indices of a small piece (mouth, eye)
    triangle: int  # the body triangle it rides on


class PoissonSolver:
    """Factorised least squares on one rest mesh: find X whose per-triangle gradients best match
    given 3x3 targets, Σ_t area_t |∇_t X - M_t P_t|², where P_t projects onto the rest triangle's
    plane. The system matrix is the cotangent Laplacian of the rest mesh, factorised once here with
    one vertex pinned per connected piece: by scipy's SuperLU where scipy is installed, else by the
    numpy band Cholesky of ``banded`` (Blender without the dependencies; the same result to 1e-9 m).

    rest (V, 3) float metres; faces (F, 3); components (V,) piece label per vertex.
    """

    def __init__(
        self,
        rest: np.ndarray,
        faces: np.ndarray,
        components: np.ndarray,
        backend: str | None = None,
    ):
        rest = np.asarray(rest, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        nv = len(rest)
        p1, p2, p3 = (rest[self.faces[:, k]] for k in range(3))
        e = np.stack([p2 - p1, p3 - p1], axis=-1)  # (F, 3, 2)
        a, b, d = (
            (e[:, :, 0] ** 2).sum(1),
            (e[:, :, 0] * e[:, :, 1]).sum(1),
            (e[:, :, 1] ** 2).sum(1),
        )
        inv_gram = (
            np.stack([np.stack([d, -b], -1), np.stack([-b, a], -1)], -2)
            / (a * d - b * b)[:, None, None]
        )
        # (F, 2, 3) = (EᵀE)⁻¹Eᵀ, the 2x2 inverse in closed form
        pinv = np.einsum("fij,fkj->fik", inv_gram, e)
        proj = np.einsum("fik,fkj->fij", e, pinv)  # (F, 3, 3) tangent projection
        # (F, 3 corners, 3 dims)
        self.grad = np.stack([-pinv[:, 0] - pinv[:, 1], pinv[:, 0], pinv[:, 1]], axis=1)
        self.area = 0.5 * np.linalg.norm(_cross(p2 - p1, p3 - p1), axis=1)
        # Gᵀ W b in one product per triangle: corner c collects area_t M_t P_t ∇φ_c
        # (F, 3, 3 corners)
        self.collect = self.area[:, None, None] * np.einsum("fjk,fck->fjc", proj, self.grad)
        comps = np.asarray(components)
        self.pins = np.array([np.flatnonzero(comps == c)[0] for c in np.unique(comps)])
        self.free = np.setdiff1d(np.arange(nv), self.pins)
        # the Laplacian GᵀWG, entry by entry: area_t ∇φ_a·∇φ_b for the corners a, b of each triangle
        vals = self.area[:, None, None] * np.einsum("fai,fbi->fab", self.grad, self.grad)
        rows = np.broadcast_to(self.faces[:, :, None], vals.shape).ravel()
        cols = np.broadcast_to(self.faces[:, None, :], vals.shape).ravel()
        index = np.full(nv, -1, dtype=np.int64)
        index[self.free] = np.arange(len(self.free))
        r, c = index[rows], index[cols]
        keep = (r >= 0) & (c >= 0)
        r, c, v = r[keep], c[keep], vals.ravel()[keep]
        if backend is None:
            backend = "scipy" if _has_scipy() else "numpy"
        self.backend = backend
        if backend == "scipy":
            import scipy.sparse as sp
            import scipy.sparse.linalg as spla

            lap = sp.csc_matrix((v, (r, c)), shape=(len(self.free), len(self.free)))
            # the Laplacian is symmetric: a symmetric ordering keeps the factors small (31 vs 38 ms
            # here)
            self._solve = spla.splu(
                lap, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True}
            ).solve
        elif backend == "numpy":
            self._solve = BandedCholesky(len(self.free), r, c, v).solve
        else:
            raise ValueError(f"backend must be 'scipy' or 'numpy', got {backend!r}")
        self.n_vertices = nv

    def solve(self, targets: np.ndarray) -> np.ndarray:
        """targets (F, 3, 3) -> X (V, 3) float64, each piece at an arbitrary translation."""
        return self.solve_collected(np.asarray(targets, dtype=np.float64) @ self.collect)

    def solve_collected(self, contrib: np.ndarray) -> np.ndarray:
        """``solve`` from ``targets @ collect`` (F, 3 coordinates, 3 corners), for a caller that
        folds a fixed factor of its targets into ``collect`` once."""
        rhs = np.stack(
            [
                np.bincount(self.faces.ravel(), contrib[:, i].ravel(), self.n_vertices)
                for i in range(3)
            ],
            axis=1,
        )
        x = np.zeros((self.n_vertices, 3))
        x[self.free] = self._solve(rhs[self.free])
        return x


def _has_scipy() -> bool:
    try:
        import scipy.sparse.linalg  # noqa: F401
    except ImportError:
        return False
    return True


class RotationPrior:
    """Rotation-only deformation transfer from the neutral body onto one identity.

    Build once per identity target (it factorises the identity's mesh, ~0.1 s), then call
    ``pose_like`` for every pose source (~20 ms). The identity may be given in any pose: each of its
    triangles is first turned back by its own rotation against the neutral body, then turned by the
    source's, in one solve (M_t = R_source,t R_identity,tᵀ). A source that is the identity itself
    therefore comes back exactly.
    """

    def __init__(
        self, identity: np.ndarray, template: Template | None = None, backend: str | None = None
    ):
        self.t = template or load_template()
        self.neutral_inv32 = neutral_frames_inv(self.t).astype(np.float32)
        self.identity = np.asarray(identity, dtype=np.float64)
        self.solver = PoissonSolver(self.identity, self.t.faces, self.t.components, backend)
        self.unrotate = np.swapaxes(self.rotations(self.identity), -1, -2)
        # M_t = R_source,t unrotate_t, and the solve needs M_t collect_t: one product per frame
        self._collect_unrotated = self.unrotate @ self.solver.collect
        self.anchors = _piece_anchors(self.t)
        self.offsets = _piece_offsets(self.t, self.anchors, self.identity)

    def rotations(self, posed: np.ndarray) -> np.ndarray:
        """(F, 3, 3) float64 rotations of the deformation gradients neutral -> posed, (V, 3) metres.
        Computed in float32 (rotations to 2e-7, half the time of float64); the solve stays
        float64."""
        frames = triangle_frames(np.asarray(posed, dtype=np.float32), self.t.faces)
        return polar_rotation(frames @ self.neutral_inv32).astype(np.float64)

    def pose_like(self, source: np.ndarray) -> np.ndarray:
        """The identity in the pose of ``source`` (13718, 3), its pelvis on the source's. (13718, 3)
        float64."""
        turned = self.rotations(source)
        x = self.solver.solve_collected(turned @ self._collect_unrotated)
        anchor = [a.triangle for a in self.anchors]  # the pieces need their triangles' M_t alone
        rot = turned[anchor] @ self.unrotate[anchor]
        return place_pieces(x, rot, self.t, self.anchors, self.offsets, np.asarray(source))

    def deformation_transfer(self, source_ref: np.ndarray, source_posed: np.ndarray) -> np.ndarray:
        """Classical deformation transfer onto this identity: the full deformation gradients from
        ``source_ref`` (the source's body in the identity's pose as given) to ``source_posed``,
        solved on the identity's factorised mesh. (13718, 3) float64, its pelvis on the posed
        source's."""
        grads = triangle_frames(
            np.asarray(source_posed, dtype=np.float64), self.t.faces
        ) @ np.linalg.inv(triangle_frames(np.asarray(source_ref, dtype=np.float64), self.t.faces))
        x = self.solver.solve(grads)
        rot = polar_rotation(grads[[a.triangle for a in self.anchors]])
        return place_pieces(x, rot, self.t, self.anchors, self.offsets, np.asarray(source_posed))


# derived from the template once (keyed by the template object, which load_template caches)
_NEUTRAL_INV: LRUCache[np.ndarray] = LRUCache(2)
_ANCHORS: LRUCache[list[_Anchor]] = LRUCache(2)


def neutral_frames_inv(t: Template) -> np.ndarray:
    """(F, 3, 3) float64 inverses of the neutral body's triangle frames, computed once per
    template."""
    return _NEUTRAL_INV.get(
        id(t), lambda: np.linalg.inv(triangle_frames(t.neutral.astype(np.float64), t.faces))
    )


def _piece_anchors(t: Template) -> list[_Anchor]:
    return _ANCHORS.get(id(t), lambda: _compute_piece_anchors(t))


def _compute_piece_anchors(t: Template) -> list[_Anchor]:
    """Each small piece (mouth, eyes) rides on the body triangle nearest its centroid."""
    body_faces = np.flatnonzero(t.components[t.faces[:, 0]] == 0)
    centres = t.neutral[t.faces[body_faces]].mean(axis=1)
    out = []
    for c in range(1, int(t.components.max()) + 1):
        piece = np.flatnonzero(t.components == c)
        nearest = body_faces[np.argmin(np.linalg.norm(centres - t.neutral[piece].mean(0), axis=1))]
        out.append(_Anchor(piece, int(nearest)))
    return out


def _piece_offsets(t: Template, anchors: list[_Anchor], mesh: np.ndarray) -> list[np.ndarray]:
    """Each small piece's centroid relative to its anchor triangle's centroid on ``mesh``."""
    return [mesh[a.piece].mean(0) - mesh[t.faces[a.triangle]].mean(0) for a in anchors]


def place_pieces(x, rot, t, anchors, rest_offsets, source) -> np.ndarray:
    """Translate every small piece so that its centroid keeps its offset from its anchor triangle,
    rotated with that triangle (``rot``: (len(anchors), 3, 3), each anchor triangle's rotation);
    then the whole body so that its pelvis joint is the source's."""
    x = x.copy()
    for a, off, r in zip(anchors, rest_offsets, rot, strict=True):
        want = x[t.faces[a.triangle]].mean(0) + r @ off
        x[a.piece] += want - x[a.piece].mean(0)
    return x + (t.pelvis(source) - t.pelvis(x))


def deformation_transfer(
    source_rest: np.ndarray,
    source_posed: np.ndarray,
    identity_rest: np.ndarray,
    template: Template | None = None,
) -> np.ndarray:
    """Classical deformation transfer (Sumner & Popović 2004): the full deformation gradients from
    the source's rest mesh to its posed mesh, applied to the identity's rest mesh. An oracle
    baseline: it needs the source's rest pose, which NIT is never given."""
    return RotationPrior(identity_rest, template).deformation_transfer(source_rest, source_posed)
