"""Bodies that pass the vertex count but are no bodies, inputs far from the origin or turned over,
broken weights, and the small refusals: each is refused with a message or handled properly, and
no result with NaN ever comes back (issue 16's cases 5-10 and 12)."""

import numpy as np
import pytest
import torch

import nit_addon as nit

S = np.array([-1.0, 1.0, 1.0])


def volume(v) -> float:
    t = nit.load_template()
    f = t.faces[t.components[t.faces[:, 0]] == 0]
    a, b, c = (np.asarray(v, np.float64)[f[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6)


def rot_x(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def test_a_scrambled_vertex_order_is_refused(samples):
    bad = samples["walk"][3][np.random.default_rng(0).permutation(13718)]
    with pytest.raises(nit.TopologyError, match="another order"):
        nit.transfer(bad, samples["rest"]["Bruno"], method="prior")


def test_a_flattened_body_is_refused(samples):
    flat = samples["walk"][3] * np.float32([1, 0, 1])
    with pytest.raises(ValueError, match="is flat"):
        nit.prior_transfer(samples["rest"]["Bruno"], flat)


def test_an_integer_or_complex_array_is_refused(samples):
    with pytest.raises(ValueError, match="floating-point"):
        nit.prior_transfer(np.round(samples["walk"][0]).astype(np.int64), samples["rest"]["Ada"])
    with pytest.raises(ValueError, match="real coordinates"):
        nit.prior_transfer(samples["walk"][0] + 0j, samples["rest"]["Ada"])


def test_a_mirrored_pose_is_read_as_the_body_it_shows(samples):
    """x -> -x (a scale of -1): the result is not inside out; it is the transfer of the proper
    body that the mirrored mesh shows."""
    t = nit.load_template()
    walk, ident = samples["walk"][5], samples["rest"]["Bruno"]
    got = nit.prior_transfer(walk * S, ident)
    assert volume(got) > 0.05
    assert np.abs(got - nit.prior_transfer(t.reflect(walk), ident)).max() < 1e-4
    net = nit.transfer(walk * S, ident, finetune_steps=0, refine=False)
    assert volume(net) > 0.05


def test_a_body_lying_down_is_stood_up_and_laid_back(samples):
    """Turned 90 degrees about X, the source gives the same result turned the same way (placed by
    the pelvis: the floor, unlike the body, does not turn)."""
    walk, ident = samples["walk"][2].astype(np.float64), samples["rest"]["Chloe"]
    r, shift = rot_x(90.0), np.array([0.3, -1.0, 0.2])
    kw = {"finetune_steps": 0, "refine": False, "ground": "pelvis"}
    want = nit.transfer(walk, ident, **kw) @ r.T + shift
    got = nit.transfer(walk @ r.T + shift, ident, **kw)
    assert np.linalg.norm(got - want, axis=1).mean() < 3e-3  # 3 mm; 51 mm before


def test_ten_kilometres_from_the_origin_changes_nothing(samples):
    walk, ident = samples["walk"][4].astype(np.float64), samples["rest"]["Bruno"]
    far = np.array([1e4, -2e3, 5.0])
    for kw in ({"method": "prior"}, {"finetune_steps": 0, "refine": False}, {}):  # {}: default
        near = nit.transfer(walk, ident, **kw)
        away = nit.transfer(walk + far, ident, **kw)
        assert np.isfinite(away).all()
        assert np.abs((away - far) - near).max() < 2e-3  # float32 at 10 km: 1 mm steps


def test_weights_with_nan_are_refused_and_no_result_is_nan(samples, tmp_path):
    model = nit.new_model()
    with torch.no_grad():
        model.out.linear.bias[0] = float("nan")
    path = nit.save_model(model, tmp_path / "nan.safetensors")
    with pytest.raises(nit.WeightsError, match="NaN or infinite weights"):
        nit.load_model(path)
    with pytest.raises(ValueError, match="NaN or infinite coordinates"):
        nit.transfer(samples["walk"][0], samples["rest"]["Ada"], finetune_steps=0, model=model)


def test_a_sequence_given_to_transfer_is_refused(samples):
    with pytest.raises(ValueError, match="transfer_sequence"):
        nit.transfer(samples["walk"][:5], samples["rest"]["Ada"])


@pytest.mark.parametrize("steps", [1.5, "3", True, -1])
def test_fine_tune_steps_must_be_a_whole_number(samples, steps):
    with pytest.raises(ValueError, match="whole number"):
        nit.transfer(samples["walk"][0], samples["rest"]["Ada"], finetune_steps=steps)


def test_a_vertex_merged_onto_its_neighbour_is_named(samples):
    t = nit.load_template()
    bad = samples["rest"]["Ada"].copy()
    i, j = t.faces[100, :2]
    bad[i] = bad[j]
    with pytest.raises(ValueError, match=r"\d+ degenerate triangles"):
        nit.prior_transfer(samples["walk"][0], bad)


def test_small_refusals_say_what_is_wrong(samples, tmp_path):
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x00junk" * 50)
    with pytest.raises(nit.WeightsError, match="not a readable safetensors"):
        nit.model_card(junk)
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(bytes(range(256)) * 3)
    with pytest.raises(ValueError, match="garbage.ply: not a readable PLY"):
        nit.read_mesh(garbage)
    points = tmp_path / "points.obj"
    points.write_text("".join("v {:.6f} {:.6f} {:.6f}\n".format(*p) for p in samples["walk"][0]))
    verts, faces = nit.read_mesh(points)  # a point cache frame: vertices, no faces
    assert verts.shape == (13718, 3) and faces.shape == (0, 3)
    grad = torch.from_numpy(samples["walk"][0].copy()).requires_grad_(True)
    assert np.isfinite(nit.prior_transfer(grad, samples["rest"]["Ada"])).all()
