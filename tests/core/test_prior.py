import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from core_kit import random_rigid

from nit_addon import prior_transfer
from nit_addon.banded import BandedCholesky
from nit_addon.geometry import mean_vertex_error_mm
from nit_addon.prior import RotationPrior, deformation_transfer, polar_rotation


def test_polar_rotation_matches_the_svd_polar_factor():
    rng = np.random.default_rng(0)
    f = rng.normal(size=(500, 3, 3)) + 2 * np.eye(3)
    f[::7, :, 0] *= -1  # some reflections: the determinant fix must still give rotations
    r = polar_rotation(f)
    assert np.allclose(r @ np.swapaxes(r, -1, -2), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(r), 1.0, atol=1e-9)
    u, _, vt = np.linalg.svd(f)
    proper = np.linalg.det(f) > 0
    assert np.allclose(r[proper], (u @ vt)[proper], atol=1e-9)  # the polar factor itself
    fix = np.ones((500, 3))
    fix[:, 2] = np.sign(np.linalg.det(u @ vt))
    # nearest rotation
    assert np.allclose(r[~proper], (u * fix[:, None, :] @ vt)[~proper], atol=1e-9)


def test_numpy_band_cholesky_solves_like_scipy(samples):
    """The solver Blender gets without scipy: the same prior as scipy's sparse LU, to 1e-8 m."""
    ident, src = samples["rest"]["Bruno"], samples["walk"][3]
    with_scipy = RotationPrior(ident, backend="scipy").pose_like(src)
    numpy_only = RotationPrior(ident, backend="numpy")
    assert numpy_only.solver.backend == "numpy"
    assert np.abs(numpy_only.pose_like(src) - with_scipy).max() < 1e-8


def test_band_cholesky_on_a_random_spd_matrix():
    rng = np.random.default_rng(2)
    n = 300
    i, j = rng.integers(n, size=(2, 900))
    w = rng.uniform(0.1, 1.0, 900)
    a = np.zeros((n, n))
    np.add.at(a, (i, j), -w)
    a = a + a.T
    a -= np.diag(a.sum(1)) - np.eye(n) * 0.01  # a weighted graph Laplacian plus a little: SPD
    r, c = np.nonzero(a)
    solver = BandedCholesky(n, r, c, a[r, c], block=16)
    b = rng.normal(size=(n, 3))
    assert np.abs(a @ solver.solve(b) - b).max() < 1e-8


def test_prior_needs_neither_torch_nor_scipy(tmp_path, template):
    """What Blender offers before its dependencies are installed: a fresh interpreter where
    importing torch or scipy fails (and the offline tools' anny, matplotlib and tqdm, and bpy)
    still runs prior_transfer, and gets the same bodies."""
    from nit_addon.samples import load_samples

    s = load_samples()
    out = tmp_path / "out.npy"
    script = f"""
import sys
for name in ("torch", "scipy", "anny", "matplotlib", "tqdm", "bpy"):
    sys.modules[name] = None
sys.path.insert(0, {str(Path(__file__).resolve().parents[2])!r})
import numpy as np
import nit_addon
from nit_addon.prior import _has_scipy
s = nit_addon.load_samples()
np.save({str(out)!r}, nit_addon.prior_transfer(s["walk"][5], s["rest"]["Bruno"]))
assert "torch" not in {{k for k, v in sys.modules.items() if v is not None}}
print("OK scipy", _has_scipy())
"""
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    # the numpy solver ran
    assert r.returncode == 0 and "OK scipy False" in r.stdout, r.stdout + r.stderr
    assert np.abs(np.load(out) - prior_transfer(s["walk"][5], s["rest"]["Bruno"])).max() < 1e-6


def test_the_identity_itself_as_pose_source_comes_back(template):
    body = template.neutral * np.array([1.1, 1.05, 0.95], dtype=np.float32)  # not the neutral shape
    out = prior_transfer(body, body)
    assert np.abs(out - body).max() < 1e-3  # within 1 mm everywhere


def test_posed_identity_as_its_own_source_comes_back(samples):
    posed = np.asarray(samples["walk"][3])
    assert np.abs(prior_transfer(posed, posed) - posed).max() < 1e-3


def test_rigidly_moved_source_gives_a_rigidly_moved_result(samples):
    src, ident = (
        np.asarray(x, dtype=np.float64) for x in (samples["walk"][2], samples["rest"]["Bruno"])
    )
    r, t = random_rigid(np.random.default_rng(3), translate=4.0)
    prior = RotationPrior(ident)
    base = prior.pose_like(src)
    moved = prior.pose_like(src @ r + t)
    assert np.abs(moved - (base @ r + t)).max() < 1e-5


def test_oracle_deformation_transfer_onto_the_source_itself_is_exact(samples):
    rest, posed = np.asarray(samples["rest"]["Ada"]), np.asarray(samples["walk"][4])
    assert mean_vertex_error_mm(deformation_transfer(rest, posed, rest), posed) < 0.01


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros((0, 3)), "empty"),
        (np.zeros((100, 3)), "100 vertices"),
        (np.zeros((13718, 2)), "shape"),
        ("nan", "NaN"),
        ("cm", "centimetres"),
    ],
)
def test_bad_input_is_named(template, bad, message):
    if isinstance(bad, str):
        bad = template.neutral.copy() * (100.0 if bad == "cm" else 1.0)
        if message == "NaN":
            bad[17, 1] = np.nan
    with pytest.raises(ValueError, match=message):
        prior_transfer(bad, template.neutral)
    with pytest.raises(ValueError, match=message):
        prior_transfer(template.neutral, bad)


def test_deformation_transfer_of_no_deformation_returns_the_identity(samples):
    """The source unchanged (its reference is itself): the identity comes back as it is."""
    src, ident = (
        np.asarray(x, dtype=np.float64) for x in (samples["walk"][2], samples["rest"]["Bruno"])
    )
    out = RotationPrior(ident).deformation_transfer(src, src)
    assert mean_vertex_error_mm(out, ident) < 0.01
