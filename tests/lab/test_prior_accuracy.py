"""The prior on generated bodies with their ground truth (anny)."""

import numpy as np

from nit_addon.geometry import mean_vertex_error_mm
from nit_addon.prior import RotationPrior


def test_prior_transfers_identity_far_better_than_copying_the_source(tiny_dataset):
    ds = tiny_dataset
    test_id, poses = ds.meta["test_identities"][0], list(range(1, 5))
    other = [i for i in range(4) if i != test_id][0]
    ident = np.asarray(ds.vertices[ds.find(test_id, 0)])
    prior = RotationPrior(ident)
    for p in poses:
        src, gt = (
            np.asarray(ds.vertices[ds.find(other, p)]),
            np.asarray(ds.vertices[ds.find(test_id, p)]),
        )
        copy_err = mean_vertex_error_mm(src, gt)
        prior_err = mean_vertex_error_mm(prior.pose_like(src), gt)
        assert prior_err < 0.6 * copy_err, (p, prior_err, copy_err)
        assert prior_err < 40
