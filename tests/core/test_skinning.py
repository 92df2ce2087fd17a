"""The rig route (``nit_addon.skinning``): bone turns read from a posed body and its rest, put on
another body by skinning."""

import numpy as np
import torch
from core_kit import posed_bruno

from nit_addon import skinning
from nit_addon.fitting import load_rig
from nit_addon.geometry import mean_vertex_error_mm
from nit_addon.prior import rotation_from_vector


def _body(beta_seed: int) -> np.ndarray:
    """A rig body at rest: the mean plus a random shape."""
    rig = load_rig()
    beta = np.random.default_rng(beta_seed).normal(size=rig.n_components)
    basis = rig.basis.double().numpy()
    return rig.mean.double().numpy() + np.einsum("k,kvi->vi", beta, basis)


def _pose(seed: int) -> skinning.Turns:
    """World turns of the hips, knees, shoulders, elbows and spine, up to 60 degrees, a root
    turn and a move."""
    rig = load_rig()
    rng = np.random.default_rng(seed)
    rv = np.zeros((len(rig.bones), 3))
    for s in "LR":
        rv[rig.bone(f"upperleg01.{s}")] = rng.uniform(-0.8, 0.8, 3) * [1, 0.3, 0.3]
        rv[rig.bone(f"lowerleg01.{s}")] = [rng.uniform(0, 1.0), 0, 0]
        rv[rig.bone(f"upperarm01.{s}")] = rng.uniform(-0.8, 0.8, 3)
        rv[rig.bone(f"lowerarm01.{s}")] = rng.uniform(-0.6, 0.6, 3)
    rv[rig.bone("spine03")] = rng.uniform(-0.3, 0.3, 3)
    rv[rig.bone("root")] = rng.uniform(-0.2, 0.2, 3)
    return skinning.Turns(rotation_from_vector(rv), rng.uniform(-0.1, 0.1, 3), 0.0)


def test_joints_of_the_rigs_bodies_are_the_rigs_heads():
    """The head regressors (fitted on anny's rest bodies) read the rig's own bodies' heads: the
    mean body's within half a millimetre, a shaped body's within 2 mm on average (the robust one,
    for the network's rest bodies, within 4)."""
    rig = load_rig()
    mean, want = rig.mean.double().numpy(), rig.heads_mean.double().numpy()
    assert np.abs(skinning.joints(mean) - want).max() < 5e-4
    beta = np.random.default_rng(11).normal(size=rig.n_components)
    body = mean + np.einsum("k,kvi->vi", beta, rig.basis.double().numpy())
    heads = want + np.einsum("k,kbi->bi", beta, rig.heads_basis.double().numpy())
    for robust, within in ((False, 2e-3), (True, 4e-3)):
        apart = np.linalg.norm(skinning.joints(body, robust) - heads, axis=1).mean()
        assert apart < within, (robust, apart)


def test_joints_from_the_vertices_move_and_turn_with_the_body():
    """Each head a weighted mean of vertices (weights summing to 1): a body moved and turned has
    its heads moved and turned alike."""
    rest = _body(11)
    turn = rotation_from_vector(np.array([0.3, -0.2, 1.1]))
    moved = rest @ turn.T + [0.4, -1.0, 0.2]
    assert (
        np.abs(skinning.joints(moved) - (skinning.joints(rest) @ turn.T + [0.4, -1.0, 0.2])).max()
        < 1e-6  # stored in float16, each row's sum is put back to 1 in float64 on loading
    )


def test_skinning_with_no_turn_gives_the_rest_body_back():
    rest = _body(0)
    root = skinning.joints(rest)[0]  # posed where it is
    still = skinning.Turns(np.tile(np.eye(3), (len(load_rig().bones), 1, 1)), root, 0.0)
    # the skinning weights are stored in float32: they sum to 1 within 1e-7
    assert np.abs(skinning.skinned(rest, still) - rest).max() < 1e-6


