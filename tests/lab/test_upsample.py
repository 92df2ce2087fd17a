import numpy as np

from nit_addon.geometry import mean_vertex_error_mm
from nit_addon.lab.upsample import LaplacianUpsampler
from nit_addon.samples import load_samples


def test_laplacian_upsampling_rebuilds_a_body_from_its_level1_vertices():
    """The walk's frame from its own 2,297 level-1 vertices and the walker's rest-pose Laplacian
    coordinates: the kept vertices exactly, the whole body within a few millimetres, and better than
    barycentric up-sampling alone."""
    s = load_samples()
    up = LaplacianUpsampler()
    truth = s["walk"][9].astype(np.float64)
    out = up(truth[up.kept], s["rest"][s["meta"]["walker"]])
    assert np.abs(out[up.kept] - truth[up.kept]).max() < 1e-6
    err, bary = (
        mean_vertex_error_mm(out, truth),
        mean_vertex_error_mm(up.up @ truth[up.kept], truth),
    )
    assert err < 3.0 and err < bary, (err, bary)
