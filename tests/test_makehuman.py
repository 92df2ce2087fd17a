import numpy as np
from conftest import random_rigid

from nit_addon.makehuman import HelperFollower


def _base_mesh(template, rng):
    """A 19,158-vertex mesh: the template where the map says, helpers floating 1-3 cm off the body."""
    base = np.zeros((19158, 3))
    base[template.base_mesh_vertex_indices] = template.neutral
    helpers = np.setdiff1d(np.arange(19158), template.base_mesh_vertex_indices)
    anchor = rng.integers(template.n_vertices, size=len(helpers))
    base[helpers] = template.neutral[anchor] + rng.normal(scale=0.01, size=(len(helpers), 3))
    return base, helpers


def test_helpers_stay_put_when_the_body_does(template):
    base, _ = _base_mesh(template, np.random.default_rng(0))
    out = HelperFollower(base).apply(template.neutral)
    assert np.abs(out - base).max() < 1e-5


def test_helpers_move_rigidly_with_the_body(template):
    rng = np.random.default_rng(1)
    base, helpers = _base_mesh(template, rng)
    r, t = random_rigid(rng, translate=2.0)
    out = HelperFollower(base).apply(template.neutral @ r + t)
    assert np.abs(out[helpers] - (base[helpers] @ r + t)).max() < 1e-4