def test_turns_read_from_one_body_pose_another_as_the_true_turns_do():
    """The contract of the route: turns fitted on a posed body and its rest put a second body in
    the same pose as the true turns put it (the rig's own bodies: exact up to the fit's
    convergence, 0.1-0.3 mm after FIT_STEPS, under 0.1 after 12)."""
    source_rest, identity = _body(1), _body(2)
    # the fit reads the source's rest joints with the robust regressor (``bone_turns``)
    heads = skinning.joints(source_rest, robust=True)
    for seed in range(3):
        truth = _pose(seed)
        posed = skinning.skinned(source_rest, truth, heads)
        want = skinning.skinned(identity, truth)
        # far from any other pose: the fit has to move
        assert mean_vertex_error_mm(skinning.skinned(identity, _pose(seed + 10)), want) > 40
        for steps, within in ((skinning.FIT_STEPS, 0.5), (12, 0.1)):
            turns = skinning.bone_turns(posed, source_rest, steps)
            assert turns.residual_mm < within, (seed, steps, turns.residual_mm)
            err = mean_vertex_error_mm(skinning.skinned(identity, turns), want)
            assert err < within, (seed, steps, err)


def test_the_fit_is_a_smooth_function_of_its_input():
    """A fixed number of Gauss-Newton steps: a change of 1e-7 m in the input moves the result by
    about as much (L-BFGS with a line search, stopped short, moved it by up to 2.6 mm), so a
    result turns with its source."""
    source_rest, identity = _body(3), _body(4)
    posed = skinning.skinned(source_rest, _pose(5))
    posed = posed + np.random.default_rng(6).normal(scale=0.003, size=posed.shape)  # not a rig's
    a = skinning.skinned(identity, skinning.bone_turns(posed, source_rest))
    b = skinning.skinned(identity, skinning.bone_turns(posed + 1e-7, source_rest * (1 + 1e-8)))
    assert np.abs(a - b).max() < 1e-5


def test_rig_transforms_and_skin_make_the_rigs_pose():
    """``Rig.pose`` is ``skin`` of its shape's rest by ``transforms`` about its shape's heads."""
    rig = load_rig()
    beta = torch.from_numpy(
        np.random.default_rng(3).normal(size=rig.n_components).astype(np.float32)
    )
    rv = torch.from_numpy(np.random.default_rng(4).uniform(-0.5, 0.5, (len(rig.bones), 3)))
    rv = rv.float()
    x = rig.pose(beta, rv, torch.zeros(3), torch.zeros(()))
    rest = rig.mean + torch.einsum("k,kvi->vi", beta, rig.basis.float())
    heads = rig.heads_mean + torch.einsum("k,kbi->bi", beta, rig.heads_basis)
    y = rig.skin(rest, *rig.transforms(rv, heads))
    assert torch.abs(x - y).max() < 1e-5


def test_world_turns_skin_as_the_rigs_local_turns_do():
    """The route's world rotations are the rig's local turns carried down its tree."""
    rig = load_rig()
    rest = _body(7)
    rv = torch.from_numpy(np.random.default_rng(8).uniform(-0.5, 0.5, (len(rig.bones), 3)))
    heads = torch.from_numpy(skinning.joints(rest))
    world, move = rig.transforms(rv, heads)
    want = rig.skin(torch.from_numpy(rest), world, move).numpy()
    got = skinning.skinned(rest, skinning.Turns(world.numpy(), heads[0].numpy(), 0.0))
    assert np.abs(got - want).max() < 1e-6


def test_the_refinement_leaves_out_the_rig_route_where_the_rig_cannot_skin_the_source(samples):
    """A source the rig skins no nearer than RIG_MAX_RESIDUAL_MM (here a body under 4 cm of
    noise, nothing a rig makes) gets the network's routes alone, placed by ``Stance`` alone; a body
    of the template gets the rig route, and its result stands on it (``refine.anchor``)."""
    from nit_addon import load_model
    from nit_addon.geometry import procrustes_align
    from nit_addon.placement import to_canonical
    from nit_addon.prior import RotationPrior
    from nit_addon.refine import anchored, answers, combine, consensus_parts

    model = load_model()
    ident = to_canonical(np.asarray(samples["rest"]["Bruno"], dtype=np.float64))[0]
    walk = to_canonical(np.asarray(samples["walk"][2], dtype=np.float64))[0]
    noisy = walk + np.random.default_rng(0).normal(scale=0.04, size=walk.shape)
    prior = RotationPrior(ident)
    sources = np.stack([walk, noisy])
    bases = np.stack([prior.pose_like(s) for s in sources])
    r = answers(model, sources, ident, prior, bases)
    assert r.rig_fitted.tolist() == [True, False]
    parts = consensus_parts(model, sources, ident, prior, bases)
    # the noisy source's consensus is the network's alone: its direct share is that of no rig
    assert parts.direct_weight[1] > parts.direct_weight[0] > 0
    # and it is not stood on the rig route: Stance places it alone
    assert anchored(parts).tolist() == [True, False]
    out = combine(parts)
    assert np.isfinite(out).all()
    # the walk's stands rigidly on the route from anny's rest: the best rigid motion onto it is none
    moved = procrustes_align(out[0], r.placed[0])
    assert np.abs(moved - out[0]).max() < 1e-6


