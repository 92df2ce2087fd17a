"""MPFB characters as MPFB makes them: the real MPFB 2.0.17 extension installed beside NIT in the
bpy wheel, its humans made, rigged, posed and edited by MPFB's own operators, and transferred,
retargeted and morphed by NIT's. Skipped, with the reason, where ../shared/clients has no MPFB.

Set NIT_MPFB_PICTURE=path.png to keep a render of the default human's transfer (the README's)."""

from __future__ import annotations

import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from kit import ROOT  # noqa: E402

MPFB_ZIP = ROOT.parent / "shared" / "clients" / "mpfb-2.0.17.zip"
RIG_ARMS = {  # each standard rig's left upper arm
    "default": "upperarm01.L",
    "game_engine": "upperarm_l",
    "mixamo": "mixamorig:LeftArm",
    "cmu_mb": "LeftArm",
}


@pytest.fixture(scope="session")
def mpfb(addon):
    if not MPFB_ZIP.is_file():
        pytest.skip(f"MPFB is not here ({MPFB_ZIP} is missing): the MPFB tests need its zip")
    r = bpy.ops.extensions.package_install_files(
        filepath=str(MPFB_ZIP), repo="user_default", enable_on_install=True
    )
    assert r == {"FINISHED"} and hasattr(bpy.ops.mpfb, "create_human")


@pytest.fixture
def empty(mpfb, core):
    bpy.ops.wm.read_homefile(use_empty=True)
    return core


def human(name: str, x: float = 0.0, rig: str | None = None, **phenotype):
    """A default MPFB human (with its helper mask), moved to x, optionally rigged with one of
    MPFB's standard rigs, with its macro phenotype edited through MPFB's own modelling panel."""
    bpy.ops.mpfb.create_human()
    obj = bpy.context.active_object
    obj.name = name
    for key, value in phenotype.items():  # MPFB's modelling sliders, applied by MPFB
        setattr(bpy.context.scene, f"mpfb_macropanel_{key}", value)
    if rig is not None:
        bpy.context.scene.MPFB_ADR_standard_rig = rig
        bpy.context.view_layer.objects.active = obj
        assert bpy.ops.mpfb.add_standard_rig() == {"FINISHED"}
        obj.parent.location.x = x
    else:
        obj.location.x = x
    bpy.context.view_layer.update()
    return obj


def raise_arm(obj, bone: str, frames=((1, 0.0), (3, 1.0))):
    """Key the rig's bone from where it hangs (0) to pointing up over the head (1), by bones."""
    from mathutils import Matrix, Quaternion, Vector

    rig = obj.parent
    pb = rig.pose.bones[bone]
    pb.rotation_mode = "QUATERNION"
    rest = pb.bone.matrix_local.copy()
    down = (rest.to_3x3() @ Vector((0.0, 1.0, 0.0))).normalized()
    full = down.rotation_difference(Vector((0.25, 0.0, 1.0)).normalized())
    for frame, amount in frames:
        turn = Quaternion().slerp(full, amount).to_matrix().to_4x4()
        head = rest.translation
        pb.matrix = Matrix.Translation(head) @ turn @ Matrix.Translation(-head) @ rest
        bpy.context.view_layer.update()
        pb.keyframe_insert("rotation_quaternion", frame=frame)


def full_world(obj) -> np.ndarray:
    """The evaluated world mesh with hiding modifiers off: every base-mesh vertex."""
    masks = [m for m in obj.modifiers if m.type == "MASK" and m.show_viewport]
    for m in masks:
        m.show_viewport = False
    try:
        dg = bpy.context.evaluated_depsgraph_get()
        ev = obj.evaluated_get(dg)
        me = ev.to_mesh()
        co = np.empty(3 * len(me.vertices), dtype=np.float32)
        me.vertices.foreach_get("co", co)
        ev.to_mesh_clear()
        m = np.array(ev.matrix_world, dtype=np.float64)
    finally:
        for mod in masks:
            mod.show_viewport = True
    return co.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3]


def parts(core, world: np.ndarray) -> dict[str, np.ndarray]:
    """The template body's parts of a 19,158-vertex world mesh."""
    _, _, t = core
    body = world[t.base_mesh_vertex_indices]
    return {n: body[t.part_labels == k] for k, n in enumerate(t.part_names)}


def stature(core, world) -> float:
    """Top of the head to the soles: height whatever the arms do."""
    p = parts(core, world)
    return float(p["head"][:, 2].max() - min(p["foot.L"][:, 2].min(), p["foot.R"][:, 2].min()))


