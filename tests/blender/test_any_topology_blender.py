"""Issue 14 in the bpy wheel: a character on another mesh topology made in Blender (a decimated
copy of a bundled character, with UVs) is registered once, transferred and retargeted through the
operators; its results keep its vertex count and UVs."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
from kit import body, evaluated_world  # noqa: E402


def decimated_copy(addon, name, verts, faces, ratio=0.3):
    obj = body(addon, name, verts, faces)
    bpy.context.view_layer.objects.active = obj
    obj.data.uv_layers.new(name="UVMap")
    mod = obj.modifiers.new("Decimate", "DECIMATE")
    mod.ratio = ratio
    bpy.ops.object.modifier_apply(modifier=mod.name)
    return obj


def test_foreign_identity_through_the_operators(scene, addon, core):
    nit, s, t = core
    ident = decimated_copy(addon, "Lowpoly", s["rest"]["Chloe"], t.faces)
    n = len(ident.data.vertices)
    assert n not in nit.ACCEPTED_VERTEX_COUNTS and n > 2000
    walk = body(addon, "Walker", s["walk"][5], t.faces)
    r = bpy.ops.nit.register_mesh(object_name="Lowpoly")
    assert r == {"FINISHED"}
    assert "nit_registration" in ident.data
    r = bpy.ops.nit.transfer_identity(
        pose_object="Walker", identity_object="Lowpoly", finetune_steps=0, refine=False
    )
    assert r == {"FINISHED"}
    out = bpy.data.objects["Lowpoly in Walker"]
    assert len(out.data.vertices) == n
    assert "UVMap" in out.data.uv_layers
    got = evaluated_world(out)
    # on the walker's floor, in its pose: the decimated mesh's vertices near the template result
    want = nit.transfer(s["walk"][5], s["rest"]["Chloe"], finetune_steps=0, refine=False)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(want).query(got)
    assert np.median(d) < 0.02, np.median(d)
    assert abs(got[:, 2].min() - s["walk"][5][:, 2].min()) < 1e-3
    # morphed from the foreign character to a template one: its slider's bodies on its own mesh
    body(addon, "Bruno", s["rest"]["Bruno"], t.faces)
    r = bpy.ops.nit.morph_identity(
        identity_a="Lowpoly", identity_b="Bruno", pose_object="Walker", samples=3
    )
    assert r == {"FINISHED"}
    morph = bpy.data.objects["Lowpoly to Bruno in Walker"]
    assert len(morph.data.vertices) == n and "UVMap" in morph.data.uv_layers
    keys = [k for k in morph.data.shape_keys.key_blocks if k.name.startswith("NIT morph")]
    assert len(keys) == 3
    # retargeted: a shape key per frame on the foreign mesh
    del walk
    r = bpy.ops.nit.retarget_animation(
        pose_object="Walker", identity_object="Lowpoly", frame_start=1, frame_end=2
    )
    assert r == {"FINISHED"}
    anim = bpy.data.objects["Lowpoly in Walker.001"]
    assert len(anim.data.vertices) == n and "UVMap" in anim.data.uv_layers


def test_registration_job_is_cancelled_with_nothing_kept(scene, addon, core):
    """The Register button's fit runs in a thread (the modal operator watches it); Esc stops the
    real fit at its next progress report, and nothing is stored on the mesh."""
    import importlib
    import time

    nit, s, t = core
    progress = importlib.import_module(addon.__name__ + ".blender.progress")
    inputs = importlib.import_module(addon.__name__ + ".blender.inputs")
    obj = decimated_copy(addon, "Lowpoly", s["rest"]["Chloe"], t.faces)
    world, tris, reg = inputs.registration_input(obj, bpy.context.evaluated_depsgraph_get(), "m")
    assert reg is None
    job = progress.Job(lambda p: inputs.fit_registration("Lowpoly", world, tris, "m", p)).start()
    t0 = time.perf_counter()
    while job.fraction == 0.0 and job.running:
        time.sleep(0.05)
    job.cancel()
    assert not job.running and time.perf_counter() - t0 < 15.0
    assert isinstance(job.error, progress.Cancelled) and job.result is None
    assert "nit_registration" not in obj.data


def test_a_rigged_foreign_mesh_registers_at_rest(scene, addon, core):
    """A foreign character driven by an armature, posed with its left arm raised over its head:
    the registration reads it with the armature at rest (put back after), so the fit sees the
    body standing, and the posed mesh is then read through it with the arm up."""
    nit, s, t = core
    obj = decimated_copy(addon, "Rigged", s["rest"]["Chloe"], t.faces)
    co = np.array([v.co[:] for v in obj.data.vertices])
    shoulder = np.array([0.17, co[:, 1].mean(), co[:, 2].max() - 0.3])
    arm = bpy.data.armatures.new("Rig")
    rig = bpy.data.objects.new("Rig", arm)
    bpy.context.scene.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    for name, head, tail in (
        ("body", (0, 0, co[:, 2].min()), (0, 0, shoulder[2])),
        ("arm", tuple(shoulder), tuple(shoulder + [0.3, 0, -0.25])),
    ):
        b = arm.edit_bones.new(name)
        b.head, b.tail = head, tail
    bpy.ops.object.mode_set(mode="OBJECT")
    on_arm = co[:, 0] > shoulder[0]
    for name, members in (("body", ~on_arm), ("arm", on_arm)):
        vg = obj.vertex_groups.new(name=name)
        vg.add([int(i) for i in np.flatnonzero(members)], 1.0, "REPLACE")
    obj.modifiers.new("Armature", "ARMATURE").object = rig
    from mathutils import Matrix, Vector

    pb = rig.pose.bones["arm"]
    rest = pb.bone.matrix_local.copy()
    down = (rest.to_3x3() @ Vector((0.0, 1.0, 0.0))).normalized()
    turn = down.rotation_difference(Vector((0.2, 0.0, 1.0)).normalized()).to_matrix().to_4x4()
    head = rest.translation.copy()
    pb.matrix = Matrix.Translation(head) @ turn @ Matrix.Translation(-head) @ rest  # raised
    bpy.context.view_layer.update()
    posed = evaluated_world(obj)
    assert posed[on_arm, 2].max() > co[:, 2].max()  # the hand is above the head
    r = bpy.ops.nit.register_mesh(object_name="Rigged")
    assert r == {"FINISHED"}
    assert arm.pose_position == "POSE"
    inputs = __import__(addon.__name__ + ".blender.inputs", fromlist=["stored_registration"])
    reg = inputs.stored_registration(obj)
    assert reg.body_residual_mm < 8.0, reg.body_residual_mm  # the standing body's fit
    read = reg.read(posed)  # the posed mesh through it: the left hand over the head
    left_hand = read[:, 0] > 0.45 * read[:, 0].max()
    assert read[left_hand, 2].max() > read[~left_hand, 2].max() - 0.05


def test_batch_script_takes_a_foreign_identity(scene, addon, core, tmp_path):
    """nit_batch.py with a registered foreign identity in the .blend: the result is its own mesh
    (vertex count and UVs) and plays the core's frames through the stored registration."""
    import importlib
    import os
    import subprocess
    import sys

    from kit import ROOT
    from test_blender import keyed_pose_source

    nit, s, t = core
    keyed_pose_source(addon, s, t, 2, location=(1.0, 0.0, 0.0))
    ident = decimated_copy(addon, "Lowpoly", s["rest"]["Chloe"], t.faces)
    n, world = len(ident.data.vertices), evaluated_world(ident)
    assert bpy.ops.nit.register_mesh(object_name="Lowpoly") == {"FINISHED"}
    stored = importlib.import_module(addon.__name__ + ".blender.inputs").stored_registration(ident)
    reg = nit.load_registration(stored.to_bytes())  # the extension's copy of the core is another
    src, out = tmp_path / "in.blend", tmp_path / "out.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    cmd = [sys.executable, str(ROOT / "nit_batch.py"), str(src), "--pose-object", "Walker"]
    cmd += ["--identity-object", "Lowpoly", "--frames", "1-2", "--finetune", "none", "-o", str(out)]
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path))
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    want = nit.transfer_sequence(
        s["walk"][:2] + np.float32([1.0, 0.0, 0.0]), world, identity_faces=reg, finetune="none"
    )
    bpy.ops.wm.open_mainfile(filepath=str(out))
    res = bpy.data.objects["Lowpoly in Walker"]
    assert len(res.data.vertices) == n and "UVMap" in res.data.uv_layers
    for k, f in enumerate((1, 2)):
        bpy.context.scene.frame_set(f)
        assert np.abs(evaluated_world(res) - want[k]).max() < 1e-4, f


