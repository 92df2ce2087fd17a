import numpy as np
from core_kit import random_rigid

from nit_addon.makehuman import HelperFollower


def _base_mesh(template, rng):
    """A 19,158-vertex mesh: the template where the map says, helpers floating 1-3 cm off the
    body."""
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


def test_numpy_frames_and_neighbours_match_the_torch_and_scipy_ones(template):
    """The follower runs without torch and scipy (Blender before its dependencies are installed):
    its frames are geometry.local_frames', its neighbours cKDTree's."""
    import torch
    from scipy.spatial import cKDTree

    from nit_addon.geometry import local_frames, reference_neighbors
    from nit_addon.makehuman import _nearest
    from nit_addon.surface import lowest_neighbour, vertex_frames

    rng = np.random.default_rng(4)
    base, helpers = _base_mesh(template, rng)
    follower = HelperFollower(base)
    ref = follower.follower.ref
    assert np.array_equal(ref, reference_neighbors(template.faces, template.n_vertices))
    verts = template.neutral.astype(np.float64) + rng.normal(
        scale=0.003, size=template.neutral.shape
    )
    want = local_frames(
        torch.from_numpy(verts)[None],
        torch.as_tensor(template.faces),
        torch.as_tensor(lowest_neighbour(template.faces, template.n_vertices)),
    )[0].numpy()
    assert np.abs(vertex_frames(verts, template.faces, ref) - want).max() < 1e-9
    d, i = _nearest(template.neutral.astype(np.float64), base[helpers], 4)
    d_ref, i_ref = cKDTree(template.neutral).query(base[helpers], k=4)
    assert np.array_equal(i, i_ref) and np.abs(d - d_ref).max() < 1e-9