def arm_up(core, world) -> bool:
    p = parts(core, world)
    return bool(p["hand.L"][:, 2].mean() > p["head"][:, 2].max())


def check_result(core, result, identity, masked_count: int):
    """The result keeps the identity's mesh and its MPFB set-up, and has its height."""
    world = full_world(result)
    assert world.shape == (19158, 3) and np.isfinite(world).all()
    assert [m.type for m in result.modifiers] == ["MASK"]  # the rig's Armature is not copied
    assert len(result.evaluated_get(bpy.context.evaluated_depsgraph_get()).data.vertices) == (
        masked_count
    )
    keys = [k.name for k in result.data.shape_keys.key_blocks]
    own = [k.name for k in identity.data.shape_keys.key_blocks]
    assert keys[: len(own)] == own  # MPFB's own shape keys, left as they were
    for k in own:
        assert (
            result.data.shape_keys.key_blocks[k].value
            == identity.data.shape_keys.key_blocks[k].value
        )
    assert result.data.uv_layers.keys() == identity.data.uv_layers.keys()
    ratio = stature(core, world) / stature(core, full_world(identity))
    assert 0.9 < ratio < 1.1, ratio
    return world


def test_a_default_human_masked_and_rigged_transfers_retargets_and_morphs(empty, tmp_path):
    core = empty
    source = human("Source", x=0.0, rig="default")
    raise_arm(source, RIG_ARMS["default"])
    identity = human("Tall", x=-1.2, rig="default", height=0.95, weight=0.8, gender=0.0)
    other = human("Short", x=-2.4, height=0.1, gender=1.0)
    masked = len(identity.evaluated_get(bpy.context.evaluated_depsgraph_get()).data.vertices)
    assert masked == 13380  # what MPFB shows: its helpers hidden
    scene = bpy.context.scene
    scene.frame_set(3)
    assert arm_up(core, full_world(source)) and not arm_up(core, full_world(identity))

    r = bpy.ops.nit.transfer_identity(
        pose_object="Source", identity_object="Tall", placement="BESIDE"
    )
    assert r == {"FINISHED"}
    result = bpy.data.objects["Tall in Source"]
    world = check_result(core, result, identity, masked)
    assert arm_up(core, world)  # the limbs follow the source's raised arm

    r = bpy.ops.nit.retarget_animation(
        pose_object="Source", identity_object="Tall", frame_start=1, frame_end=3
    )
    assert r == {"FINISHED"}
    clip = bpy.data.objects["Tall in Source.001"]
    assert len(clip.data.shape_keys.key_blocks) == len(identity.data.shape_keys.key_blocks) + 3
    scene.frame_set(1)
    assert not arm_up(core, check_result(core, clip, identity, masked))
    scene.frame_set(3)
    assert arm_up(core, check_result(core, clip, identity, masked))

    r = bpy.ops.nit.morph_identity(
        identity_a="Tall", identity_b="Short", pose_object="Source", samples=3
    )
    assert r == {"FINISHED"}
    morph = bpy.data.objects["Tall to Short in Source"]
    morph["nit_morph"] = 0.0
    morph.data.shape_keys.update_tag()
    check_result(core, morph, identity, masked)
    morph["nit_morph"] = 1.0
    morph.data.shape_keys.update_tag()
    bpy.context.view_layer.update()
    ratio = stature(core, full_world(morph)) / stature(core, full_world(other))
    assert 0.9 < ratio < 1.1, ratio
    picture = os.environ.get("NIT_MPFB_PICTURE")
    if picture:
        render(picture, [identity, source, result])


@pytest.mark.parametrize("rig", sorted(RIG_ARMS))
def test_every_standard_rig_with_weights_poses_the_source(empty, rig):
    core = empty
    source = human("Source", rig=rig)
    raise_arm(source, RIG_ARMS[rig], frames=((1, 1.0),))
    identity = human("Identity", x=-1.2, rig=rig, weight=0.9)
    bpy.context.scene.frame_set(1)
    r = bpy.ops.nit.transfer_identity(
        pose_object="Source", identity_object="Identity", finetune_steps=0
    )
    assert r == {"FINISHED"}
    world = check_result(core, bpy.data.objects["Identity in Source"], identity, 13380)
    assert arm_up(core, world)