def test_an_animated_foreign_mesh_registers_on_its_most_standing_frame(scene, addon, core):
    """A foreign mesh animated by shape keys (as a mesh cache plays), crouched on the frame the
    scene is on and standing later: the Register button fits the standing frame (a crouch's
    correspondence reads every later pose worse), and the scene stays on its frame."""
    import sys

    from kit import ROOT

    sys.path.insert(0, str(ROOT / "tests" / "core"))
    from core_kit import crouching_body

    from nit_addon.lab.remesh import coarse

    nit, s, t = core
    mesh = coarse(seed=21)
    crouched, standing = mesh.apply(crouching_body()), mesh.apply(s["rest"]["Ada"])
    obj = body(addon, "Cached", crouched, mesh.faces)
    obj.shape_key_add(name="Basis", from_mix=False)
    kb = obj.shape_key_add(name="stand", from_mix=False)
    kb.data.foreach_set("co", standing.astype(np.float32).ravel())
    for f, v in ((1, 0.0), (19, 0.0), (20, 1.0)):  # a cut at 20, not a blend of the two bodies
        kb.value = v
        kb.keyframe_insert("value", frame=f)
    scene.frame_start, scene.frame_end = 1, 20
    scene.frame_set(1)
    assert np.abs(evaluated_world(obj) - crouched).max() < 1e-5
    assert nit.most_standing([crouched, standing], mesh.faces) == 1
    assert bpy.ops.nit.register_mesh(object_name="Cached") == {"FINISHED"}
    assert scene.frame_current == 1
    inputs = __import__(addon.__name__ + ".blender.inputs", fromlist=["stored_registration"])
    stored = nit.load_registration(inputs.stored_registration(obj).to_bytes())
    scene.frame_set(20)
    as_read = evaluated_world(obj)  # float32 in Blender: the fit's input exactly
    scene.frame_set(1)
    on_standing = nit.load_registration(nit.register(as_read, stored.faces).to_bytes())
    # the fit is exactly repeatable: the same registration as fitting the standing frame alone
    assert np.array_equal(stored.read(crouched), on_standing.read(crouched))
