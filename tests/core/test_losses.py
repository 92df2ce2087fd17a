import numpy as np
import torch
from core_kit import random_rigid

from nit_addon.losses import FinetuneWeights, Losses, LossWeights, rigidity_pairs


def _level1(template, batch=2, seed=0):
    rng = np.random.default_rng(seed)
    v = template.levels[1].vertices.astype(np.float64)
    return torch.from_numpy(
        np.stack([v * (1 + 0.05 * k) + rng.normal(scale=0.002, size=v.shape) for k in range(batch)])
    )


def test_identity_losses_ignore_rigid_motion_and_see_shape(template):
    losses = Losses(template)
    x = _level1(template)
    r, t = random_rigid(np.random.default_rng(1), translate=2.0)
    moved = x @ torch.from_numpy(r) + torch.from_numpy(t)
    assert losses.lap(moved, x).max() < 1e-14
    assert losses.rig(moved, x).max() < 1e-14
    fatter = x * torch.tensor([1.2, 1.2, 1.0], dtype=x.dtype)
    assert (losses.lap(fatter, x) > 1e-8).all() and (losses.rig(fatter, x) > 1e-5).all()


def test_reconstruction_and_latent_losses(template):
    losses = Losses(template)
    x = _level1(template)
    assert torch.allclose(losses.rec(x, x), torch.zeros(2, dtype=x.dtype))
    shifted = x + torch.tensor([0.0, 0.0, 0.01], dtype=x.dtype)
    assert torch.allclose(losses.rec(shifted, x), torch.full((2,), 1e-4, dtype=x.dtype))
    za, zb = torch.randn(2, 8), torch.randn(2, 8)
    assert torch.allclose(losses.lat(za, zb), ((za - zb) ** 2).sum(-1))


def test_labelled_samples_use_l_sup_and_the_others_l_weaksup(template):
    losses = Losses(template)
    x = _level1(template)
    pred = x + 0.003 * torch.randn_like(x)
    za, zb = torch.randn(2, 8, dtype=x.dtype), torch.randn(2, 8, dtype=x.dtype)
    w = LossWeights(lat_normalised=False)
    terms = losses.training(w, pred, x, za, zb, truth=x, labelled=torch.tensor([True, False]))
    lat = losses.lat(za, zb)
    sup = w.lat * lat[0] + w.rec * losses.rec(pred, x)[0]
    weak = w.lat * lat[1] + w.lap * losses.lap(pred, x)[1] + w.rig * losses.rig(pred, x)[1]
    assert torch.allclose(terms["total"], (sup + weak) / 2)


def test_rigidity_pairs_stay_inside_parts(template):
    parts = template.levels[1].parts
    i, j = rigidity_pairs(parts, pairs_per_part=50)
    assert (parts[i] == parts[j]).all() and (i != j).all()
    assert len(np.unique(parts[i])) == len(np.unique(parts))


def test_finetune_loss_is_zero_at_the_identity_itself(template):
    losses = Losses(template)
    x = _level1(template, batch=1)
    assert losses.finetune(FinetuneWeights(), x, x, x) < 1e-20
