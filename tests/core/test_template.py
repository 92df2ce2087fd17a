import numpy as np

from nit_addon.template import N_BASE_MESH_VERTICES, N_FACES, N_VERTICES


def test_full_resolution_template_is_anny_default_topology(template):
    assert template.neutral.shape == (N_VERTICES, 3) and template.neutral.dtype == np.float32
    assert template.faces.shape == (N_FACES, 3)
    assert template.faces.min() == 0 and template.faces.max() == N_VERTICES - 1
    assert template.meta["units"] == "metres"
    # Z up, facing -Y: the head is the highest point, the nose is in front (-Y) of the back of the
    # head
    is_head = template.part_labels == template.part_names.index("head")
    head = template.neutral[is_head]
    assert is_head[template.neutral[:, 2].argmax()]
    assert head[:, 1].min() < -0.05 + head[:, 1].mean()
    assert 1.5 < np.ptp(template.neutral[:, 2]) < 1.9


def test_four_connected_pieces(template):
    assert np.bincount(template.components).tolist() == [13348, 226, 72, 72]


def test_hierarchy_levels_and_sampling_matrices(template):
    sizes = [len(lvl.vertices) for lvl in template.levels]
    assert sizes == [13718, 2297, 575, 144, 36]
    for fine, coarse in zip(template.levels[:-1], template.levels[1:], strict=True):
        assert coarse.down.shape == (len(coarse.vertices), len(fine.vertices))
        assert coarse.up.shape == (len(fine.vertices), len(coarse.vertices))
        assert np.allclose(coarse.down @ fine.vertices, coarse.vertices)
        assert np.allclose(np.asarray(coarse.up.sum(axis=1)).ravel(), 1, atol=1e-5)
        # up-sampling reproduces the kept vertices exactly and the rest closely
        assert np.allclose(coarse.down @ (coarse.up @ coarse.vertices), coarse.vertices, atol=1e-6)
        assert coarse.faces.max() < len(coarse.vertices)
    err = np.linalg.norm(
        template.levels[1].up @ template.levels[1].vertices - template.neutral, axis=1
    )
    assert err.mean() < 0.002


def test_spirals_start_at_their_vertex_and_stay_in_range(template):
    for lvl in template.levels:
        n, s = lvl.spirals.shape
        assert n == len(lvl.vertices) and s == template.meta["spiral_length"]
        assert (lvl.spirals[:, 0] == np.arange(n)).all()
        assert lvl.spirals.min() >= 0 and lvl.spirals.max() < n


def test_body_parts_cover_the_body(template):
    counts = np.bincount(template.part_labels, minlength=len(template.part_names))
    assert len(template.part_names) >= 14
    assert counts.min() >= 150  # big enough to sample rigidity pairs from
    assert {"head", "hand.L", "foot.R", "thigh.L", "forearm.R"} <= set(template.part_names)
    left = template.neutral[template.part_labels == template.part_names.index("hand.L")]
    assert left[:, 0].mean() > 0.3  # +X is the body's left


def test_makehuman_base_mesh_map(template):
    idx = template.base_mesh_vertex_indices
    assert idx.shape == (N_VERTICES,)
    assert len(np.unique(idx)) == N_VERTICES and idx.max() < N_BASE_MESH_VERTICES


def test_mirror_map_is_the_left_right_symmetry(template):
    m = template.mirror
    assert np.array_equal(m[m], np.arange(N_VERTICES))  # an involution
    faces = {tuple(f) for f in np.sort(template.faces, axis=1).tolist()}
    assert all(tuple(f) in faces for f in np.sort(m[template.faces], axis=1).tolist())
    # symmetric to 0.5 mm
    assert np.abs(template.reflect(template.neutral) - template.neutral).max() < 5e-4
    names = template.part_names
    left, right = names.index("hand.L"), names.index("hand.R")
    assert (template.part_labels[m][template.part_labels == left] == right).all()
    assert (template.neutral[template.part_labels == left][:, 0] > 0).all()  # +X is the body's left
    assert np.array_equal(template.reflect(template.reflect(template.neutral)), template.neutral)
