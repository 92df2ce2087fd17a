"""Measurements on datasets and, later, on transfers (section 4 of the paper)."""

from __future__ import annotations

import numpy as np
import torch

from .dataset import Dataset
from .geometry import LocalLaplacian


def delta_loc_variation(ds: Dataset, batch: int = 32) -> dict[str, float]:
    """How much Δ_loc varies across the poses of one identity versus across identities in one pose,
    on the labelled part: RMS per-vertex deviation from the per-identity (resp. per-pose) mean, mm.
    Identity should dominate for l_lap to measure identity (section 3.2, Fig. 2a)."""
    lab = np.flatnonzero(ds.pose >= 0)
    ll = LocalLaplacian(ds.faces, ds.vertices.shape[1])
    d = np.empty((len(lab), ds.vertices.shape[1], 3), dtype=np.float64)
    for s in range(0, len(lab), batch):
        idx = lab[s : s + batch]
        d[s : s + len(idx)] = ll(torch.from_numpy(np.asarray(ds.vertices[idx], dtype=np.float64))).numpy()
    ids, poses = ds.identity[lab], ds.pose[lab]

    def spread(groups: np.ndarray) -> float:
        dev = [d[groups == g] - d[groups == g].mean(axis=0) for g in np.unique(groups)]
        return float(np.sqrt(np.mean([np.mean(np.sum(x**2, axis=-1)) for x in dev])) * 1000)

    across_poses, across_ids = spread(ids), spread(poses)
    return {"across_poses_of_one_identity_mm": across_poses, "across_identities_in_one_pose_mm": across_ids,
            "ratio_identity_over_pose": across_ids / across_poses}  # fmt: skip
