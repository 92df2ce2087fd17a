"""Characters on other mesh topologies (issue 14): registration, transfer with either side or both
on another mesh, the cache, files and refusals. The foreign mesh is the template's hierarchy level
1 (2,297 vertices) with its vertices shuffled, so that its truth in any pose is exact; it is turned
and moved in the scene."""

import numpy as np
import pytest
from core_kit import crouch, crouching_body

import nit_addon as nit
from nit_addon.lab.remesh import coarse

TURN = np.deg2rad(130.0)
ROT = np.array([[np.cos(TURN), -np.sin(TURN), 0], [np.sin(TURN), np.cos(TURN), 0], [0, 0, 1]])
SHIFT = np.array([2.0, -1.0, 0.3])


def placed(v):
    return np.asarray(v, np.float64) @ ROT.T + SHIFT


def centred_error_mm(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(1000 * np.linalg.norm(a - a.mean(0) - b + b.mean(0), axis=1).mean())


@pytest.fixture(scope="module")
def mesh():
    return coarse(seed=3)


@pytest.fixture(scope="module")
def chloe_foreign(samples, mesh):
    return placed(mesh.apply(samples["rest"]["Chloe"]))


@pytest.fixture(scope="module")
def registration(chloe_foreign, mesh):
    return nit.registration_for(chloe_foreign, mesh.faces, "Chloe on another mesh")


def test_registration_reads_the_body_back(registration, chloe_foreign, samples):
    read = registration.read(chloe_foreign)
    truth = placed(samples["rest"]["Chloe"])
    err = np.linalg.norm(read - truth, axis=1) * 1000
    assert err.mean() < 15.0, err.mean()
    assert 0 < registration.residual_mm < 3.0
    assert registration.body_residual_mm < nit.registration.MAX_BODY_RESIDUAL_MM
    nit.body(read, "read")  # a valid template body: every check passes


def test_topology_is_registered_once(registration, mesh, samples):
    other = placed(mesh.apply(samples["rest"]["Bruno"]))
    assert nit.registration_for(other, mesh.faces) is registration


def test_foreign_identity_result_is_its_own_mesh(registration, chloe_foreign, samples, mesh):
    walk = samples["walk"][6]
    kw = {"finetune_steps": 0, "refine": False}
    out = nit.transfer(walk, chloe_foreign, identity_faces=mesh.faces, **kw)
    assert out.shape == (mesh.n_vertices, 3) and out.dtype == np.float32
    on_template = mesh.apply(nit.transfer(walk, samples["rest"]["Chloe"], **kw))
    assert centred_error_mm(out, on_template) < 12.0
    # standing on the source's floor, where the source stands
    assert abs(out[:, 2].min() - walk[:, 2].min()) < 1e-4
    assert np.linalg.norm(out.mean(0)[:2] - walk.mean(0)[:2]) < 0.1


def test_foreign_pose_source_and_both(registration, samples, mesh):
    walk = placed(samples["walk"][9])  # the result turns and moves with it
    kw = {"finetune_steps": 0, "refine": False}
    on_template = nit.transfer(walk, samples["rest"]["Bruno"], **kw)
    src = mesh.apply(walk)
    out = nit.transfer(src, samples["rest"]["Bruno"], pose_faces=mesh.faces, **kw)
    assert out.shape == (nit.N_TEMPLATE_VERTICES, 3)
    assert centred_error_mm(out, on_template) < 12.0
    assert abs(out[:, 2].min() - src[:, 2].min()) < 1e-4
    bruno = placed(mesh.apply(samples["rest"]["Bruno"]))
    both = nit.transfer(src, bruno, pose_faces=registration, identity_faces=mesh.faces, **kw)
    assert both.shape == (mesh.n_vertices, 3)
    assert centred_error_mm(both, mesh.apply(on_template)) < 15.0


def test_only_a_source_on_the_template_has_its_turns_corrected(
    registration, samples, mesh, monkeypatch
):
    """The turn corrector was fitted on the network's readings of template bodies: a pose source
    read through a registration errs otherwise (the registration benchmark's foreign sources went
    8.8 -> 10.3 mm with it), so its turns stay as fitted; an identity on another mesh does not
    change that for a template source."""
    from nit_addon import skinning

    calls = []
    corrected = skinning.corrected_turns

    def counted(*a, **k):
        calls.append(1)
        return corrected(*a, **k)

    monkeypatch.setattr(skinning, "corrected_turns", counted)
    walk = placed(samples["walk"][9])
    kw = {"finetune_steps": 0}
    nit.transfer(mesh.apply(walk), samples["rest"]["Bruno"], pose_faces=registration, **kw)
    assert not calls
    bruno = placed(mesh.apply(samples["rest"]["Bruno"]))
    nit.transfer(walk, bruno, identity_faces=registration, **kw)
    assert len(calls) == 1


def test_foreign_sequence_and_prior(registration, samples, mesh, chloe_foreign):
    frames = np.stack([mesh.apply(f) for f in samples["walk"][:3]])
    seq = nit.transfer_sequence(
        frames, chloe_foreign, pose_faces=mesh.faces, identity_faces=mesh.faces, finetune="none"
    )
    assert seq.shape == (3, mesh.n_vertices, 3) and np.isfinite(seq).all()
    prior = nit.transfer(
        frames[1], chloe_foreign, method="prior", pose_faces=mesh.faces, identity_faces=mesh.faces
    )
    assert centred_error_mm(prior, seq[1]) < 25.0


def test_morph_with_identity_a_and_the_pose_on_another_mesh(registration, samples, mesh):
    """The morph's bodies are on identity A's own mesh; at w=0 as the transfer onto A, at w=1 the
    template identity B on A's mesh; the pose source may be on another mesh too."""
    walk = placed(samples["walk"][4])
    bruno_foreign = placed(mesh.apply(samples["rest"]["Bruno"]))
    chloe = samples["rest"]["Chloe"]
    out = nit.morph(
        mesh.apply(walk),
        bruno_foreign,
        chloe,
        [0.0, 1.0],
        pose_faces=mesh.faces,
        identity_a_faces=registration,
    )
    assert out.shape == (2, mesh.n_vertices, 3) and out.dtype == np.float32
    on_template = nit.morph(walk, samples["rest"]["Bruno"], chloe, [0.0, 1.0])
    for k in range(2):
        assert centred_error_mm(out[k], mesh.apply(on_template[k])) < 15.0
    assert centred_error_mm(out[0], out[1]) > 10.0  # two bodies, not one
    assert np.abs(out[:, :, 2].min(1) - mesh.apply(walk)[:, 2].min()).max() < 1e-4


def test_morph_of_template_identities_stands_on_a_foreign_sources_floor(
    registration, samples, mesh
):
    """Bodies on the template, the pose source on another mesh: on that mesh's own floor, not on
    the floor of the template body read from it (a few mm apart), as transfer stands them."""
    walk = mesh.apply(placed(samples["walk"][4]))
    rest = samples["rest"]
    out = nit.morph(walk, rest["Bruno"], rest["Chloe"], [0.0, 0.5], pose_faces=registration)
    assert out.shape == (2, 13718, 3)
    assert np.abs(out[:, :, 2].min(1) - walk[:, 2].min()).max() < 1e-4
    one = nit.transfer(walk, rest["Bruno"], pose_faces=registration, refine=False)
    assert abs(one[:, 2].min() - walk[:, 2].min()) < 1e-4


def test_identity_comes_back_as_itself(registration, chloe_foreign, mesh):
    # the identity as its own pose source: its own vertices back, within the network's error
    out = nit.transfer(
        chloe_foreign,
        chloe_foreign,
        pose_faces=mesh.faces,
        identity_faces=mesh.faces,
        method="prior",
    )
    assert centred_error_mm(out, chloe_foreign) < 3.0


def test_save_load_and_damaged_files(registration, chloe_foreign, tmp_path):
    path = registration.save(tmp_path / "chloe.npz")
    back = nit.load_registration(path)
    assert np.allclose(back.read(chloe_foreign), registration.read(chloe_foreign), atol=1e-5)
    assert back.residual_mm == pytest.approx(registration.residual_mm)
    assert nit.load_registration(registration.to_bytes()).n_vertices == registration.n_vertices
    bad = tmp_path / "bad.npz"
    bad.write_bytes(path.read_bytes()[:200])
    with pytest.raises(ValueError, match="not a NIT registration"):
        nit.load_registration(bad)
    with pytest.raises(ValueError, match="registration is for a mesh of 2297"):
        registration.read(np.zeros((100, 3)))


def test_a_crouching_mesh_registers(mesh):
    """The first mesh seen of a topology may be posed (the first frame of a mesh cache): its
    landmarks (geodesic extremities and rings) find the limbs where the A- and T-pose starts
    alone did not."""
    body = crouching_body()
    foreign = placed(mesh.apply(body))
    reg = nit.register(foreign, mesh.faces)
    err = 1000 * np.linalg.norm(reg.read(foreign) - placed(body), axis=1)
    assert np.median(err) < 10.0 and err.mean() < 20.0, (np.median(err), err.mean())


def test_the_fits_pelvis_tilt_keeps_the_limbs_and_trunk_in_place():
    """The fit's last tries tip the pelvis (or twist it) with the thighs and the back turned back:
    the head and the feet stay about where they were while the hips turn."""
    import torch

    from nit_addon.fitting import _Params, load_rig

    rig = load_rig()
    t = nit.load_template()
    part = {name: t.part_labels == k for k, name in enumerate(t.part_names)}
    p = _Params(rig, 0.7, 0.0, np.zeros(3), 0.0)
    with torch.no_grad():
        p.rot[1:] = crouch(rig)[1:]
        before = p.pose(rig).numpy()
        for axis, deg in (("x", 30.0), ("x", -30.0), ("z", 12.0)):
            after = p.tilted(rig, axis, deg).pose(rig).numpy()
            moved = 1000 * np.linalg.norm(after - before, axis=1)
            for name in ("head", "foot.L", "foot.R", "shin.L", "shin.R"):
                assert moved[part[name]].mean() < 25.0, (axis, deg, name, moved[part[name]].mean())
            assert moved[part["hips"]].mean() > 8.0  # the hips themselves turned


def test_the_fit_that_holds_the_spine_costs_its_bends_alone_more():
    """A posed body is fitted once more with the spine held (a squat's fit had tipped the pelvis
    forward and bent the spine back): there a turn of a spine bone costs SPINE_HELD, and every
    other joint's turn costs what it costs in the free fit."""
    import torch

    from nit_addon import fitting
    from nit_addon.fitting import _Params, load_rig

    rig = load_rig()
    free, held = _Params(rig, 0.0, 0.0, np.zeros(3), 0.0), _Params(rig, 0.0, 0.0, np.zeros(3), 0.0)
    held.spine_held = True
    cost = {}
    for bone in ("spine03", "upperleg01.L", "neck01", "lowerleg01.R"):
        for name, p in (("free", free), ("held", held)):
            with torch.no_grad():
                p.rot.zero_()
                p.rot[rig.bone(bone), 0] = 0.5
                cost[bone, name] = float(p.regulariser(rig))
    assert cost["spine03", "held"] == pytest.approx(0.25 * fitting.SPINE_HELD, rel=1e-5)
    assert cost["spine03", "held"] > 50 * cost["spine03", "free"]
    for bone in ("upperleg01.L", "neck01", "lowerleg01.R"):
        assert cost[bone, "held"] == cost[bone, "free"]


def test_a_sequence_registers_on_its_most_standing_frame(samples):
    """A foreign pose sequence not registered yet is registered on the frame nearest a rest
    pose, of a few spread over it: here the walk's frame, not the crouch before it."""
    from nit_addon.api import _standing_frame
    from nit_addon.fitting import standing

    mesh = coarse(seed=11)  # a topology no other test registers

    crouched, walk = placed(mesh.apply(crouching_body())), placed(mesh.apply(samples["walk"][3]))
    assert standing(walk, mesh.faces) > standing(crouched, mesh.faces)
    frames = np.stack([crouched, crouched, walk])
    assert np.array_equal(_standing_frame(frames, mesh.faces), walk)


def test_one_call_with_both_on_one_mesh_registers_the_standing_one(samples):
    """Pose source and identity on one new mesh, the source crouched: the mesh is registered on
    the identity, which stands (the same registration as registering it alone)."""
    mesh = coarse(seed=12)  # a topology no other test registers
    crouched = placed(mesh.apply(crouching_body()))
    ident = mesh.apply(samples["rest"]["Bruno"])
    kw = {"finetune_steps": 0, "refine": False}
    nit.transfer(crouched, ident, pose_faces=mesh.faces, identity_faces=mesh.faces, **kw)
    cached = nit.registration_for(crouched, mesh.faces)
    alone = nit.register(ident, mesh.faces)
    assert np.array_equal(cached.read(ident), alone.read(ident))  # the fit is exactly repeatable


def test_a_topology_first_seen_posed_is_registered_again_once_on_a_standing_body(samples):
    """A session whose first mesh of a topology is a crouch: the next standing body of it is
    registered (a squat's correspondence read every later pose 2.2 times worse on anny's meshes),
    and from then on the topology is registered once and for all, posed or not."""
    from nit_addon.fitting import standing

    mesh = coarse(seed=13)  # a topology no other test registers
    crouched = placed(mesh.apply(crouching_body()))
    rest = placed(mesh.apply(samples["rest"]["Bruno"]))
    assert standing(crouched, mesh.faces) < nit.api.POSED_BELOW
    assert standing(rest, mesh.faces) >= nit.api.STANDING_FROM
    posed = nit.registration_for(crouched, mesh.faces)
    assert nit.registration_for(crouched, mesh.faces) is posed  # posed again: no new fit
    standing_reg = nit.registration_for(rest, mesh.faces)
    assert standing_reg is not posed
    truth = placed(samples["rest"]["Bruno"])
    err = [
        1000 * np.linalg.norm(r.read(rest) - truth, axis=1).mean() for r in (posed, standing_reg)
    ]
    assert err[1] < err[0], err
    walk = placed(mesh.apply(samples["walk"][3]))
    for later in (crouched, walk, rest):
        assert nit.registration_for(later, mesh.faces) is standing_reg


def test_a_dressed_character_registers_with_its_hands_on_their_sides(samples):
    """A garment layer (a jacket and a backpack, ExtAnny's displacement, on the body at rest) on a
    mesh of another topology: the fit of each left/right labelling is judged on the whole body, so
    the arms are not crossed over with the hands told left for right (305 mm read-back on an
    ExtAnny dressed body before that judge)."""
    from nit_addon.lab.synth import garment_displacement
    from nit_addon.template import load_template

    t = load_template()
    rest = np.asarray(samples["rest"]["Chloe"], np.float64)
    dressed = rest + garment_displacement(rest, ("backpack", "jacket"), t)
    mesh = coarse(seed=21)  # a topology no other test registers
    foreign = placed(mesh.apply(dressed))
    reg = nit.register(foreign, mesh.faces)
    err = 1000 * np.linalg.norm(reg.read(foreign) - placed(dressed), axis=1)
    assert np.median(err) < 10.0, np.median(err)
    for hand in ("hand.L", "hand.R"):
        assert err[t.part_labels == t.part_names.index(hand)].mean() < 40.0, hand


def test_a_box_is_refused():
    import trimesh

    box = trimesh.creation.box((0.5, 0.35, 1.7)).subdivide().subdivide().subdivide().subdivide()
    with pytest.raises(nit.RegistrationError, match=r"no human body fits this mesh: .* mm"):
        nit.register(np.asarray(box.vertices), box.faces)


@pytest.mark.parametrize(
    "verts, faces, message",
    [
        (np.random.default_rng(0).random((50, 3)), np.array([[0, 1, 2]]), "300 to 200,000"),
        (np.full((400, 3), np.nan), np.array([[0, 1, 2]]), "NaN"),
        (np.random.default_rng(0).random((400, 3)) * 170, np.array([[0, 1, 2]]), "centimetres"),
        (np.random.default_rng(0).random((400, 3)), np.array([[0, 1, 999]]), "indices"),
    ],
)
def test_bad_meshes_are_refused_before_any_work(verts, faces, message):
    with pytest.raises(ValueError, match=message):
        nit.register(verts, faces)


def test_quads_are_triangulated():
    from nit_addon.registration import triangles

    tri = triangles(np.array([[0, 1, 2, 3]]), 4)
    assert tri.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert triangles([[0, 1, 2], [0, 2, 3, 4]], 5).shape == (3, 3)


def test_cli_register_and_transfer(registration, chloe_foreign, mesh, samples, tmp_path):
    from nit_addon.cli import main

    ident = nit.write_mesh(tmp_path / "chloe.obj", chloe_foreign, mesh.faces)
    pose = nit.write_mesh(tmp_path / "walk.obj", samples["walk"][4])
    reg = registration.save(tmp_path / "chloe_reg.npz")
    out = tmp_path / "out.obj"
    argv = ["transfer", "--pose", str(pose), "--identity", str(ident), "-o", str(out)]
    assert main([*argv, "--identity-registration", str(reg), "--finetune-steps", "0"]) == 0
    verts, faces = nit.read_mesh(out)
    assert verts.shape == (mesh.n_vertices, 3)
    assert np.array_equal(faces, mesh.faces)
