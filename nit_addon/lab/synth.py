"""ExtAnny data synthesis: anny identities, poses, clothing-like displacement layers and a
self-intersection check. Needs the `train` extra (anny); inference never imports this module.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import torch

from ..geometry import vertex_normals
from ..template import load_template
from . import poses as P

PHENOTYPES = ("gender", "age", "muscle", "weight", "height", "proportions")
EXTREME_KINDS = ("heavy", "thin_tall", "child", "muscular")
GARMENTS = ("skirt", "backpack", "hat", "jacket")


@dataclass
class Identity:
    """anny shape parameters of one identity, and an optional garment layer (dressed set only)."""

    phenotypes: dict[str, float]
    local_changes: dict[str, float]
    kind: str = "regular"
    garments: tuple[str, ...] = ()

    def to_json(self) -> dict:
        d = {"kind": self.kind, "phenotypes": self.phenotypes, "local_changes": self.local_changes}
        return d | ({"garments": list(self.garments)} if self.garments else {})


def _r(x: float) -> float:
    return round(float(x), 4)  # meta.json stays readable; generation uses exactly these values


def sample_identity(
    rng: np.random.Generator, labels: list[str], extreme_rate: float = 0.15
) -> Identity:
    """A plausible adult or teenager, or with probability extreme_rate one of the extreme kinds."""
    ph = {
        "gender": rng.beta(0.6, 0.6),
        "age": rng.uniform(0.4, 1.0),
        "muscle": rng.beta(2, 2),
        "weight": rng.beta(2, 2),
        "height": rng.beta(2, 2),
        "proportions": rng.beta(2, 2),
    }
    kind = "regular"
    if rng.random() < extreme_rate:
        kind = EXTREME_KINDS[rng.integers(len(EXTREME_KINDS))]
        ph |= {
            "heavy": {"weight": rng.uniform(0.9, 1.0), "muscle": rng.uniform(0.0, 0.4)},
            "thin_tall": {"weight": rng.uniform(0.0, 0.1), "height": rng.uniform(0.9, 1.0)},
            "child": {"age": rng.uniform(0.1, 0.3)},
            "muscular": {"muscle": rng.uniform(0.9, 1.0), "weight": rng.uniform(0.5, 0.8)},
        }[kind]
    chosen = rng.choice(len(labels), size=rng.integers(8, 25), replace=False)
    lc = {labels[i]: _r(np.clip(rng.normal(0.0, 0.35), -1, 1)) for i in sorted(chosen)}
    return Identity({k: _r(v) for k, v in ph.items()}, lc, kind)


def sample_extreme_identity(rng: np.random.Generator, labels: list[str]) -> Identity:
    """Out of the training distribution: every phenotype at a bound and 30 strong local changes."""
    ph = {k: float(rng.integers(2)) for k in PHENOTYPES}
    ph["age"] = float(rng.choice([0.25, 1.0]))  # age 0 is a baby: not a body anyone retargets onto
    chosen = rng.choice(len(labels), size=30, replace=False)
    lc = {labels[i]: _r(rng.choice([-1, 1]) * rng.uniform(0.6, 1.0)) for i in sorted(chosen)}
    return Identity(ph, lc, "extreme")


def sample_wide_identity(rng: np.random.Generator, labels: list[str]) -> Identity:
    """Beyond sample_identity's plausible bodies, towards the extreme set: each phenotype at one of
    its bounds with probability 0.4, else anywhere in its range (age from 0.15: no babies), and 15
    to 35 local changes anywhere in [-1, 1]. For training: the encoder sees the corners of the
    identity space without the extreme test identities' own draws."""
    ph = {
        k: float(rng.integers(2)) if rng.random() < 0.4 else float(rng.uniform(0, 1))
        for k in PHENOTYPES
    }
    ph["age"] = float(np.clip(ph["age"], 0.15, 1.0))
    chosen = rng.choice(len(labels), size=rng.integers(15, 36), replace=False)
    lc = {labels[i]: _r(rng.uniform(-1, 1)) for i in sorted(chosen)}
    return Identity({k: _r(v) for k, v in ph.items()}, lc, "wide")


def sample_pose(rng: np.random.Generator, family_rate: float = 0.7) -> tuple[str, dict[str, float]]:
    """(family name or 'random', anatomical pose)."""
    if rng.random() < family_rate:
        fam = P.FAMILIES[rng.integers(len(P.FAMILIES))]
        return fam, P.family_pose(fam, rng)
    return "random", P.random_pose(rng)


