"""The losses of section 3.2 (eq. 3-7) and the fine-tuning loss of section 3.3 (eq. 8), on level-1
meshes (the paper's 2,297-vertex working resolution). All take (B, V_1, 3) tensors in metres and
return a (B,) loss per sample, so that labelled and identity-only triplets mix in one batch."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from .geometry import LocalLaplacian
from .template import Template, load_template


@dataclass(frozen=True)
class LossWeights:
    """Section 3.4: α_rec 10, α_lap 1000, α_rig 1, α_lat 1000 for training (eq. 3)."""

    rec: float = 10.0
    lap: float = 1000.0
    rig: float = 1.0
    lat: float = 1000.0
    # Not in the paper, off by default: divide l_lat by the batch's (detached) spread of codes, so
    # that shrinking every code to one point does not lower it. With the raw term at α_lat = 1000
    # the codes collapsed within 2 epochs here (l_lat 2e-4 -> 2e-6) and the reconstruction stalled
    # (-7% in 20 epochs); see the README for the A/B that set the shipped run's α_lat.
    lat_normalised: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class FinetuneWeights:
    """Section 3.4: α_lap 10, α_rig 1, α_reg 0.1 for the test-time fine-tuning (eq. 8)."""

    lap: float = 10.0
    rig: float = 1.0
    reg: float = 0.1


def rigidity_pairs(
    parts: np.ndarray, pairs_per_part: int = 256, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Fixed random vertex pairs inside each body part: (i, j) index arrays. Sampled rather than all
    pairs, since the head alone has thousands of vertices at full resolution (ANNY.md)."""
    rng = np.random.default_rng(seed)
    ii, jj = [], []
    for p in np.unique(parts):
        idx = np.flatnonzero(parts == p)
        n = min(pairs_per_part, len(idx) * (len(idx) - 1) // 2)
        a, b = rng.integers(len(idx), size=(2, 4 * n))
        keep = a != b
        ii.append(idx[a[keep][:n]])
        jj.append(idx[b[keep][:n]])
    return np.concatenate(ii), np.concatenate(jj)


class Losses:
    """The identity losses on one level of the template (level 1 by default)."""

    def __init__(self, template: Template | None = None, level: int = 1):
        t = template or load_template()
        lvl = t.levels[level]
        self.local_laplacian = LocalLaplacian(lvl.faces, len(lvl.vertices))
        i, j = rigidity_pairs(lvl.parts)
        self.pair_i, self.pair_j = torch.from_numpy(i), torch.from_numpy(j)

    def to(self, device) -> Losses:
        """Its tensors on ``device`` (in place); returns self."""
        self.local_laplacian.to(device)
        self.pair_i, self.pair_j = self.pair_i.to(device), self.pair_j.to(device)
        return self

    def rec(self, pred: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
        """Eq. 5: squared L2 distance to the ground truth, averaged over vertices."""
        return ((pred - truth) ** 2).sum(-1).mean(-1)

    def lap(self, pred: torch.Tensor, identity: torch.Tensor) -> torch.Tensor:
        """Eq. 6: squared difference of local Laplacian coordinates, averaged over vertices."""
        return ((self.local_laplacian(pred) - self.local_laplacian(identity)) ** 2).sum(-1).mean(-1)

    def rig(self, pred: torch.Tensor, identity: torch.Tensor) -> torch.Tensor:
        """Eq. 7: squared change of the distances between vertex pairs of the same body part,
        averaged over the sampled pairs."""

        def dist(x):
            return torch.linalg.vector_norm(x[:, self.pair_i] - x[:, self.pair_j], dim=-1)

        return ((dist(pred) - dist(identity)) ** 2).mean(-1)

    @staticmethod
    def lat(z_a: torch.Tensor, z_b: torch.Tensor) -> torch.Tensor:
        """Eq. 4: squared distance between the codes of two meshes of the same identity."""
        return ((z_a - z_b) ** 2).sum(-1)

    def training(
        self, w: LossWeights, pred, identity, z_identity, z_same, truth=None, labelled=None
    ) -> dict:
        """Eq. 3 per sample: l_sup = α_lat l_lat + α_rec l_rec where labelled, else
        l_weaksup = α_lat l_lat + α_lap l_lap + α_rig l_rig. Returns the batch mean ("total") and
        each term's mean over the samples it applies to."""
        lat = self.lat(z_identity, z_same)
        if w.lat_normalised:
            codes = torch.cat([z_identity, z_same])
            lat = lat / ((codes - codes.mean(0)) ** 2).sum(-1).mean().detach().clamp_min(1e-12)
        lap, rig = self.lap(pred, identity), self.rig(pred, identity)
        if labelled is None or truth is None:
            labelled = torch.zeros(len(pred), dtype=torch.bool)
            rec = torch.zeros(len(pred))
        else:
            rec = self.rec(pred, truth)
        sup = w.lat * lat + w.rec * rec
        weak = w.lat * lat + w.lap * lap + w.rig * rig
        total = torch.where(labelled, sup, weak).mean()
        terms = {"total": total, "lat": lat.mean()}
        for name, v, mask in (
            ("rec", rec, labelled),
            ("lap", lap, ~labelled),
            ("rig", rig, ~labelled),
        ):
            terms[name] = v[mask].mean() if mask.any() else torch.zeros(())
        return terms

    def finetune(self, w: FinetuneWeights, pred, identity, initial) -> torch.Tensor:
        """Eq. 8: α_lap l_lap + α_rig l_rig to the identity, α_reg l_reg (L2) to the initial
        result."""
        reg = ((pred - initial) ** 2).sum(-1).mean(-1)
        return (
            w.lap * self.lap(pred, identity) + w.rig * self.rig(pred, identity) + w.reg * reg
        ).mean()