def test_unposing_undoes_the_skinning():
    """``unposed`` takes a skinned body back through the same turns about the same heads: the rest
    body again, to float precision, from a pose tens of centimetres away."""
    rest = _body(7)
    heads = skinning.joints(rest)
    turns = _pose(8)
    posed = skinning.skinned(rest, turns, heads)
    assert mean_vertex_error_mm(posed, rest) > 40
    assert np.abs(skinning.unposed(posed, turns, heads) - rest).max() < 1e-9


def test_a_posed_identity_is_taken_back_to_its_rest(samples):
    """A posed identity (Bruno skinned into a walk) comes back at rest, near his own rest body; a
    body the rig cannot carry (under 4 cm of noise) is left as given (None)."""
    from nit_addon import load_model
    from nit_addon.placement import to_canonical
    from nit_addon.refine import at_rest, unposed_identity

    model = load_model()
    bruno = to_canonical(np.asarray(samples["rest"]["Bruno"], dtype=np.float64))[0]
    posed = to_canonical(posed_bruno(samples))[0]
    assert not at_rest(posed) and mean_vertex_error_mm(posed, bruno) > 100
    back = unposed_identity(model, posed)
    assert at_rest(to_canonical(back)[0])
    assert mean_vertex_error_mm(back, bruno) < 15  # 10.4 (the network's reading alone: 11.0)
    noisy = posed + np.random.default_rng(0).normal(scale=0.04, size=posed.shape)
    assert unposed_identity(model, noisy) is None


def test_an_identity_at_rest_in_a_full_skirt_is_at_rest(samples):
    """A skirt flares the thighs' surface (ExtAnny's dressed bodies at rest: 7-14 degrees from the
    neutral body's, REST_THIGH_DEG): Bruno in one twice as full as ExtAnny's (16 degrees) is still
    an identity at rest, not one to unpose, and his results are his bare body's but for the skirt:
    the upper body, aligned on itself, within 2 mm (0.6; unposed as a posed identity: 10.6)."""
    from nit_addon import load_model, transfer
    from nit_addon.geometry import procrustes_align
    from nit_addon.lab.synth import garment_displacement
    from nit_addon.placement import to_canonical
    from nit_addon.refine import at_rest
    from nit_addon.template import load_template

    t = load_template()
    bruno = np.asarray(samples["rest"]["Bruno"], dtype=np.float64)
    skirted = bruno + 2 * garment_displacement(bruno, ("skirt",), t)
    assert at_rest(to_canonical(skirted)[0])
    model = load_model()
    walk = np.asarray(samples["walk"][2], dtype=np.float64)
    bare, dressed = (transfer(walk, x, model=model).astype(np.float64) for x in (bruno, skirted))
    upper = np.isin(
        t.part_labels,
        [t.part_names.index(n) for n in ("head", "neck", "chest", "upperarm.L", "upperarm.R")],
    )
    moved = procrustes_align(dressed[upper], bare[upper])
    assert 1000 * np.linalg.norm(moved - bare[upper], axis=1).mean() < 2.0


