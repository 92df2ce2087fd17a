import numpy as np
import torch
from core_kit import random_rigid

from nit_addon.geometry import (
    LocalLaplacian,
    mean_vertex_error_mm,
    per_vertex_error_mm,
    pmd,
    procrustes_align,
    uniform_laplacian,
)


def test_uniform_laplacian_annihilates_constants_and_centres_rings(template):
    lap = uniform_laplacian(template.faces, template.n_vertices)
    assert np.allclose(lap @ np.ones(template.n_vertices), 0)
    assert np.allclose(lap.diagonal(), 1)


def test_local_laplacian_is_invariant_to_rigid_motion(template):
    rng = np.random.default_rng(0)
    ll = LocalLaplacian(template.faces, template.n_vertices)
    v = template.neutral.astype(np.float64)
    moved = []
    for _ in range(3):
        r, t = random_rigid(rng, translate=5.0)
        moved.append(v @ r + t)
    d = ll(torch.from_numpy(np.stack([v, *moved]))).numpy()
    scale = np.abs(d[0]).max()
    for k in range(1, 4):
        assert np.abs(d[k] - d[0]).max() < 1e-9 * max(scale, 1.0)


def test_local_laplacian_changes_with_the_shape(template):
    ll = LocalLaplacian(template.faces, template.n_vertices)
    v = torch.from_numpy(template.neutral.astype(np.float64))[None]
    stretched = v * torch.tensor([1.3, 1.0, 1.0], dtype=torch.float64)
    assert (ll(stretched) - ll(v)).abs().max() > 1e-4


def test_procrustes_undoes_a_rigid_motion(template):
    rng = np.random.default_rng(1)
    r, t = random_rigid(rng)
    v = template.neutral.astype(np.float64)
    assert np.abs(procrustes_align(v @ r + t, v) - v).max() < 1e-9
    assert mean_vertex_error_mm(v @ r + t, v) < 1e-6


def test_error_metric_is_in_millimetres(template):
    v = template.neutral.astype(np.float64)
    shifted = v.copy()
    shifted[:, 2] *= 1.01  # 1% taller, not a rigid motion
    err = per_vertex_error_mm(shifted, v)
    assert err.shape == (template.n_vertices,)
    assert 1.0 < err.mean() < 10.0  # about 1% of a metre-scale body: a few mm


def test_batched_metric_matches_single(template):
    rng = np.random.default_rng(2)
    v = template.neutral.astype(np.float64)
    noisy = v + rng.normal(scale=0.003, size=(2, *v.shape))
    batched = mean_vertex_error_mm(noisy, np.stack([v, v]))
    assert np.allclose(batched, [mean_vertex_error_mm(n, v) for n in noisy])


def test_pmd_ignores_translation_but_not_deformation(template):
    v = template.neutral.astype(np.float64)
    assert pmd(v + [0.3, -2.0, 1.0], v) < 1e-20
    bent = v.copy()
    bent[:, 0] += 0.01
    bent[v[:, 2] > 0, 0] += 0.01
    assert pmd(bent, v) > 1e-6
