import numpy as np
import pytest
import torch
from core_kit import posed_bruno

from nit_addon import (
    AssetError,
    WeightsError,
    load_model,
    model_card,
    morph,
    new_model,
    save_model,
    transfer,
    transfer_sequence,
)
from nit_addon.lab.train import _checksum
from nit_addon.model import ModelConfig


def _pair(s):
    """A pose source (Ada walking) and another identity at rest (Bruno)."""
    return np.asarray(s["walk"][2]), np.asarray(s["rest"]["Bruno"])


def test_weights_round_trip_with_their_card(shipped_model):
    model, path = shipped_model
    again = load_model(path)
    assert _checksum(again) == _checksum(model)
    assert model_card(path) == {"note": "test"}


def test_missing_corrupt_and_foreign_weights_are_named(tmp_path, shipped_model):
    with pytest.raises(WeightsError, match="no weights file"):
        load_model(tmp_path / "absent.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x00\x01 definitely not safetensors" * 10)
    with pytest.raises(WeightsError, match="not a readable safetensors"):
        load_model(junk)
    from safetensors.torch import save_file

    save_file({"x": torch.zeros(3)}, str(tmp_path / "other.safetensors"))
    with pytest.raises(WeightsError, match="not NIT weights"):
        load_model(tmp_path / "other.safetensors")
    wider = save_model(
        new_model(ModelConfig(channels=(8, 16, 32, 32))), tmp_path / "wider.safetensors"
    )
    data = bytearray(wider.read_bytes())
    data[data.find(b"[8, 16, 32, 32]") : data.find(b"[8, 16, 32, 32]") + 15] = b"[9, 16, 32, 32]"
    (tmp_path / "mismatch.safetensors").write_bytes(bytes(data))
    with pytest.raises(WeightsError, match="does not match"):
        load_model(tmp_path / "mismatch.safetensors")


@pytest.fixture
def shipped_asset(tmp_path, monkeypatch):
    """A copy of one of the rig route's shipped assets that a test may damage, read in place of the
    shipped one (its cache emptied before and after)."""
    from nit_addon import api, refine, skinning
    from nit_addon.caches import LRUCache

    caches = (skinning._tables, skinning._frames_arrays, skinning._body_space, skinning._corrector)

    def use(attribute: str):
        copy = tmp_path / getattr(skinning, attribute).name
        copy.write_bytes(getattr(skinning, attribute).read_bytes())
        monkeypatch.setattr(skinning, attribute, copy)
        # and no identity's rig work kept from an earlier test: the damaged asset is read
        monkeypatch.setattr(refine, "_ANNY_RESTS", LRUCache(4))
        monkeypatch.setattr(api, "_DERIVED", LRUCache(4))
        for c in caches:
            c.cache_clear()
        return copy

    yield use
    monkeypatch.undo()
    for c in caches:
        c.cache_clear()


