"""The corrector's fit (``lab.build_corrector``): its parts on known answers, and a whole build on a
small set made from the samples, read back by the refinement's code."""

import json

import numpy as np
import pytest

from nit_addon import AssetError, skinning
from nit_addon.lab import build_corrector as bc
from nit_addon.prior import rotation_from_vector


def test_the_errors_are_each_bones_turn_in_its_own_frame():
    rng = np.random.default_rng(0)
    rs = rotation_from_vector(rng.normal(scale=0.8, size=(5, 104, 3)))
    v = rng.normal(scale=0.03, size=(5, 104, 3))
    rt = rs @ rotation_from_vector(v)
    bones = bc.bone_indices()
    assert np.allclose(bc.local_errors(rs, rt, bones), v[:, bones].reshape(5, -1), atol=1e-9)


def test_the_ridge_finds_a_linear_map_and_its_constant():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(400, 6)) * [1, 2, 3, 4, 5, 6] + 7.0
    a = rng.normal(size=(6, 4))
    y = x @ a + [0.5, -1.0, 2.0, 0.0]
    mean, scale, w = bc.fit(x, y, ridge=1e-12)
    got = np.concatenate([(x - mean) / scale, np.ones((len(x), 1))], 1) @ w
    assert np.abs(got - y).max() < 1e-8
    # a large ridge leaves about the constant: the mean of y
    mean, scale, w = bc.fit(x, y, ridge=1e6)
    assert np.allclose(w[-1], y.mean(0)) and np.abs(w[:-1]).max() < 1e-4


def test_fingers_toes_and_eyes_turn_with_their_nearest_body_bone():
    from nit_addon.fitting import load_rig

    names = list(load_rig().bones)
    bones = bc.bone_indices()
    carrier = bc.carriers(bones)
    for k, b in enumerate(bones):
        assert carrier[b] == k
    corrected = [names[b] for b in bones]
    for finger, body in (("finger3-2.R", "wrist.R"), ("toe1-1.L", "foot.L"), ("eye.L", "head")):
        assert corrected[carrier[names.index(finger)]] == body


def test_a_build_on_a_small_set_is_read_back_for_its_network_only(tmp_path, monkeypatch):
    """Two sample identities at rest and in two walk frames (skinned by the rig), as an ExtAnny
    set: the corrector built on them is read by ``skinning.turn_corrector`` for the shipped
    network and corrects a fit; the same file under another network's digest is not used."""
    from nit_addon import load_model, load_samples
    from nit_addon.placement import to_canonical
    from nit_addon.template import load_template
    from nit_addon.weights import digest

    t = load_template()
    samples = load_samples()
    walk_rest = np.asarray(samples["rest"]["Ada"], dtype=np.float64)
    verts, ident, pose = [], [], []
    for a, name in enumerate(("Bruno", "Chloe")):
        rest = to_canonical(np.asarray(samples["rest"][name], dtype=np.float64))[0]
        verts.append(rest)
        ident.append(a)
        pose.append(0)
        for p, frame in enumerate((6, 18), start=1):
            turns = skinning.bone_turns(np.asarray(samples["walk"][frame], np.float64), walk_rest)
            verts.append(skinning.skinned(rest, turns))
            ident.append(a)
            pose.append(p)
    d = tmp_path / "set"
    d.mkdir()
    np.save(d / "vertices.npy", np.asarray(verts, dtype=np.float32))
    np.save(d / "identity.npy", np.asarray(ident, dtype=np.int32))
    np.save(d / "pose.npy", np.asarray(pose, dtype=np.int32))
    np.save(d / "faces.npy", t.faces)
    (d / "meta.json").write_text(json.dumps({"labelled_identities": 2, "poses": [{}, {}, {}]}))
    out = tmp_path / "turn_corrector.npz"
    summary = bc.build([d], out, ridge=0.5)
    assert summary["bodies"] == 4
    monkeypatch.setattr(skinning, "CORRECTOR_PATH", out)
    skinning._corrector.cache_clear()
    try:
        model = load_model()
        c = skinning.turn_corrector(digest(model))
        assert c is not None and len(c.bones) == len(bc.BONES)
        posed = to_canonical(np.asarray(verts[1], dtype=np.float64))[0]
        rest = np.asarray(verts[0], dtype=np.float64)
        fitted = skinning.bone_turns(posed, rest)
        # four bodies hold almost no range: a fit from the true rest lies outside it and is left
        # as it is (``CORRECTOR_RANGE``); with the range opened the corrector is read and used
        assert skinning.corrected_turns(fitted, rest, c) is fitted
        monkeypatch.setattr(skinning, "CORRECTOR_RANGE", (1e9, 2e9))
        turns = skinning.corrected_turns(fitted, rest, c)
        assert np.isfinite(turns.rotation).all()
        assert not np.allclose(turns.rotation, fitted.rotation)
        np.savez(out, **{**np.load(out), "digest": np.array("0" * 64)})
        skinning._corrector.cache_clear()
        assert skinning.turn_corrector(digest(model)) is None
        # one built for another list of bones is named, not used
        np.savez(out, **{**np.load(out), "weights": np.load(out)["weights"][:, :-3]})
        skinning._corrector.cache_clear()
        with pytest.raises(AssetError, match="turn_corrector.npz does not fit this rig"):
            skinning.turn_corrector(digest(model))
    finally:
        skinning._corrector.cache_clear()