def test_legs_turned_apart_are_a_pose_though_the_thighs_bound_is_wider(samples):
    """REST_THIGH_DEG lets a skirt's flare pass; a thigh turned that far carries its shin and foot
    with it, which keep REST_LIMB_DEG: Bruno with both legs turned 15 degrees at the hips is
    posed, and unposed before the network reads him."""
    from nit_addon.placement import to_canonical
    from nit_addon.refine import REST_LIMB_DEG, REST_THIGH_DEG, at_rest

    rig = load_rig()
    below = skinning._tables().ancestry  # [k, j] = 1 where j is k or one of its ancestors
    bruno = to_canonical(np.asarray(samples["rest"]["Bruno"], dtype=np.float64))[0]
    rv = np.zeros((len(rig.bones), 3))
    for side, sign in (("L", 1.0), ("R", -1.0)):
        rv[below[:, rig.bone(f"upperleg01.{side}")] > 0] = [0.0, sign * np.radians(15.0), 0.0]
    heads = skinning.joints(bruno)
    turns = skinning.Turns(rotation_from_vector(rv), heads[0], 0.0)
    apart = skinning.skinned(bruno, turns, heads)
    assert REST_LIMB_DEG < 15.0 < REST_THIGH_DEG
    assert at_rest(bruno) and not at_rest(apart)


def test_rest_orientations_turn_with_the_body():
    """``rest_frames`` reads each bone's orientation about the body's root head: a body turned and
    moved has its frames turned alike. ``anny_rest`` works in the canonical frame (anny's axes):
    a body moved there is taken to a rest moved alike."""
    from nit_addon.template import load_template

    ref = load_template().neutral.astype(np.float64)
    turn = rotation_from_vector(np.array([0.2, -0.1, 0.7]))
    moved = ref @ turn.T + [0.3, -0.5, 0.1]
    assert np.abs(skinning.rest_frames(moved) - turn @ skinning.rest_frames(ref)).max() < 1e-9
    a, b = skinning.anny_rest(ref), skinning.anny_rest(ref + [0.3, -0.5, 0.1])
    assert np.abs(b.body - (a.body + [0.3, -0.5, 0.1])).max() < 1e-6
    # anny's rest is not the reference pose: the arms come down from it by centimetres
    assert np.linalg.norm(a.body - ref, axis=1).mean() > 3e-3


def test_the_rest_route_gives_a_body_its_own_pose_back(samples):
    """A body posed by the rig from its own anny rest, and asked back onto itself by the rest route
    (source and identity one body), comes back as it was posed, within 0.5 mm."""
    bruno = skinning.anny_rest(np.asarray(samples["rest"]["Bruno"], dtype=np.float64))
    posed = skinning.skinned(bruno.body, _pose(3), bruno.heads)
    [got] = skinning.rest_route(posed, bruno, bruno)
    assert np.linalg.norm(got - posed, axis=1).mean() < 5e-4


def _turn_error_deg(a: skinning.Turns, b: skinning.Turns) -> float:
    """Mean angle in degrees between two fits' bone turns."""
    from nit_addon.lab.build_rig import _angle_deg

    return float(_angle_deg(a.rotation, b.rotation).mean())