@pytest.mark.parametrize(
    "attribute, damage, message",
    [
        ("BODY_SPACE_PATH", "flip", "body_space.npz is damaged"),
        ("HEADS_PATH", "truncate", "head_regressor.npz is damaged"),
        ("FRAMES_PATH", "remove", "rest_frames.npz is missing"),
        ("CORRECTOR_PATH", "truncate", "turn_corrector.npz is damaged"),
    ],
)
def test_a_damaged_asset_is_named_and_the_inputs_are_kept(
    samples, shipped_model, shipped_asset, attribute, damage, message
):
    model, _ = shipped_model
    src, ident = _pair(samples)
    src_before, ident_before = src.copy(), ident.copy()
    path = shipped_asset(attribute)
    data = bytearray(path.read_bytes())
    if damage == "flip":  # inside a stored array: its checksum no longer holds
        data[len(data) // 2 : len(data) // 2 + 64] = bytes(64)
        path.write_bytes(bytes(data))
    elif damage == "truncate":
        path.write_bytes(bytes(data[: len(data) // 3]))
    else:
        path.unlink()
    with pytest.raises(AssetError, match=message) as e:
        transfer(src, ident, model=model)
    assert "reinstall NIT, or rebuild it with `python -m nit_addon.lab.build_" in str(e.value)
    assert np.array_equal(src, src_before) and np.array_equal(ident, ident_before)


def test_an_asset_of_another_version_is_named(tmp_path):
    from nit_addon.template import read_asset

    np.savez(tmp_path / "body_space.npz", mean=np.zeros((3, 3)))
    with pytest.raises(AssetError, match="lacks basis.*--body-space-only"):
        read_asset(tmp_path / "body_space.npz")["basis"]
    (tmp_path / "pickled.npz").write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(AssetError, match="pickled.npz is damaged.*reinstall NIT$"):
        read_asset(tmp_path / "pickled.npz")
    # damage inside a compressed array that zlib, not the checksum, finds
    np.savez_compressed(tmp_path / "rig.npz", a=np.arange(20000.0))
    data = bytearray((tmp_path / "rig.npz").read_bytes())
    data[60:76] = b"\xff" * 16
    (tmp_path / "rig.npz").write_bytes(bytes(data))
    with pytest.raises(AssetError, match="rig.npz is damaged.*Error -3"):
        read_asset(tmp_path / "rig.npz")


@pytest.mark.parametrize("refine", [False, True])
def test_transfer_shape_feed_forward_and_refined(samples, shipped_model, refine):
    model, _ = shipped_model
    src, ident = _pair(samples)
    out = transfer(src, ident, finetune_steps=0, model=model, refine=refine)
    assert out.shape == (13718, 3) and out.dtype == np.float32 and np.isfinite(out).all()


def test_fine_tuning_is_private_and_deterministic(samples, shipped_model):
    model, _ = shipped_model
    src, ident = _pair(samples)
    before = _checksum(model)
    a = transfer(src, ident, finetune_steps=5, model=model)
    b = transfer(src, ident, finetune_steps=5, model=model)
    assert _checksum(model) == before  # the loaded model is never changed
    assert np.array_equal(a, b)
    assert not np.array_equal(a, transfer(src, ident, finetune_steps=0, model=model))


@pytest.mark.parametrize("refine", [False, True])
def test_result_follows_a_moved_and_turned_source(samples, shipped_model, refine):
    model, _ = shipped_model
    src, ident = _pair(samples)
    base = transfer(src, ident, finetune_steps=0, model=model, refine=refine).astype(np.float64)
    c, s = np.cos(1.1), np.sin(1.1)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    shift = np.array([2.0, -3.0, 0.4])
    moved = transfer(src @ rz.T + shift, ident, finetune_steps=0, model=model, refine=refine)
    assert np.abs(moved - (base @ rz.T + shift)).max() < 1e-3


@pytest.mark.parametrize("refine", [False, True])
def test_an_identity_moved_and_turned_in_the_scene_gives_the_same_result(
    samples, shipped_model, refine
):
    """Only the identity's body counts, not where it stands or faces (read from its scene frame,
    an identity turned 30 degrees counted as posed: its results were 5.9 mm from the others)."""
    model, _ = shipped_model
    src, ident = _pair(samples)
    base = transfer(src, ident, finetune_steps=0, model=model, refine=refine)
    c, s = np.cos(0.5), np.sin(0.5)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    turned = transfer(
        src, ident @ rz.T + [1.0, 2.0, 0.0], finetune_steps=0, model=model, refine=refine
    )
    assert np.abs(turned - base).max() < 1e-5


def test_a_posed_identity_is_transferred_from_its_rest(samples, shipped_model):
    """A posed identity is taken back to its rest before the network reads it
    (``refine.unposed_identity``): its results are those of that rest body."""
    from nit_addon.placement import to_canonical
    from nit_addon.refine import unposed_identity

    model, _ = shipped_model
    src, _ = _pair(samples)
    posed = posed_bruno(samples).astype(np.float32)
    rest = unposed_identity(model, to_canonical(posed.astype(np.float64))[0])
    for refine in (False, True):
        got = transfer(src, posed, finetune_steps=0, model=model, refine=refine)
        want = transfer(src, rest, finetune_steps=0, model=model, refine=refine)
        assert np.abs(got - want).max() < 1e-5, refine
    chloe = samples["rest"]["Chloe"]  # and the morph between two identities
    got = morph(src, posed, chloe, [0.0, 0.5], model=model)
    assert np.abs(got - morph(src, rest, chloe, [0.0, 0.5], model=model)).max() < 1e-5


def test_refinement_is_the_consensus_of_its_answers(samples, shipped_model):
    """By hand: the direct answer, the mirrored one, and deformation transfer from the reverse
    answers (the source's body in the identity's pose: at rest, read with the neutral body as the
    pose source) to the source, the last weighted by the rest gate; those with the rig route
    (the identity skinned with the bone turns read from the source and that reverse answer
    settled into the space of bodies and corrected by the shipped corrector, as given and from both
    bodies at anny's rest), by RIG_WEIGHT; then stood rigidly on the route from anny's rest (the
    turns as fitted) and moved halfway to where ``placement.Stance`` stands it, turned from the
    source's build (``skinning.build`` of the settled reading)."""
    from nit_addon import skinning
    from nit_addon.geometry import mean_vertex_error_mm, procrustes_align
    from nit_addon.placement import Stance, to_canonical
    from nit_addon.prior import RotationPrior, deformation_transfer
    from nit_addon.refine import GATE_POWER, GATE_REST_MM, RIG_REST_SHARE, RIG_WEIGHT, at_rest
    from nit_addon.template import load_template
    from nit_addon.tensors import to_numpy, to_tensor
    from nit_addon.weights import digest

    model, _ = shipped_model
    t = load_template()
    src, ident = _pair(samples)
    src, back, pelvis = to_canonical(src.astype(np.float64))  # mirror images are taken facing -Y
    ident = to_canonical(ident.astype(np.float64))[0]

    def ff(p, i):
        return transfer(p, i, finetune_steps=0, model=model, refine=False, ground="pelvis").astype(
            np.float64
        )

    def reverse(p, i):
        """The network alone on a posed identity as given (transfer() would take it to its
        rest first), on the prior's M_init."""
        x = to_tensor(np.stack([p, i, RotationPrior(i).pose_like(p)]), "cpu")
        with torch.no_grad():
            return to_numpy(model(x[:1], x[1:2], base=x[2:])[0]).astype(np.float64)

    direct, mirrored = ff(src, ident), t.reflect(ff(t.reflect(src), t.reflect(ident)))
    assert at_rest(ident)
    rest = to_canonical(t.neutral.astype(np.float64))[0]
    reading = 0.5 * (reverse(rest, src) + t.reflect(reverse(t.reflect(rest), t.reflect(src))))
    # half the source's own surface taken back to rest through the turns fitted from the reading
    turns = skinning.bone_turns(src, reading)
    own = skinning.unposed(src, turns, skinning.joints(reading, robust=True))
    src_in_ident = 0.5 * (own + reading)
    answer, cycle = 0.5 * (direct + mirrored), deformation_transfer(src_in_ident, src, ident)
    # the cycle's share
    w = 0.5 * min(1.0, (GATE_REST_MM / mean_vertex_error_mm(cycle, answer)) ** GATE_POWER)
    # the rig routes start from that rest settled into the space of bodies; the cycle from it
    settled = skinning.settled_rest(src, src_in_ident)
    # the turns fitted from it, corrected by the shipped corrector (fitted on these weights)
    fitted = skinning.bone_turns(src, settled)
    corrector = skinning.turn_corrector(digest(model))
    assert corrector is not None
    turns = skinning.corrected_turns(fitted, settled, corrector)
    change = turns.rotation @ np.swapaxes(fitted.rotation, -1, -2)
    rests = skinning.anny_rest(settled), skinning.anny_rest(ident)
    placed, from_rest = skinning.rest_route(src, *rests, (None, change))
    rig = (1 - RIG_REST_SHARE) * skinning.skinned(ident, turns)
    rig = rig + RIG_REST_SHARE * from_rest
    network = (1 - w) * answer + w * cycle
    # stood rigidly on the route from anny's rest with the turns as fitted, then halfway to where
    # Stance places it, turned from the source's build (its settled reading's shape)
    anchored = procrustes_align((1 - RIG_WEIGHT) * network + RIG_WEIGHT * rig, placed)
    by_hand = 0.5 * (Stance(ident).place(anchored, src, skinning.build(settled)) + anchored)
    refined = transfer(
        src @ back.T + pelvis, ident, finetune_steps=0, model=model, refine=True, ground="pelvis"
    )
    refined = (refined - pelvis) @ back  # back to the canonical frame
    err = np.linalg.norm(refined - by_hand, axis=1)
    # the API reflects M_init rather than re-solving it for the mirror images
    assert err.mean() < 2e-3
    assert np.linalg.norm(refined - direct, axis=1).mean() > 5 * err.mean()


def test_the_reverse_question_reads_the_neutral_body_for_an_identity_at_rest(samples):
    """The cycle's reverse question needs a body in the identity's pose: the neutral body where
    the identity stands at rest, the identity itself where it is posed (a walk, or only its arms
    raised 45 degrees, as a T-pose raises them)."""
    from nit_addon.placement import to_canonical
    from nit_addon.refine import at_rest, posed_like
    from nit_addon.template import load_template

    t = load_template()
    neutral = to_canonical(t.neutral.astype(np.float64))[0]
    for name, rest in samples["rest"].items():
        c = to_canonical(rest.astype(np.float64))[0]
        assert at_rest(c), name
        assert np.array_equal(posed_like(c), neutral)
    walk = to_canonical(samples["walk"][3].astype(np.float64))[0]
    assert not at_rest(walk) and np.array_equal(posed_like(walk), walk)
    # the left arm (upper arm, forearm, hand) raised 45 degrees about the shoulder, front to back
    arm = np.isin(
        t.part_labels, [t.part_names.index(p) for p in ("upperarm.L", "forearm.L", "hand.L")]
    )
    raised = to_canonical(samples["rest"]["Ada"].astype(np.float64))[0]
    shoulder = raised[arm][np.argmin(np.abs(raised[arm, 0]))]  # the arm's innermost vertex
    side = np.sign(raised[arm, 0].mean())
    a = np.radians(45.0) * side
    turn = np.array([[np.cos(a), 0.0, -np.sin(a)], [0.0, 1.0, 0.0], [np.sin(a), 0.0, np.cos(a)]])
    raised[arm] = (raised[arm] - shoulder) @ turn.T + shoulder
    assert not at_rest(raised)


def test_the_gate_turns_down_a_cycle_that_disagrees():
    """The cycle keeps half the weight while it agrees with the network's answer within GATE_MM,
    less at twice that, and a rigid motion between the two does not count as disagreement."""
    from nit_addon.geometry import mean_vertex_error_mm
    from nit_addon.refine import CYCLE_WEIGHT, GATE_MM, GATE_POWER, cycle_weight

    rng = np.random.default_rng(0)
    answer = rng.normal(size=(1, 500, 3))
    noise = rng.normal(size=(1, 500, 3))
    rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    for target, expect in (
        (0.5 * GATE_MM, CYCLE_WEIGHT),
        (2 * GATE_MM, CYCLE_WEIGHT / 2**GATE_POWER),
    ):
        scale = target / mean_vertex_error_mm(answer + noise, answer)
        cycle = (answer + scale * noise) @ rz.T + 3.0  # turned and moved: only the shape counts
        d = mean_vertex_error_mm(cycle[0], answer[0])
        assert abs(d - target) < 0.05 * target
        assert cycle_weight(answer, cycle)[0] == pytest.approx(
            CYCLE_WEIGHT * min(1.0, (GATE_MM / d) ** GATE_POWER)
        )
        assert cycle_weight(answer, cycle)[0] == pytest.approx(expect, rel=0.15)


def test_sequence_modes(samples, shipped_model):
    model, _ = shipped_model
    poses = np.asarray(samples["walk"][1:4])
    ident = np.asarray(samples["rest"]["Bruno"])
    none = transfer_sequence(poses, ident, finetune="none", model=model)
    assert none.shape == poses.shape

    def same_up_to_planting(a, b):
        """The same body, moved over the floor as a whole (the walk plants its feet, so a clip's
        later frames are moved to hold the planted foot)."""
        d = np.asarray(a, np.float64) - b
        return np.abs(d[:, 2]).max() < 1e-5 and np.abs(d[:, :2] - d[0, :2]).max() < 1e-5

    one = transfer(poses[1], ident, finetune_steps=0, model=model, refine=False)
    assert same_up_to_planting(none[1], one)
    assert np.allclose(
        none[0], transfer(poses[0], ident, finetune_steps=0, model=model, refine=False), atol=1e-5
    )
    refined = transfer_sequence(poses[:2], ident, finetune="none", model=model, refine=True)
    single = transfer(poses[1], ident, finetune_steps=0, model=model)
    assert same_up_to_planting(refined[1], single)
    assert (
        transfer_sequence(poses, ident, finetune="identity", model=model, finetune_steps=3).shape
        == poses.shape
    )
    with pytest.raises(ValueError, match="finetune must be one of"):
        transfer_sequence(poses, ident, finetune="sometimes", model=model)


@pytest.mark.parametrize(
    "what, message",
    [
        ("empty", "empty"),
        ("short", "100 vertices"),
        ("nan", "NaN"),
        ("cm", "centimetres"),
        ("frames", "frames"),
    ],
)
def test_bad_input_is_named(samples, shipped_model, what, message):
    model, _ = shipped_model
    src, ident = _pair(samples)
    bad = {
        "empty": np.zeros((0, 3)),
        "short": np.zeros((100, 3)),
        "cm": src * 100,
        "nan": np.where(np.arange(13718)[:, None] == 5, np.nan, src),
    }.get(what)
    with pytest.raises(ValueError, match=message):
        if what == "frames":
            transfer_sequence(src, ident, model=model)
        else:
            transfer(bad, ident, finetune_steps=0, model=model)


def test_fine_tuning_to_the_consensus_moves_the_answer_towards_it(samples, shipped_model):
    """The default fine-tune (reference "consensus") teaches the network its refined result: the
    tuned copy's own answer ends nearer the consensus than the untuned answer was."""
    model, _ = shipped_model
    src, ident = _pair(samples)
    ff = transfer(src, ident, finetune_steps=0, model=model, refine=False)
    target = transfer(src, ident, finetune_steps=0, model=model, refine=True)
    tuned = transfer(src, ident, finetune_steps=20, model=model, refine=False)
    before, after = (np.linalg.norm(x - target, axis=1).mean() for x in (ff, tuned))
    assert after < 0.8 * before


def test_fine_tuning_references_are_checked(samples, shipped_model):
    from nit_addon.finetune import FinetuneConfig, finetune

    model, _ = shipped_model
    src, ident = (torch.from_numpy(x.astype(np.float32)) for x in _pair(samples))
    with pytest.raises(ValueError, match="reference must be one of"):
        finetune(model, src[None], ident, None, FinetuneConfig(steps=1, reference="truth"))
    with pytest.raises(ValueError, match="needs the refined results"):
        finetune(model, src[None], ident, None, FinetuneConfig(steps=1))
    for reference in ("prior", "identity"):
        out = transfer(
            src.numpy(),
            ident.numpy(),
            finetune_steps=2,
            model=model,
            refine=False,
            finetune_reference=reference,
        )
        assert np.isfinite(out).all()


def test_a_character_given_as_its_own_identity_comes_back_itself(samples, shipped_model):
    """Issue 15's self-consistency: Ada's walk retargeted onto Ada (at rest, or in another frame
    of the walk) is the walk, moved and turned as the source is; another character is not
    touched by the gate."""
    from nit_addon.sameness import SameBody

    model, _ = shipped_model
    walk = np.asarray(samples["walk"], dtype=np.float64)
    ada, bruno = samples["rest"]["Ada"], samples["rest"]["Bruno"]
    c, s = np.cos(0.7), np.sin(0.7)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    src = walk[5] @ rz.T + np.array([1.5, -2.0, 0.0])
    for ident in (ada, walk[12]):
        for options in ({"finetune_steps": 0, "refine": True}, {"method": "prior"}):
            out = transfer(src, ident, model=model, **options)
            assert np.abs(out - src).max() < 1e-5, options
    clip = transfer_sequence(walk[:3], ada, finetune="none", model=model)
    assert np.abs(clip - walk[:3]).max() < 1e-5
    assert SameBody(bruno).difference(walk[5]) > 0.05
    assert SameBody(bruno).weight(walk[5]) == 0.0
    other = transfer(src, bruno, finetune_steps=0, model=model)
    assert np.abs(other - src).max() > 0.05


def test_the_cache_keeps_the_most_recently_used():
    from nit_addon.caches import LRUCache

    c = LRUCache(2)
    made = []
    assert c.get("a", lambda: made.append("a") or 1) == 1
    assert c.get("a", lambda: made.append("a") or 9) == 1 and made == ["a"]  # made once
    c.put("b", 2)
    assert c["a"] == 1  # a use: "b" is now the oldest
    c.put("c", 3)
    assert "b" not in c and c["a"] == 1 and c["c"] == 3 and len(c) == 2
    c.put("a", 4)  # replaced, newest
    assert c["a"] == 4 and len(c) == 2
    with pytest.raises(KeyError):
        c["b"]