class BodyModel:
    """anny, float32, with the 254 default local changes; bodies as (B, 13718, 3) float32 metres
    with the pelvis (root bone head) at the origin."""

    def __init__(self, topology: str = "anny"):
        import anny

        self.anny_version = anny.__version__
        self.topology = topology
        self.model = anny.Anny(topology=topology, local_changes="default").to(torch.float32)
        self.faces = self.model.get_triangular_faces().numpy().astype(np.int64)
        self.n_vertices = int(self.model.template_vertices.shape[0])
        self.lc_labels = list(self.model.local_change_labels)
        self.template = load_template()
        self._neutral_normals_faces = torch.as_tensor(self.template.faces)

    def _params(self, ids: list[Identity]) -> tuple[torch.Tensor, torch.Tensor]:
        ph = torch.tensor(
            [[i.phenotypes.get(k, 0.5) for k in PHENOTYPES] for i in ids], dtype=torch.float32
        )
        lc = torch.zeros(len(ids), len(self.lc_labels))
        for n, i in enumerate(ids):
            for k, v in i.local_changes.items():
                lc[n, self.lc_labels.index(k)] = v
        return ph, lc

    @torch.no_grad()
    def generate(
        self, ids: list[Identity], poses: list[dict[str, float]], batch: int = 64
    ) -> np.ndarray:
        """Identity ids[n] in pose poses[n] for every n. Garments are displaced in rest space and
        skinned with anny's own weights, so a dressed body has exact ground truth in every pose."""
        assert len(ids) == len(poses)
        m = self.model
        out = np.empty((len(ids), self.n_vertices, 3), dtype=np.float32)
        for s in range(0, len(ids), batch):
            bi, bp = ids[s : s + batch], poses[s : s + batch]
            pose_t = P.pose_matrices(bp, list(m.bone_labels), m.reference_bone_orientations.numpy())
            ph, lc = self._params(bi)
            pose_t, ph_t, lc_t, fa_t = m.get_tensor_inputs(pose_t, ph, lc, None)
            coeffs = m._get_phenotype_blendshape_coefficients(ph_t, lc_t, fa_t)
            rest = m.get_rest_model(coeffs)
            rest_v = rest["rest_vertices"]
            if any(i.garments for i in bi):
                assert self.topology == "anny", "garments are displaced on the template"
                rest_v = rest_v + torch.from_numpy(
                    np.stack(
                        [
                            garment_displacement(v, i.garments, self.template)
                            for v, i in zip(rest_v.numpy(), bi, strict=True)
                        ]
                    )
                )
            transforms, bone_poses = m.get_bone_transforms(pose_t, rest["rest_bone_poses"])
            verts = m.get_skinned_vertices(rest_vertices=rest_v, bone_transforms=transforms)
            out[s : s + len(bi)] = (verts - bone_poses[:, :1, :3, 3]).numpy()
        return out


def garment_displacement(rest: np.ndarray, garments: tuple[str, ...], template) -> np.ndarray:
    """(V, 3) rest-space displacement of a garment layer on one identity's rest body (metres)."""
    names = template.part_names
    part = np.array(names)[template.part_labels]
    body = template.components == 0
    n = vertex_normals(
        torch.from_numpy(np.asarray(rest, dtype=np.float64))[None], torch.as_tensor(template.faces)
    )
    n = n[0].numpy()
    z = rest[:, 2]
    d = np.zeros_like(rest)
    in_part = lambda *ps: body & np.isin(part, ps)  # noqa: E731
    if "jacket" in garments:  # a thick layer over the torso and arms
        m = in_part(
            "chest", "belly", "hips", "neck", "upperarm.L", "upperarm.R", "forearm.L", "forearm.R"
        )
        m &= z > np.percentile(z[in_part("hips")], 50)
        d[m] += 0.025 * n[m]
    if "skirt" in garments:  # flares out from the hips to just above the knee
        top = np.percentile(z[in_part("hips")], 30)
        knee = np.percentile(z[in_part("shin.L")], 95)
        m = in_part("hips", "thigh.L", "thigh.R", "belly") & (z < top) & (z > knee)
        t = np.clip((top - z[m]) / (top - knee), 0, 1)
        radial = rest[m] * np.array([1.0, 1.0, 0.0])
        radial /= np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-9)
        d[m] += (0.01 + 0.09 * t**1.5)[:, None] * radial
    if "backpack" in garments:  # a box-like bump between the shoulder blades
        m = in_part("chest", "belly") & (n[:, 1] > 0.3)
        c = np.array([0.0, rest[m, 1].max(), np.percentile(z[in_part("chest")], 40)])
        w = np.exp(-(((rest[m, 0] - c[0]) / 0.12) ** 4 + ((rest[m, 2] - c[2]) / 0.18) ** 4))
        d[m, 1] += 0.09 * w
    if "hat" in garments:  # a dome with a small brim on top of the head
        head = in_part("head")
        top = z[head].max()
        m = head & (z > top - 0.09)
        h = np.clip((z[m] - (top - 0.09)) / 0.09, 0, 1)
        d[m] += (0.012 + 0.03 * h)[:, None] * n[m] + np.array([0, 0, 0.02]) * h[:, None]
    return d.astype(np.float32)