def test_a_random_human_is_an_identity(empty):
    core = empty
    source = human("Source", rig="default")
    raise_arm(source, RIG_ARMS["default"], frames=((1, 1.0),))
    # MPFB draws a new seed each time by default; seed 1 is a young adult male. (A drawn baby's
    # arms cannot reach above its head, which is what the test asks of the raised arm.)
    bpy.context.scene.MPFB_RAND_seed = 1
    bpy.ops.mpfb.create_random_human()
    identity = next(o for o in bpy.data.objects if o.type == "MESH" and o.name not in ("Source",))
    bpy.context.scene.frame_set(1)
    r = bpy.ops.nit.transfer_identity(
        pose_object="Source", identity_object=identity.name, finetune_steps=0, refine=False
    )
    assert r == {"FINISHED"}
    result = bpy.data.objects[f"{identity.name} in Source"]
    world = full_world(result)
    assert world.shape == (len(identity.data.vertices), 3) == (19158, 3)
    assert arm_up(core, world)
    assert 0.9 < stature(core, world) / stature(core, full_world(identity)) < 1.1


def test_mpfbs_walk_cycle_through_its_ik_is_retargeted(empty):
    """MPFB's own walk cycle (anny's copy), keyed on MPFB's default rig through MPFB's IK helpers:
    poses no training or validation set holds (issue 15 keeps them for held-out checks), whose IK
    turns the feet about the vertical and the forearms about their length. A frame of it,
    transferred by the operator onto a taller human at rest, comes within 15 mm of that human
    posed by the same bone turns (frame 20: 12.1 mm measured, the worst on the feet and shins; one
    pass 12.5; before the turn corrector was kept to the range it was fitted on, 2026-12-24,
    29.3)."""
    from nit_addon.geometry import mean_vertex_error_mm
    from nit_addon.lab.mpfb_poses import deforming, key_walk_cycle, local_turns

    core = empty
    _, _, t = core
    walker = human("Walker", rig="default_no_toes")
    bones = deforming(walker.parent)
    bpy.context.view_layer.objects.active = walker.parent
    assert bpy.ops.mpfb.add_helpers() == {"FINISHED"}
    assert key_walk_cycle(walker.parent)[:3] == [0, 5, 10]
    build = {"height": 0.65, "weight": 0.6, "gender": 0.0}
    human("Tall", x=-1.2, **build)
    truth = human("Truth", x=-2.4, rig="default_no_toes", **build)
    bpy.context.scene.frame_set(20)
    for name, turn in local_turns(walker.parent, bones).items():  # the walker's turns, as FK
        pb = truth.parent.pose.bones[name]
        pb.rotation_mode = "XYZ"
        pb.rotation_euler = turn
    bpy.context.view_layer.update()
    r = bpy.ops.nit.transfer_identity(pose_object="Walker", identity_object="Tall")
    assert r == {"FINISHED"}
    body = t.base_mesh_vertex_indices
    result = full_world(bpy.data.objects["Tall in Walker"])[body]
    err = float(mean_vertex_error_mm(result, full_world(truth)[body]))
    assert err < 15.0, err


def test_a_human_whose_helpers_were_deleted_is_named(empty):
    import bmesh

    human("Source")
    pruned = human("Pruned", x=-1.2)
    helpers = pruned.vertex_groups["HelperGeometry"].index
    bm = bmesh.new()
    bm.from_mesh(pruned.data)
    layer = bm.verts.layers.deform.verify()
    bmesh.ops.delete(bm, geom=[v for v in bm.verts if helpers in v[layer]], context="VERTS")
    bm.to_mesh(pruned.data)
    bm.free()
    before = set(bpy.data.objects.keys())
    with pytest.raises(
        RuntimeError, match="MPFB human with 1[0-9],[0-9]{3} of its base mesh's 19,158"
    ):
        bpy.ops.nit.transfer_identity(pose_object="Source", identity_object="Pruned")
    assert set(bpy.data.objects.keys()) == before


def render(path: str, objects) -> None:
    """A small Cycles render of the objects, side by side, from the front."""
    scene = bpy.context.scene
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.location = (0.15, -6.6, 0.9)
    cam.rotation_euler = (np.radians(88.0), 0.0, 0.0)
    cam.data.lens = 33
    scene.collection.objects.link(cam)
    scene.camera = cam
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.rotation_euler = (np.radians(50), np.radians(10), np.radians(-30))
    sun.data.energy = 3.0
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("World")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.6, 0.65, 0.7, 1)
    scene.world = world
    for o in bpy.data.objects:
        if o.type in ("MESH", "ARMATURE"):
            o.hide_render = o not in objects
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 16
    scene.render.resolution_x, scene.render.resolution_y = 960, 540
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
