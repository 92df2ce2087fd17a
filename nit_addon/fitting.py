"""Fitting NIT's template onto a mesh of another topology (``registration.register`` calls it).

Two steps:
1. **The rig.** The shipped rig (``assets/rig.npz``, built from anny by ``lab.build_rig``: a linear
   shape space of anny's rest bodies, the bone heads as a function of it, anny's skinning weights
   and bone tree) is posed by linear blend skinning and fitted to the mesh by robust two-way
   closest points (Geman-McClure): from starts placed by geodesic landmarks (``landmarks``), or
   several turns about Z with the arms down (A-pose) or out (T-pose), keeping the best, then that
   best with its pelvis tipped forward and back; the last steps by closest points alone (a posed
   mesh's also from that fit with its spine held, kept where clearly nearer). Each
   joint's turn costs what the body allows (``_joint_stiffness``: the pelvis one bone, twist
   bones turning about their length, the knee a hinge). Shape and pose make the template's
   vertices land where they belong on the body (a bare closest-point fit slides along the
   surface: TOPOLOGY.md).
2. **Non-rigid refinement.** Each template vertex is pulled to its closest point on the mesh,
   with a Laplacian stiffness on the displacement from the rig's fit that falls over a few steps.

torch and scipy; no anny.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from functools import cache

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg  # noqa: F401  (sp.linalg)
import torch

from . import landmarks
from .prior import vector_from_rotation
from .surface import Surface, face_normals, vertex_normals
from .template import ASSETS, load_template, read_asset

RIG_PATH = ASSETS / "rig.npz"
PLANE_SIGMA = 0.06  # steps with a smaller Geman-McClure scale measure point-to-plane
DESCRIPTOR_WEIGHT = 0.5  # geodesic distances' weight beside positions when pairing points
PLANE_SLACK = 0.1  # the weight of the point-to-point distance beside the point-to-plane one
N_SAMPLES = 12000  # points sampled on the mesh's surface for the rig's fit
N_COARSE = 900  # template vertices in the first, coarse steps
N_FINE = 3000  # and in the fine steps before the last
YAWS = 8  # turns about Z tried at the start
STEPS = (30, 80, 60, 300, 70)  # coarse per start; all parameters, far then near; fine; last
SIGMAS = (0.12, 0.15, 0.05, 0.015)  # Geman-McClure scale of each step, metres (fine and last)
STIFFNESS = (3.0, 1.0, 0.3, 0.1)  # the refinement's Laplacian weights, step by step
FREE_TURN = 3e-6  # the fit's cost of a joint's turn, per rad^2: most joints
STIFF_TURN = 1e-3  # the pelvis halves, and a twist bone across its length
GIRDLE_TURN = 1e-4  # the clavicle and the shoulder blade
SPINE_HELD = 3e-4  # each of the five spine bones, in the second fit that holds the spine
# a mesh standing less than this (api.POSED_BELOW's mark) is fitted with its spine held too
HOLD_SPINE_BELOW = 0.5
SPINE_BONES = ("spine01", "spine02", "spine03", "spine04", "spine05")
HINGE_TURN = 3e-4  # the knee about any axis but its hinge
# the pelvis tipped forward and back, tried last (axis, degrees; twisted 12 degrees either way as
# well: the same mean on the 12 triplets of benchmarks/registration.py, for 3 s more)
PELVIS_TILTS = (("x", -30.0), ("x", 30.0))
RETRY_MARGIN_MM = 0.5  # how much nearer the geodesic pairs' second try must come to be kept
MAX_PULL_M = 0.04  # a template vertex farther than this from the mesh is not pulled
T_POSE_DEG = 45.0  # the arms raised from the rig's A-pose to horizontal
LANDMARK_PULL = (80, 0.05)  # steps and rate of a landmark start's pull to the rings alone
LANDMARK_STEPS = 40  # then steps with the surface, all parameters
LANDMARK_WEIGHT = (2.0, 2.0, 0.5)  # the landmarks' weight in those steps and the two after
LANDMARK_SIGMA = 0.1  # Geman-McClure scale of a ring centroid's distance, metres
# the rings that place a landmark start (Kabsch): the trunk's, seen from the head, and the
# shoulders' and hips' (see landmarks.FRACTIONS)
NECK_RING = 2  # the head's ring at the neck (landmarks.FRACTIONS)
TRUNK_RINGS = (3, 4, 5, 6, 12, 13, 19, 20, 27, 34)


@dataclass
class Fit:
    vertices: np.ndarray  # (13718, 3) float64, the template on the mesh
    rig_residual_mm: float  # how far the fitted rig's body is from the mesh, both ways (mean)
    residual_mm: float  # the template's body vertices from the mesh's surface after refinement
    seconds: float
    rig_vertices: np.ndarray  # (13718, 3) the rig's fit before the refinement


class Rig:
    """The shipped rig as torch tensors; ``pose`` gives its vertices (all, or ``subset``)."""

    def __init__(self, path=RIG_PATH):
        a = read_asset(path)
        self.mean = torch.from_numpy(a["mean"].astype(np.float32))
        self.basis = torch.from_numpy(a["basis"].astype(np.float32))
        self.heads_mean = torch.from_numpy(a["heads_mean"].astype(np.float32))
        self.heads_basis = torch.from_numpy(a["heads_basis"].astype(np.float32))
        self.parents = [int(p) for p in a["parents"]]
        idx = a["skin_indices"].astype(np.int64)
        w = np.zeros((len(idx), len(self.parents)), dtype=np.float32)
        np.add.at(w, (np.arange(len(idx))[:, None], idx), a["skin_weights"].astype(np.float32))
        self.weights = torch.from_numpy(w)  # (V, bones) dense: one matmul blends the bones
        self._levels()
        import json

        self.bones = json.loads(a["meta_json"].tobytes().decode())["bone_labels"]
        self.n_components = len(self.basis)
        self.stiffness = torch.from_numpy(_joint_stiffness(self).astype(np.float32))
        self.stiffness_spine_held = torch.from_numpy(
            _joint_stiffness(self, SPINE_HELD).astype(np.float32)
        )

    def bone(self, name: str) -> int:
        return self.bones.index(name)

    def pose(self, beta, rotvec, trans, log_scale, subset=None) -> torch.Tensor:
        sub = slice(None) if subset is None else subset
        rest = self.mean[sub] + torch.einsum("k,kvi->vi", beta, self.basis[:, sub])
        heads = self.heads_mean + torch.einsum("k,kbi->bi", beta, self.heads_basis)
        x = self.skin(rest, *self.transforms(rotvec, heads), subset)
        return torch.exp(log_scale) * x + trans

    def transforms(self, rotvec, heads) -> tuple[torch.Tensor, torch.Tensor]:
        """Each bone's world rotation (bones, 3, 3) and translation (bones, 3) for the bones'
        local turns ``rotvec`` (bones, 3; each about the bone's head, in the rest pose's axes, and
        carried down the tree, as anny's ``local-ref``) and rest heads (bones, 3)."""
        rot = _rodrigues(rotvec)
        rw, tw = [], []  # per depth of the tree, its bones' world rotations and translations
        for bones, parent_pos in self.levels:
            r, h = rot[bones], heads[bones]
            if parent_pos is None:  # the root: turned about its head
                rw.append(r)
                tw.append(h - (r @ h[..., None])[..., 0])
                continue
            r_all, t_all = torch.cat(rw), torch.cat(tw)
            rp, tp = r_all[parent_pos], t_all[parent_pos]
            r = rp @ r
            rw.append(r)
            tw.append((rp @ h[..., None])[..., 0] + tp - (r @ h[..., None])[..., 0])
        return torch.cat(rw)[self.unorder], torch.cat(tw)[self.unorder]

    def skin(self, rest, rw, tw, subset=None) -> torch.Tensor:
        """Linear blend skinning of rest vertices (all, or ``subset``'s) by the bones' world
        transforms (``transforms``)."""
        sub = slice(None) if subset is None else subset
        weights = self.weights[sub].to(rest.dtype)
        blend = weights @ torch.cat([rw, tw[..., None]], -1).reshape(-1, 12).to(rest.dtype)
        blend = blend.reshape(-1, 3, 4)
        return (blend[:, :, :3] @ rest[..., None])[..., 0] + blend[:, :, 3]

    def _levels(self):
        """The bones by depth in the tree, each level with its parents' positions in the order
        the levels are computed (``pose`` runs one batched product a level)."""
        depth = []
        for p in self.parents:
            depth.append(0 if p < 0 else depth[p] + 1)
        depth = np.asarray(depth)
        order = np.concatenate([np.flatnonzero(depth == d) for d in range(depth.max() + 1)])
        position = np.empty(len(order), dtype=np.int64)
        position[order] = np.arange(len(order))
        self.levels = []
        for d in range(depth.max() + 1):
            bones = np.flatnonzero(depth == d)
            parents = (
                None if d == 0 else torch.from_numpy(position[np.asarray(self.parents)[bones]])
            )
            self.levels.append((torch.from_numpy(bones), parents))
        self.unorder = torch.from_numpy(position)


def _joint_stiffness(rig: Rig, spine: float = FREE_TURN) -> np.ndarray:
    """(bones, 3, 3): each bone's turn r costs r^T K r in the fit. A human's joints are not 104
    free ball joints: the two halves of the pelvis are one bone, a twist bone (upper arm, forearm,
    thigh, shin) turns about its own length only, the knee bends about one axis, and the clavicle
    and shoulder blade move a little. Without this the fit spread a hip's bend over the pelvis
    halves and a shoulder's over the clavicle and twist bones, and the skin slid along the limbs
    (a deep squat read back 45 mm off on the thighs, 43 on the upper arms). spine: the cost of
    each spine bone's turn (free by default; ``SPINE_HELD`` in the fit that holds it)."""
    heads = rig.heads_mean.numpy().astype(np.float64)
    eye = np.eye(3)
    k = np.tile(FREE_TURN * eye, (len(rig.bones), 1, 1))

    def along(bone: str, child: str) -> np.ndarray:
        a = heads[rig.bone(child)] - heads[rig.bone(bone)]
        return a / np.linalg.norm(a)

    for b in SPINE_BONES:
        k[rig.bone(b)] = spine * eye
    for s in ("L", "R"):
        k[rig.bone(f"pelvis.{s}")] = STIFF_TURN * eye
        for b in (f"clavicle.{s}", f"shoulder01.{s}"):
            k[rig.bone(b)] = GIRDLE_TURN * eye
        twists = (
            (f"upperarm02.{s}", f"lowerarm01.{s}"),
            (f"lowerarm02.{s}", f"wrist.{s}"),
            (f"upperleg02.{s}", f"lowerleg01.{s}"),
            (f"lowerleg02.{s}", f"foot.{s}"),
        )
        for bone, child in twists:  # free about the bone's length, stiff across it
            a = along(bone, child)
            k[rig.bone(bone)] = STIFF_TURN * (eye - np.outer(a, a)) + FREE_TURN * np.outer(a, a)
        hinge = eye[0]  # the knee bends about X (lab.poses: knee flexion +X)
        k[rig.bone(f"lowerleg01.{s}")] = HINGE_TURN * (eye - np.outer(hinge, hinge)) + (
            FREE_TURN * np.outer(hinge, hinge)
        )
    return k


@cache
def load_rig() -> Rig:
    return Rig()


def _rodrigues(r: torch.Tensor) -> torch.Tensor:
    theta = torch.sqrt((r * r).sum(-1, keepdim=True) + 1e-12)
    k = r / theta
    zero = torch.zeros_like(k[:, 0])
    kx = torch.stack(
        [zero, -k[:, 2], k[:, 1], k[:, 2], zero, -k[:, 0], -k[:, 1], k[:, 0], zero], 1
    ).reshape(-1, 3, 3)
    s, c = torch.sin(theta)[..., None], torch.cos(theta)[..., None]
    return torch.eye(3) + s * kx + (1 - c) * kx @ kx


def sample_surface(verts: np.ndarray, faces: np.ndarray, n: int, seed: int = 0):
    """n points spread over the mesh by area, and their triangles' unit normals."""
    fn = face_normals(verts, faces)
    area = np.linalg.norm(fn, axis=1)
    if not area.sum() > 0:
        raise ValueError("the mesh has no area: every triangle is degenerate")
    rng = np.random.default_rng(seed)
    f = rng.choice(len(faces), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    tri = verts[faces[f]]
    pts = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    return pts, fn[f] / np.maximum(area[f], 1e-20)[:, None]


class _Objective:
    """Robust two-way closest-point distance between the posed rig and the mesh's samples."""

    def __init__(self, samples, normals, body: np.ndarray):
        from scipy.spatial import cKDTree

        self.samples = samples
        self.normals = normals
        self.s_t = torch.from_numpy(samples.astype(np.float32))
        self.n_t = torch.from_numpy(normals.astype(np.float32))
        self.tree = cKDTree(samples)
        self.body = body
        self.faces = load_template().faces
        self.template_keys = None  # (13718, 5) weighted descriptors, where pairs use them
        self.sample_points = samples  # what the reverse query searches: samples (+ descriptors)

    def with_descriptors(self, rings: landmarks.Rings, verts: np.ndarray) -> _Objective:
        """This objective with its pairs found in space and geodesic distance together: each
        point carries its distances to the five extremities (the template's scaled to the
        mesh's reference lengths), so that a pair on the thigh is not half a thigh apart along it
        (closest points alone slide)."""
        import copy

        from scipy.spatial import cKDTree

        tr, _ = _template_rings()
        out = copy.copy(self)
        near = cKDTree(verts).query(self.samples)[1]
        ref = rings.references
        keys = DESCRIPTOR_WEIGHT * landmarks.descriptors(rings.distances[:, near], ref, ref)
        out.template_keys = DESCRIPTOR_WEIGHT * landmarks.descriptors(
            tr.distances, tr.references, ref
        )
        out.sample_points = np.hstack([self.samples, keys])
        out.tree = cKDTree(out.sample_points)
        return out

    def __call__(self, x: torch.Tensor, sigma: float, x_normals=None, index=None):
        """index: the template vertices x stands for (their descriptors)."""
        from scipy.spatial import cKDTree

        xn = x.detach().numpy().astype(np.float64)
        if self.template_keys is not None:
            xn = np.hstack([xn, self.template_keys[index]])
        _, j = self.tree.query(xn)
        _, i = cKDTree(xn).query(self.sample_points)
        w1 = torch.ones(len(xn))
        w2 = torch.ones(len(self.samples))
        if x_normals is not None:  # pairs whose surfaces face apart are no pairs
            w1 = torch.from_numpy(((x_normals * self.normals[j]).sum(1) > 0.2).astype(np.float32))
            w2 = torch.from_numpy(((x_normals[i] * self.normals).sum(1) > 0.2).astype(np.float32))
        # point-to-plane, plus a little point-to-point: the samples are centimetres apart, and a
        # point-to-point distance to them would be biased by their spacing
        # spacing; far from the mesh (a large sigma) point-to-point finds the body's turn better
        n_t = self.n_t
        r1, r2 = x - self.s_t[j], x[i] - self.s_t
        d1, d2 = (r1 * r1).sum(1), (r2 * r2).sum(1)
        if sigma <= PLANE_SIGMA:
            d1 = ((r1 * n_t[j]).sum(1)) ** 2 + PLANE_SLACK * d1
            d2 = ((r2 * n_t).sum(1)) ** 2 + PLANE_SLACK * d2
        s2 = sigma * sigma
        rho1 = (w1 * s2 * d1 / (d1 + s2)).sum() / w1.sum().clamp(min=1)
        rho2 = (w2 * s2 * d2 / (d2 + s2)).sum() / w2.sum().clamp(min=1)
        return rho1 + rho2


class _Params:
    def __init__(self, rig: Rig, yaw: float, arms_deg: float, trans, log_scale):
        rot = torch.zeros(len(rig.bones), 3)
        rot[0, 2] = yaw
        if arms_deg:
            a = np.deg2rad(arms_deg)
            rot[rig.bone("upperarm01.L"), 1] = -a
            rot[rig.bone("upperarm01.R"), 1] = a
        self.beta = torch.zeros(rig.n_components, requires_grad=True)
        self.rot = rot.requires_grad_(True)
        self.trans = torch.as_tensor(trans, dtype=torch.float32).clone().requires_grad_(True)
        self.log_scale = torch.tensor(float(log_scale), requires_grad=True)
        self.spine_held = False  # its spine's turns cost SPINE_HELD (Rig.stiffness_spine_held)

    def tilted(self, rig: Rig, axis: str, degrees: float) -> _Params:
        """A copy with the root turned about one of its own axes ("x": left-right, tipping the
        pelvis; "z": up, twisting it), the thighs and the spine turned back so that the legs and
        the trunk stay about where they were (the hip joints, off the root's axis, move a
        little)."""
        from scipy.spatial.transform import Rotation

        q = copy.copy(self)
        rot = self.rot.detach().numpy().astype(np.float64).copy()
        root = Rotation.from_rotvec(rot[0])
        tip = Rotation.from_euler(axis, degrees, degrees=True)
        back = (root * tip).inv() * root  # the root's change, seen from its children
        rot[0] = (root * tip).as_rotvec()
        b = rig.bone("spine05")
        rot[b] = (back * Rotation.from_rotvec(rot[b])).as_rotvec()
        for s in ("L", "R"):  # a thigh's turn, seen through its pelvis half
            half, b = (
                Rotation.from_rotvec(rot[rig.bone(f"pelvis.{s}")]),
                rig.bone(f"upperleg01.{s}"),
            )
            rot[b] = (half.inv() * back * half * Rotation.from_rotvec(rot[b])).as_rotvec()
        q.rot = torch.from_numpy(rot.astype(np.float32)).requires_grad_(True)
        q.beta = self.beta.detach().clone().requires_grad_(True)
        q.trans = self.trans.detach().clone().requires_grad_(True)
        q.log_scale = self.log_scale.detach().clone().requires_grad_(True)
        return q

    def pose(self, rig: Rig, subset=None):
        return rig.pose(self.beta, self.rot, self.trans, self.log_scale, subset)

    def regulariser(self, rig: Rig) -> torch.Tensor:
        """Small shapes, and turns costed joint by joint (``_joint_stiffness``)."""
        r = self.rot[1:]
        k = rig.stiffness_spine_held if self.spine_held else rig.stiffness
        turn = torch.einsum("bi,bij,bj->", r, k[1:], r)
        return 2e-7 * (self.beta**2).sum() + turn


@cache
def _template_rings():
    """The template's rings at rest (the rig's mean body) and its extremities' distances."""
    rig, t = load_rig(), load_template()
    rest = rig.mean.numpy().astype(np.float64)
    body = t.components == 0
    left_hand = rest[np.argmax(rest[:, 0])]  # the body's left is +X
    left_foot = np.array([0.1, 0.0, rest[:, 2].min()])
    return landmarks.template_rings(rest, t.faces, body, left_hand, left_foot)


class _Landmarks:
    """The mesh's ring centroids as targets for the template's: a robust distance between them."""

    def __init__(self, rings: landmarks.Rings):
        tr, _ = _template_rings()
        w = tr.weights.tocoo()
        self.vertices = torch.from_numpy(np.unique(w.col))
        col = np.searchsorted(self.vertices.numpy(), w.col)
        self.weights = torch.zeros(w.shape[0], len(self.vertices))
        self.weights[w.row, col] = torch.from_numpy(w.data.astype(np.float32))
        self.targets = torch.from_numpy(rings.points.astype(np.float32))
        self.rings = rings

    def __call__(self, params: _Params, rig: Rig, far: bool = False) -> torch.Tensor:
        """Geman-McClure on the centroids' distances; far: their plain distance (a pull that
        does not fade however far a limb is, for the first steps)."""
        x = params.pose(rig, self.vertices)
        d = ((self.weights @ x - self.targets) ** 2).sum(1)
        if far:
            return torch.sqrt(d + 1e-4).mean()
        s2 = LANDMARK_SIGMA**2
        return (s2 * d / (d + s2)).mean()

    def pull(self, params: _Params, rig: Rig, steps: int, lr: float) -> None:
        """The limbs (every bone's turn), the scale and the place moved to the centroids alone."""
        opt = torch.optim.Adam([params.rot, params.trans, params.log_scale], lr=lr)
        for _ in range(steps):
            opt.zero_grad()
            (self(params, rig, far=True) + params.regulariser(rig)).backward()
            params.trans.grad *= 0.25
            params.log_scale.grad *= 0.25
            opt.step()

    def place(self, params: _Params, rig: Rig) -> None:
        """The root's turn, the scale and the translation that best put the template's trunk
        rings on the mesh's (Kabsch with scale), any way up."""
        tr, _ = _template_rings()
        src = tr.points[list(TRUNK_RINGS)]
        dst = self.rings.points[list(TRUNK_RINGS)]
        sc, dc = src.mean(0), dst.mean(0)
        a, b = src - sc, dst - dc
        u, sv, vt = np.linalg.svd(b.T @ a)
        d = np.sign(np.linalg.det(u @ vt))
        r = u @ np.diag([1, 1, d]) @ vt
        scale = (sv * [1, 1, d]).sum() / (a**2).sum()
        h = rig.heads_mean[0].numpy().astype(np.float64)
        t = dc - scale * r @ sc
        with torch.no_grad():
            params.rot[0] = torch.from_numpy(vector_from_rotation(r).astype(np.float32))
            params.log_scale.fill_(float(np.log(scale)))
            params.trans.copy_(torch.from_numpy((t - scale * h + scale * r @ h).astype(np.float32)))


def _optimise(params: _Params, rig, objective, subset, steps, sigma, which, lr=0.02, marks=None):
    """Adam on the robust distance (and the landmarks' with weight marks[1], where given as
    (landmarks, weight))."""
    groups = {
        "global": [
            {"params": [params.trans], "lr": lr * 0.25},
            {"params": [params.log_scale], "lr": lr * 0.25},
        ],
    }
    groups["all"] = groups["global"] + [
        {"params": [params.beta], "lr": lr * 5},
        {"params": [params.rot], "lr": lr},
    ]
    opt = torch.optim.Adam(groups[which], lr=lr)
    root_only = which == "global"
    full = subset is None
    faces = objective.faces
    loss = None
    for _ in range(steps):
        opt.zero_grad()
        x = params.pose(rig, subset)
        normals = None
        if full:
            normals = vertex_normals(x.detach().numpy().astype(np.float64), faces)[objective.body]
            x = x[objective.body]
        loss = objective(x, sigma, normals, objective.body if full else subset.numpy())
        total = loss + params.regulariser(rig)
        if marks is not None:
            total = total + marks[1] * marks[0](params, rig)
        total.backward()
        if root_only:  # only the root's rotation (the body's turn and lean) moves
            params.rot.grad[1:] = 0
            params.beta.grad = None
        opt.step()
    return float(loss.detach())


def fit_template(verts: np.ndarray, faces: np.ndarray, progress=None) -> Fit:
    """The template fitted onto the mesh (verts (V, 3) metres, Z up, faces (F, 3) triangles).
    progress(fraction) is called as it goes; it may raise to stop the fit.

    torch runs on one thread here: its sums over several threads change order from run to run,
    and the fit carried those last bits to 2.6 mm between two registrations of one mesh (two
    processes of a batch bake would read one animation differently); one thread is exactly
    repeatable and as fast (28.4 against 28.3 s)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _fit_template(verts, faces, progress)
    finally:
        torch.set_num_threads(threads)


def _fit_template(verts: np.ndarray, faces: np.ndarray, progress=None) -> Fit:
    t0 = time.perf_counter()
    torch.manual_seed(0)
    tell = progress or (lambda f: None)
    verts = np.asarray(verts, dtype=np.float64)
    rig = load_rig()
    t = load_template()
    body = np.flatnonzero(t.components == 0)
    samples, normals = sample_surface(verts, faces, N_SAMPLES)
    objective = _Objective(samples, normals, body)
    coarse, fine = (
        torch.from_numpy(np.sort(np.random.default_rng(k).choice(body, n, replace=False)))
        for k, n in enumerate((N_COARSE, N_FINE))
    )
    centre = samples.mean(0)
    rest = rig.mean.numpy().astype(np.float64)
    spread = np.sqrt(((samples - centre) ** 2).sum(1).mean())
    rest_spread = np.sqrt(((rest - rest.mean(0)) ** 2).sum(1).mean())
    log_scale = float(np.log(spread / rest_spread))
    marks = _mesh_landmarks(verts, faces)
    posed = _standing(verts, marks[0].rings) < HOLD_SPINE_BELOW if marks else True
    # with landmarks, one start per labelling of left and right, placed by the rings, its pairs
    # found by place and geodesic distance; without, turns about Z with the arms down and out
    starts = [None] * len(marks) if marks else list(range(2 * YAWS))
    candidates = []
    for k, lm in enumerate(marks or starts):
        if marks:
            p = _Params(rig, 0.0, 0.0, np.zeros(3), log_scale)
            obj = objective.with_descriptors(lm.rings, verts) if DESCRIPTOR_WEIGHT else objective
            lm.place(p, rig)
            lm.pull(p, rig, *LANDMARK_PULL)
            w = LANDMARK_WEIGHT[0]
            _optimise(p, rig, obj, coarse, LANDMARK_STEPS, SIGMAS[1], "all", marks=(lm, w))
            with torch.no_grad():
                loss = float(obj(p.pose(rig, coarse), SIGMAS[0], None, coarse.numpy()))
        else:
            lm, obj = None, objective
            yaw = 2 * np.pi * (k % YAWS) / YAWS
            p = _Params(rig, yaw, T_POSE_DEG if k >= YAWS else 0.0, np.zeros(3), log_scale)
            with torch.no_grad():
                x0 = p.pose(rig, coarse).numpy().mean(0)
                p.trans.copy_(torch.from_numpy(centre - x0))
            loss = _optimise(p, rig, obj, coarse, STEPS[0], SIGMAS[0], "global")
        candidates.append((loss, k, p, lm, obj))
        tell(0.3 * (k + 1) / len(starts))
    candidates.sort(key=lambda s: s[0])
    # every labelling goes on (they look alike until the near steps); of the plain starts, two
    best = None
    kept = candidates if marks else candidates[:2]
    surface = Surface(verts, faces)
    for rank, (_, _, p, lm, obj) in enumerate(kept):
        w1, w2 = LANDMARK_WEIGHT[1:]
        _optimise(p, rig, obj, coarse, STEPS[1], SIGMAS[1], "all", marks=lm and (lm, w1))
        _optimise(p, rig, obj, coarse, STEPS[2], SIGMAS[2], "all", marks=lm and (lm, w2))
        # judged alike by the whole body's two-way distance: the robust distance on a subset
        # with the rings let a dressed body's arms cross (its hands told left for right) win
        with torch.no_grad():
            loss = _two_way_mm(p.pose(rig).numpy().astype(np.float64)[body], samples, surface)
        if best is None or loss < best[0]:
            best = (loss, p, lm, obj)
        tell(0.3 + 0.5 * (rank + 1) / len(kept))
    # the pelvis tipped forward and back with the thighs and the trunk held: a deep squat's or a
    # kneeling body's hips fit about as well with the pelvis tipped 30 degrees and the bend
    # shared out between it and the spine (the skin then slides 40 mm over the hips)
    _, p0, lm, obj = best
    for axis, tilt in PELVIS_TILTS:
        q = p0.tilted(rig, axis, tilt)
        marks = lm and (lm, LANDMARK_WEIGHT[2])
        _optimise(q, rig, obj, coarse, STEPS[2], SIGMAS[2], "all", marks=marks)
        with torch.no_grad():
            loss = _two_way_mm(q.pose(rig).numpy().astype(np.float64)[body], samples, surface)
        if loss < best[0]:
            best = (loss, q, lm, obj)
        tell(0.8 + 0.05 * (PELVIS_TILTS.index((axis, tilt)) + 1) / len(PELVIS_TILTS))
    # the fine steps by closest points alone: the extremities' distances served to find the pose
    # and would now pull the limbs along themselves (a mesh's foot tip without toes is 30 mm from
    # the template's); many steps on a subset first (70 on the whole body stopped the thighs 19 mm
    # low on a standing body)
    found, p, lm, obj = best
    q = p.tilted(rig, "x", 0.0)  # a copy, for a second try
    held = p.tilted(rig, "x", 0.0) if posed else None
    rig_residual, x = _settle(p, rig, objective, fine, samples, surface, body)
    if rig_residual > found and obj is not objective:
        # closest points alone threw a limb off where they should only have settled it (a lunge's
        # hand on its knee went 13 -> 180 mm onto the thigh): again with the pairs found by
        # geodesic distance too, kept where clearly nearer (two settled fits differ by tenths)
        again = _settle(q, rig, obj, fine, samples, surface, body)
        if again[0] < rig_residual - RETRY_MARGIN_MM:
            rig_residual, x = again
    tell(0.85)
    if held is not None:
        # a posed body once more with the spine held: with each spine bone free, a deep squat's
        # fit tipped the pelvis 55 degrees forward and bent the spine as far back (its hips read
        # back 34 mm off); held, the hip joints take the bend (15 mm). Kept where clearly nearer
        # the mesh: a forward bend or a twist needs the spine free
        held.spine_held = True
        marks = lm and (lm, LANDMARK_WEIGHT[2])
        _optimise(held, rig, obj, coarse, STEPS[2], SIGMAS[2], "all", marks=marks)
        again = _settle(held, rig, objective, fine, samples, surface, body)
        if again[0] < rig_residual - RETRY_MARGIN_MM:
            rig_residual, x = again
    tell(0.9)
    rig_x = x
    x = refine_onto(x, surface)
    _, _, _, dist = surface.closest(x[body])
    tell(1.0)
    return Fit(x, rig_residual, float(1000 * dist.mean()), time.perf_counter() - t0, rig_x)


def _settle(p: _Params, rig: Rig, objective, fine, samples, surface, body):
    """The fine steps (a subset, then all vertices) on p: (the two-way distance, the vertices)."""
    _optimise(p, rig, objective, fine, STEPS[3], SIGMAS[3], "all", lr=0.01)
    _optimise(p, rig, objective, None, STEPS[4], SIGMAS[3], "all", lr=0.01)
    with torch.no_grad():
        x = p.pose(rig).numpy().astype(np.float64)
    return _two_way_mm(x[body], samples, surface), x


def _mesh_landmarks(verts, faces) -> list[_Landmarks]:
    """The mesh's rings under each labelling of left and right, or none where its extremities
    are not a head, hands and feet (the A- and T-pose starts still run)."""
    _, pattern = _template_rings()
    try:
        return [_Landmarks(r) for r in landmarks.mesh_rings(verts, faces, pattern)]
    except landmarks.NoLandmarks:
        return []


def standing(verts: np.ndarray, faces: np.ndarray) -> float:
    """How near a rest pose (A or T) a mesh stands: the mean ratio of straight-line to geodesic
    distance between its five extremities (bent knees, elbows, hips or back lower it), less 0.5
    for each hand raised above the neck; -inf where no landmarks are found."""
    _, pattern = _template_rings()
    try:
        (r,) = landmarks.mesh_rings(verts, faces, pattern, landmarks.LABELLINGS[:1])
    except landmarks.NoLandmarks:
        return -np.inf
    return _standing(verts, r)


def _standing(verts: np.ndarray, r: landmarks.Rings) -> float:
    """``standing`` from the mesh's rings (under any labelling: it reads both hands alike)."""
    tips = verts[r.extremities]
    iu = np.triu_indices(5, 1)
    straight = np.linalg.norm(tips[:, None] - tips[None], axis=-1)[iu]
    ratio = float((straight / r.distances[:, r.extremities][iu]).mean())
    belly = r.points[len(landmarks.FRACTIONS[landmarks.HEAD]) - 1]  # the head's last ring
    axis = (tips[landmarks.HEAD] - belly) / np.linalg.norm(tips[landmarks.HEAD] - belly)
    neck = (r.points[NECK_RING] - belly) @ axis
    raised = sum((tips[h] - belly) @ axis > neck for h in (landmarks.HAND_L, landmarks.HAND_R))
    return ratio - 0.5 * raised


def _two_way_mm(x_body, samples, surface: Surface) -> float:
    """The mean of the template body's distance to the mesh and the mesh's samples' distance to
    the template's body vertices, mm."""
    from scipy.spatial import cKDTree

    d1 = surface.closest(x_body)[3]
    d2, _ = cKDTree(x_body).query(samples)
    return float(500 * (d1.mean() + d2.mean()))


def refine_onto(x: np.ndarray, surface: Surface) -> np.ndarray:
    """The template (V, 3) pulled onto the mesh: each body vertex to its closest point on it,
    smoothed by a Laplacian stiffness on the displacement that falls step by step."""
    from .geometry import uniform_laplacian

    t = load_template()
    lap = uniform_laplacian(t.faces, t.n_vertices)
    ltl = (lap.T @ lap).tocsc()
    body = t.components == 0
    fn = face_normals(surface.verts, surface.faces)
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-20)
    x0 = x.copy()
    cur = x.copy()
    eye = sp.identity(t.n_vertices, format="csc")
    for lam in STIFFNESS:
        face, _, closest, dist = surface.closest(cur)
        n = vertex_normals(cur, t.faces)
        keep = body & (dist < MAX_PULL_M) & ((n * fn[face]).sum(1) > 0.3)
        w = sp.diags(keep.astype(np.float64), format="csc")
        a = (w + lam * ltl + 1e-8 * eye).tocsc()
        rhs = keep[:, None] * (closest - x0)
        solve = sp.linalg.factorized(a)
        d = np.stack([solve(rhs[:, i]) for i in range(3)], 1)
        cur = x0 + d
    return cur