class CollisionCheck:
    """Self-intersection test on the coarse body surface: a level-2 vertex that lies behind the
    level-1 surface of a body part that is not its neighbour (two steps or more apart in the part
    graph) is inside the body. ``depth`` gives the deepest such penetration per mesh, in metres."""

    def __init__(self, template, radius: float = 0.05):
        self.level_idx = level_indices(template, 1)
        self.faces = template.levels[1].faces
        self.body = np.flatnonzero(template.components[self.level_idx] == 0)
        self.parts = template.part_labels[self.level_idx[self.body]]
        n_parts = len(template.part_names)
        f, pl = template.faces, template.part_labels
        a = sp.coo_matrix(
            (np.ones(3 * len(f)), (pl[f].ravel(), pl[f[:, [1, 2, 0]]].ravel())),
            shape=(n_parts, n_parts),
        ).tocsr()
        a = ((a + a.T + sp.identity(n_parts)) > 0).astype(float)
        self.near = (a @ a).toarray() > 0  # parts within two steps may crease into each other
        self.radius = radius
        # level-2 vertices are a subset of level 1: their positions among the level-1 body vertices
        pos = {v: i for i, v in enumerate(self.level_idx[self.body])}
        lvl2 = level_indices(template, 2)
        self.probe = np.array([pos[v] for v in lvl2[template.components[lvl2] == 0]])
        self._faces_t = torch.from_numpy(self.faces)
        self._far = torch.from_numpy(
            ~self.near[self.parts[self.probe][:, None], self.parts[None, :]]
        )

    def depth(self, verts: np.ndarray, chunk: int = 2) -> np.ndarray:
        """verts (B, 13718, 3) -> (B,) deepest penetration in metres, 0 where none.

        For every probe vertex p, take the nearest level-1 vertex q of a far part; p is inside the
        body when it lies behind q's surface (and the two surfaces face each other)."""
        out = np.zeros(len(verts))
        for s in range(0, len(verts), chunk):
            lv = torch.from_numpy(np.asarray(verts[s : s + chunk])[:, self.level_idx])
            n_all = vertex_normals(lv, self._faces_t)[:, self.body]
            q_all = lv[:, self.body]
            p, n = q_all[:, self.probe], n_all[:, self.probe]
            d = torch.cdist(p, q_all).masked_fill_(~self._far, float("inf"))
            dist, q = d.min(dim=2)
            idx = q[..., None].expand(-1, -1, 3)
            pq, nq = torch.gather(q_all, 1, idx), torch.gather(n_all, 1, idx)
            behind = -((p - pq) * nq).sum(-1)
            facing = (n * nq).sum(-1) < 0.2  # not two sides of one thin sheet
            inside = (dist < self.radius) & (behind > 0) & facing
            out[s : s + len(lv)] = (
                torch.where(inside, behind, torch.zeros_like(behind)).amax(dim=1).numpy()
            )
        return out


def level_indices(template, level: int) -> np.ndarray:
    """(V_level,) indices into the full template of the vertices kept at a level of the
    hierarchy."""
    idx = np.arange(template.n_vertices)
    for lvl in template.levels[1 : level + 1]:
        idx = idx[lvl.down.indices]
    return idx