def _sample_posed(samples, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(a sample identity at rest, canonical; the same body skinned into a frame of Ada's walk)."""
    from nit_addon.placement import to_canonical

    rest = to_canonical(np.asarray(samples["rest"][name], dtype=np.float64))[0]
    walk = np.asarray(samples["walk"][12], dtype=np.float64)
    turns = skinning.bone_turns(walk, np.asarray(samples["rest"]["Ada"], dtype=np.float64))
    return rest, to_canonical(skinning.skinned(rest, turns))[0]


def test_settling_takes_out_an_articulation_that_no_body_has_at_rest(samples):
    """A rest body leant by a random 3-degree turn of every bone, settled into the space of bodies
    for its posed body, comes back nearer its own articulation: the turns fitted from it 4.4 ->
    2.7-3.0 degrees off the true rest's, the body 16-17 -> 10-11 mm off it (the three samples)."""
    from nit_addon.prior import rotation_from_vector

    for name in samples["rest"]:
        rest, posed = _sample_posed(samples, name)
        true = skinning.bone_turns(posed, rest)
        rng = np.random.default_rng(0)
        lean = rotation_from_vector(rng.normal(scale=np.radians(3), size=true.rotation.shape[:2]))
        leant = skinning.skinned(rest, skinning.Turns(lean, skinning.joints(rest)[0], 0.0))
        settled = skinning.settled_rest(posed, leant)
        before = _turn_error_deg(skinning.bone_turns(posed, leant), true)
        after = _turn_error_deg(skinning.bone_turns(posed, settled), true)
        assert after < 0.75 * before, (name, before, after)
        far, near = mean_vertex_error_mm(leant, rest), mean_vertex_error_mm(settled, rest)
        assert near < 0.7 * far, (name, far, near)


def test_settling_the_networks_reading_of_a_source_brings_its_turns_nearer(samples):
    """The use it is made for: the refinement's rest of a posed source (``refine.source_at_rest``),
    settled, gives turns nearer the true rest's (1.5-2.2 -> 1.0-1.1 degrees on the samples)."""
    from nit_addon import load_model
    from nit_addon.refine import read_at_rest, source_at_rest

    model = load_model()
    for name in samples["rest"]:
        rest, posed = _sample_posed(samples, name)
        true = skinning.bone_turns(posed, rest)
        read = source_at_rest(posed, read_at_rest(model, posed))
        settled = skinning.settled_rest(posed, read)
        before = _turn_error_deg(skinning.bone_turns(posed, read), true)
        after = _turn_error_deg(skinning.bone_turns(posed, settled), true)
        assert after < 0.8 * before, (name, before, after)


def test_a_rest_the_space_holds_stays_nearly_where_it_is(samples):
    """Settling the true rest changes it little (0.9-1.4 mm on the samples: the space's own
    residual, smoothed), and a body the space does not hold (under 4 cm of noise, over
    BODY_SPACE_MAX_MM from it) keeps the rest it was given, exactly."""
    for name in samples["rest"]:
        rest, posed = _sample_posed(samples, name)
        assert mean_vertex_error_mm(skinning.settled_rest(posed, rest), rest) < 2.0
        noisy = posed + np.random.default_rng(0).normal(scale=0.04, size=posed.shape)
        assert np.array_equal(skinning.settled_rest(noisy, rest), rest)


def test_a_build_is_the_body_as_the_space_of_bodies_holds_it(samples):
    """``build``: an anny body at rest comes back within 4 mm of it (1.9-3.5 on the samples:
    what 16 components of the space keep of it), wherever it stood; a rest that is not finite
    gives a build that is not."""
    from nit_addon.placement import to_canonical
    from nit_addon.template import load_template

    t = load_template()
    for name, rest in samples["rest"].items():
        rest = to_canonical(rest.astype(np.float64))[0]
        build = skinning.build(rest)
        assert mean_vertex_error_mm(build, rest - t.pelvis(rest)) < 4.0, name
        assert np.allclose(skinning.build(rest + [0.2, -0.1, 0.9]), build, rtol=0, atol=1e-7)
    rest[7] = np.nan
    assert not np.isfinite(skinning.build(rest)).any()


def _body_turn_error_deg(a: skinning.Turns, b: skinning.Turns, bones) -> float:
    d = np.swapaxes(a.rotation[bones], -1, -2) @ b.rotation[bones]
    cos = (np.trace(d, axis1=-2, axis2=-1) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).mean())


def _toes_out(turns: skinning.Turns, deg: float) -> skinning.Turns:
    """``turns`` with each foot, and the toes on it, turned ``deg`` degrees outwards about the
    vertical."""
    bones, parents = list(load_rig().bones), skinning._tables().parents
    rotation = turns.rotation.copy()
    for side, sign in (("L", 1.0), ("R", -1.0)):
        turn = rotation_from_vector(np.array([0.0, 0.0, sign * np.radians(deg)]))
        below = {bones.index(f"foot.{side}")}
        for b, p in enumerate(parents):  # parents come before their children
            if p in below:
                below.add(b)
        rotation[sorted(below)] = turn @ rotation[sorted(below)]
    return turns._replace(rotation=rotation)


def test_a_source_standing_toes_out_is_corrected_within_range(samples, monkeypatch):
    """People stand toes out, and an IK walk turns the feet so; the corrector fitted before free
    turns were among its poses had never seen a foot turned about the vertical, and a sample
    posed in the walk with its feet turned 30 degrees out put another sample 32-34 mm from the
    truth. The shipped corrector reads such a pose within its range and the default transfer
    comes within 5 mm (2-3 measured). Beyond ``CORRECTOR_RANGE`` the turns are left as they are,
    and between its bounds the correction fades (halfway: half each bone's turn)."""
    import nit_addon as nit
    from nit_addon import load_model
    from nit_addon.placement import to_canonical
    from nit_addon.refine import read_at_rest, source_at_rest
    from nit_addon.weights import digest

    model = load_model()
    corrector = skinning.turn_corrector(digest(model))
    names = list(samples["rest"])
    for a, b in zip(names, names[1:], strict=False):
        rest, posed = _sample_posed(samples, a)
        turns = _toes_out(skinning.bone_turns(posed, rest), 30.0)
        posed = skinning.skinned(rest, turns)
        settled = skinning.settled_rest(posed, source_at_rest(posed, read_at_rest(model, posed)))
        fitted = skinning.bone_turns(posed, settled)
        rms = skinning.corrector_rms(skinning.corrector_z(fitted, settled, corrector), corrector)
        assert rms < skinning.CORRECTOR_RANGE[0], (a, rms)
        other = to_canonical(np.asarray(samples["rest"][b], dtype=np.float64))[0]
        truth = skinning.skinned(other, turns)
        assert mean_vertex_error_mm(nit.transfer(posed, other, model=model), truth) < 5.0, (a, b)

    def turned_deg(bounds) -> np.ndarray:
        monkeypatch.setattr(skinning, "CORRECTOR_RANGE", bounds)
        change = skinning.corrected_turns(fitted, settled, corrector).rotation @ np.swapaxes(
            fitted.rotation, -1, -2
        )
        cos = (np.trace(change, axis1=-2, axis2=-1) - 1.0) / 2.0
        return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))[corrector.bones]

    full, half = turned_deg((rms + 1.0, rms + 2.0)), turned_deg((rms - 1.0, rms + 1.0))
    assert full.max() > 1.0 and np.allclose(half, 0.5 * full, rtol=0.05, atol=1e-3)
    monkeypatch.setattr(skinning, "CORRECTOR_RANGE", (rms - 2.0, rms - 1.0))
    assert skinning.corrected_turns(fitted, settled, corrector) is fitted


def test_the_corrector_brings_a_read_sources_turns_nearer_the_true_rests(samples):
    """The shipped corrector, on the shipped network's settled reading of a sample posed in the
    walk (bodies no corrector fit saw), takes the body bones' turns nearer those fitted from the
    true rest (1.01-1.44 -> 0.49-0.88 degrees for the three samples); only the network it was fitted
    on gets it."""
    from nit_addon import load_model
    from nit_addon.fitting import load_rig
    from nit_addon.model import NIT
    from nit_addon.refine import read_at_rest, source_at_rest
    from nit_addon.template import load_template
    from nit_addon.weights import digest

    model = load_model()
    corrector = skinning.turn_corrector(digest(model))
    assert corrector is not None
    assert skinning.turn_corrector(digest(NIT(model.config, load_template().levels))) is None
    for name in samples["rest"]:
        rest, posed = _sample_posed(samples, name)
        true = skinning.bone_turns(posed, rest)
        settled = skinning.settled_rest(posed, source_at_rest(posed, read_at_rest(model, posed)))
        fitted = skinning.bone_turns(posed, settled)
        turns = skinning.corrected_turns(fitted, settled, corrector)
        before = _body_turn_error_deg(fitted, true, corrector.bones)
        after = _body_turn_error_deg(turns, true, corrector.bones)
        assert after < 0.85 * before, (name, before, after)
        # a finger turns with its wrist: their world turns change alike
        change = turns.rotation @ np.swapaxes(fitted.rotation, -1, -2)
        bones = list(load_rig().bones)
        wrist, finger = bones.index("wrist.L"), bones.index("finger2-3.L")
        assert np.allclose(change[finger], change[wrist])
    # a failed fit is left as it is; a pose far outside the fit's is corrected by a bounded turn
    failed = fitted._replace(rotation=np.full_like(fitted.rotation, np.nan))
    assert skinning.corrected_turns(failed, settled, corrector) is failed
    wild = corrector._replace(weights=corrector.weights * 1e3)
    change = skinning.corrected_turns(fitted, settled, wild).rotation @ np.swapaxes(
        fitted.rotation, -1, -2
    )
    angle = np.degrees(np.arccos(np.clip((np.trace(change, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
    assert angle.max() <= skinning.MAX_CORRECTION_DEG + 1e-6 and angle.max() > 29.0
