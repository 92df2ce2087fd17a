"""The extension in real Blender (the bpy 5.0.1 wheel): built into a zip with Blender's own tool,
installed into a throw-away user folder, enabled, and every operator run on real template bodies.
Results are checked numerically against nit_addon; no part of bpy is mocked."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from kit import ADDON, ROOT, body, evaluated_world  # noqa: E402


@pytest.fixture
def plays():
    """``plays(obj, want, frames)``: the object, evaluated at each scene frame, is the core's
    (T, V, 3) world-space frames to 0.1 mm (float32 round trips)."""

    def check(obj, want, frames):
        for k, f in enumerate(frames):
            bpy.context.scene.frame_set(f)
            assert np.abs(evaluated_world(obj) - want[k]).max() < 1e-4, f"frame {f}"

    return check


def rot_z(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


# --- the package --------------------------------------------------------------------------------


def test_zip_carries_the_assets_and_not_the_repository(zip_path):
    names = zipfile.ZipFile(zip_path).namelist()
    for need in (
        "blender_manifest.toml",
        "__init__.py",
        "nit_addon/assets/nit_weights.safetensors",
        "nit_addon/assets/template.npz",
        "nit_addon/assets/turn_corrector.npz",
        "operators/retarget.py",
        "blender/outputs.py",
        "LICENSE",
        "panels/__init__.py",
        "nit_batch.py",
    ):
        assert need in names
    assert not [
        n for n in names if n.startswith(("tests/", "data/", "runs/", ".venv/", "docs/", ".git"))
    ]
    # run time only: no offline tool (synthesis, training, evaluation) ships
    assert not [n for n in names if n.startswith("nit_addon/lab/")]
    assert zip_path.stat().st_size < 9_000_000  # recorded in the README: about 8.9 MB


def _object_menu_entries() -> list[str]:
    return [f.__module__ for f in bpy.types.VIEW3D_MT_object._dyn_ui_initialize()]


def test_enable_disable_enable_leaves_no_leftovers(addon):
    for _ in range(2):
        bpy.ops.preferences.addon_disable(module=ADDON)
        assert not hasattr(bpy.types.Scene, "nit")
        assert not hasattr(bpy.types, "NIT_OT_transfer_identity")
        assert not hasattr(bpy.types, "NIT_PT_sidebar")
        assert not hasattr(bpy.types, "NIT_MT_object")
        assert f"{ADDON}.panels" not in _object_menu_entries()
        bpy.ops.preferences.addon_enable(module=ADDON)
        assert hasattr(bpy.types.Scene, "nit")
        assert hasattr(bpy.types, "NIT_OT_retarget_animation")
        assert hasattr(bpy.types, "NIT_PT_animation") and hasattr(bpy.types, "NIT_PT_morph")
        assert _object_menu_entries().count(f"{ADDON}.panels") == 1  # Object > NIT, once
        assert bpy.context.preferences.addons[ADDON].preferences.finetune_steps == 50


def test_operators_are_greyed_with_a_reason_where_they_cannot_run(scene, addon, core):
    """poll() with its message, as F3 search and the Object menu show it."""
    _, s, t = core
    assert not bpy.ops.nit.transfer_identity.poll()
    with pytest.raises(RuntimeError, match="NIT needs 2 mesh objects in the scene"):
        bpy.ops.nit.transfer_identity()
    body(addon, "Ada", s["walk"][0], t.faces)
    body(addon, "Bruno", s["rest"]["Bruno"], t.faces)
    assert bpy.ops.nit.transfer_identity.poll() and bpy.ops.nit.retarget_animation.poll()
    with pytest.raises(RuntimeError, match="NIT needs 3 mesh objects"):
        bpy.ops.nit.morph_identity()
    assert bpy.ops.nit.install_dependencies.poll()


def test_redo_never_runs_a_bake_again(addon):
    """F9 (Adjust Last Operation) would re-run a whole retarget: the operator does not offer it."""
    assert "REGISTER" not in bpy.types.NIT_OT_retarget_animation.bl_options
    assert "UNDO" in bpy.types.NIT_OT_retarget_animation.bl_options


# --- transfer -----------------------------------------------------------------------------------


def test_transfer_matches_the_core_away_from_the_origin(scene, addon, core):
    nit, s, t = core
    pose_local = s["walk"][5]
    pose = body(addon, "Ada", pose_local, t.faces, location=(3.0, -2.0, 0.5))
    pose.rotation_euler = (0.0, 0.0, np.radians(40.0))
    ident = body(addon, "Bruno", s["rest"]["Bruno"], t.faces, location=(-1.0, 0.0, 0.0))
    ident.data.uv_layers.new(name="UVMap")
    ident.data.materials.append(bpy.data.materials.new("Skin"))
    ident.vertex_groups.new(name="head")
    n_before = len(bpy.data.objects)
    assert bpy.ops.nit.transfer_identity(pose_object="Ada", identity_object="Bruno") == {"FINISHED"}
    assert len(bpy.data.objects) == n_before + 1
    out = bpy.data.objects["Bruno in Ada"]
    keys = out.data.shape_keys.key_blocks
    assert [k.name for k in keys] == ["Basis", "NIT transfer"] and keys["NIT transfer"].value == 1.0
    assert np.allclose(np.array(out.matrix_world), np.array(pose.matrix_world))
    assert out.data.uv_layers.keys() == ["UVMap"] and out.data.materials[0].name == "Skin"
    assert "head" in out.vertex_groups
    pose_world = pose_local @ rot_z(40.0).T + np.array([3.0, -2.0, 0.5])
    # the operator's default (-1): one transfer's, refined without fine-tuning (issue 15)
    want = nit.transfer(pose_world.astype(np.float32), s["rest"]["Bruno"], finetune_steps=0)
    assert np.abs(evaluated_world(out) - want).max() < 1e-4  # metres: 0.1 mm, float32 round trips
    assert out["nit_finetune_steps"] == 0
    assert bpy.context.view_layer.objects.active == out


def test_the_result_can_stand_beside_the_source(scene, addon, core):
    nit, s, t = core
    body(addon, "Ada", s["walk"][1], t.faces, location=(0.5, 0.0, 0.0))
    body(addon, "Bruno", s["rest"]["Bruno"], t.faces)
    r = bpy.ops.nit.transfer_identity(
        pose_object="Ada", identity_object="Bruno", finetune_steps=0, placement="BESIDE"
    )
    assert r == {"FINISHED"}
    got = evaluated_world(bpy.data.objects["Bruno in Ada"])
    want = nit.transfer(
        s["walk"][1] + np.float32([0.5, 0.0, 0.0]), s["rest"]["Bruno"], finetune_steps=0
    )
    shift = got - want
    assert np.abs(shift - shift.mean(0)).max() < 1e-4  # the same body, moved as a whole
    assert shift.mean(0)[0] > 0.8 and np.abs(shift.mean(0)[1:]).max() < 1e-6


def test_transfer_prior_method_needs_no_network(scene, addon, core):
    nit, s, t = core
    body(addon, "Ada", s["walk"][0], t.faces, location=(1.0, 0.0, 0.0))
    body(addon, "Chloe", s["rest"]["Chloe"], t.faces)
    assert bpy.ops.nit.transfer_identity(
        pose_object="Ada", identity_object="Chloe", method="PRIOR"
    ) == {"FINISHED"}
    want = nit.prior_transfer(s["walk"][0] + np.float32([1.0, 0.0, 0.0]), s["rest"]["Chloe"])
    assert np.abs(evaluated_world(bpy.data.objects["Chloe in Ada (prior)"]) - want).max() < 1e-4


def test_transfer_from_the_selection(scene, addon, core):
    _, s, t = core
    pose = body(addon, "Ada", s["walk"][2], t.faces)
    ident = body(addon, "Chloe", s["rest"]["Chloe"], t.faces)
    pose.select_set(True)
    ident.select_set(True)
    bpy.context.view_layer.objects.active = ident
    assert bpy.ops.nit.transfer_identity(finetune_steps=0) == {"FINISHED"}
    assert "Chloe in Ada" in bpy.data.objects


def test_makehuman_base_mesh_gets_all_its_vertices_back(scene, addon, core):
    nit, s, t = core
    rng = np.random.default_rng(0)
    ident_body = s["rest"]["Bruno"]
    base = np.zeros((19158, 3), dtype=np.float32)
    base[t.base_mesh_vertex_indices] = ident_body
    helpers = np.setdiff1d(np.arange(19158), t.base_mesh_vertex_indices)
    base[helpers] = ident_body[rng.integers(0, 13718, len(helpers))] + rng.normal(
        0, 0.01, (len(helpers), 3)
    )
    pose = body(addon, "Ada", s["walk"][4], t.faces)
    ident = body(addon, "MH", base, np.zeros((0, 3), dtype=np.int32))
    assert pose and ident
    assert bpy.ops.nit.transfer_identity(
        pose_object="Ada", identity_object="MH", finetune_steps=0
    ) == {"FINISHED"}
    got = evaluated_world(bpy.data.objects["MH in Ada"])
    assert got.shape == (19158, 3)
    want = nit.transfer(s["walk"][4], ident_body, finetune_steps=0)
    assert np.abs(got[t.base_mesh_vertex_indices] - want).max() < 1e-4
    assert np.isfinite(got).all()


# --- bad input: an error, and nothing made ------------------------------------------------------


def _refused(match: str, **kw) -> None:
    before = set(bpy.data.objects.keys()), set(bpy.data.meshes.keys())
    with pytest.raises(RuntimeError, match=match):
        bpy.ops.nit.transfer_identity(**kw)
    assert (set(bpy.data.objects.keys()), set(bpy.data.meshes.keys())) == before


def test_bad_inputs_are_refused_and_make_nothing(scene, addon, core):
    _, s, t = core
    body(addon, "Ada", s["walk"][0], t.faces)
    body(addon, "Bruno", s["rest"]["Bruno"], t.faces)
    bpy.ops.mesh.primitive_cube_add()
    bpy.context.active_object.name = "Cube"
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    scene.collection.objects.link(cam)
    _refused(
        "'Cube' has 8 vertices; NIT accepts 13,718", pose_object="Cube", identity_object="Bruno"
    )
    _refused("'Cam' is a camera, not a mesh", pose_object="Cam", identity_object="Bruno")
    arm = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
    scene.collection.objects.link(arm)
    _refused("'Rig' is an armature, not a mesh", pose_object="Rig", identity_object="Bruno")
    _refused("no object named 'Nobody'", pose_object="Nobody", identity_object="Bruno")
    _refused("both the pose source and the identity", pose_object="Bruno", identity_object="Bruno")
    big = body(addon, "Giant", s["rest"]["Chloe"], t.faces)
    big.scale = (100.0, 100.0, 100.0)
    _refused("centimetres", pose_object="Ada", identity_object="Giant")
    broken = body(addon, "Broken", s["rest"]["Chloe"], t.faces)
    # after creation: mesh.validate() would zero it
    broken.data.vertices[7].co = (
        float("nan"),
        0.0,
        0.0,
    )
    _refused("NaN", pose_object="Broken", identity_object="Bruno")
    hidden = body(addon, "Hidden", s["rest"]["Chloe"], t.faces)
    hidden.hide_viewport = True
    _refused("disabled in the viewport", pose_object="Hidden", identity_object="Bruno")
    sub = bpy.data.objects["Ada"].modifiers.new("Sub", "SUBSURF")
    sub.levels = 1
    _refused("after its modifiers", pose_object="Ada", identity_object="Bruno")


def test_a_corrupt_weights_file_is_reported_and_makes_nothing(scene, addon, core, tmp_path):
    _, s, t = core
    body(addon, "Ada", s["walk"][0], t.faces)
    body(addon, "Bruno", s["rest"]["Bruno"], t.faces)
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x00garbage" * 100)
    prefs = bpy.context.preferences.addons[ADDON].preferences
    prefs.weights_path = str(bad)
    try:
        _refused(
            "not a readable safetensors weights file.*Geometric prior",
            pose_object="Ada",
            identity_object="Bruno",
        )
    finally:
        prefs.weights_path = ""


def test_without_torch_and_scipy_the_network_is_refused_and_the_prior_works(
    zip_path, tmp_path, core
):
    """A fresh Blender process where torch and scipy cannot be imported (Blender as shipped has
    numpy only): the network is refused with what to do, creating nothing; the geometric prior runs,
    in one transfer and in a retarget, and gives the core's prior."""
    nit, s, _ = core
    out = tmp_path / "prior.npy"
    script = f"""
import os, sys
sys.modules["torch"] = None
sys.modules["scipy"] = None
os.environ["BLENDER_USER_RESOURCES"] = {str(tmp_path)!r}
import bpy
bpy.ops.extensions.package_install_files(
    filepath={str(zip_path)!r}, repo="user_default", enable_on_install=True
)
import numpy as np
z = np.load({str(ROOT / "nit_addon" / "assets" / "samples.npz")!r})
for name, verts in (("A", z["walk"][5]), ("B", z["rest_Bruno"])):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts.tolist(), [], [])
    bpy.context.scene.collection.objects.link(bpy.data.objects.new(name, me))
n = len(bpy.data.objects)
try:
    bpy.ops.nit.transfer_identity(pose_object="A", identity_object="B")
except RuntimeError as e:
    print("REPORT", e)
print("OBJECTS", len(bpy.data.objects) - n)
import importlib
c = importlib.import_module("bl_ext.user_default.nit.blender.dependencies")
print("MISSING", c.missing_dependencies(), c.missing_dependencies("PRIOR"))
r = bpy.ops.nit.transfer_identity(pose_object="A", identity_object="B", method="PRIOR")
assert r == {{"FINISHED"}}
obj = bpy.context.active_object
print("METHOD", obj["nit_method"], obj.name)
key = obj.data.shape_keys.key_blocks["NIT transfer"]
co = np.empty(3 * len(key.data), dtype=np.float32)
key.data.foreach_get("co", co)
np.save({str(out)!r}, co.reshape(-1, 3) + np.float32(obj.matrix_world.translation))
bpy.context.scene.frame_start, bpy.context.scene.frame_end = 1, 3
r = bpy.ops.nit.retarget_animation(pose_object="A", identity_object="B", method="PRIOR")
assert r == {{"FINISHED"}}
print("FRAMES", len(bpy.context.active_object.data.shape_keys.key_blocks) - 1)
print("TORCH", "torch" in {{k for k, v in sys.modules.items() if v is not None}})
"""
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    log = r.stdout + r.stderr
    assert "MISSING ['torch', 'scipy'] []" in r.stdout, log
    assert (
        "REPORT Error: NIT's network needs torch, scipy" in r.stdout
        and "Install Dependencies" in r.stdout
    ), log
    assert "Geometric prior" in r.stdout and "OBJECTS 0" in r.stdout, log
    assert (
        "METHOD PRIOR B in A (prior)" in r.stdout
        and "FRAMES 3" in r.stdout
        and "TORCH False" in r.stdout
    ), log
    assert "Traceback" not in log, log
    want = nit.prior_transfer(s["walk"][5], s["rest"]["Bruno"])
    assert np.abs(np.load(out) - want).max() < 1e-4  # 0.1 mm


def test_install_dependencies_does_nothing_when_torch_is_importable(addon):
    from importlib import import_module

    assert bpy.ops.nit.install_dependencies() == {"FINISHED"}
    assert not os.path.exists(import_module(f"{ADDON}.blender.site").site_folder())


def test_the_dependency_folder_is_per_python_and_goes_last_on_sys_path(addon):
    from importlib import import_module

    site = import_module(f"{ADDON}.blender.site")
    folder = site.site_folder(create=True)
    try:
        assert os.path.basename(folder) == f"py{sys.version_info.major}.{sys.version_info.minor}"
        site.add_site_to_path()
        assert sys.path[-1] == folder  # never in front of Blender's or other extensions' packages
    finally:
        site.remove_site_from_path()
        os.rmdir(folder)
    assert folder not in sys.path


def test_pip_into_a_target_folder_for_real(addon, tmp_path):
    """The installer's pip step, run for real on a small package (the one the network tests
    cost)."""
    from importlib import import_module

    deps = import_module(f"{ADDON}.operators.install")
    proc, constraints = deps.start_pip(str(tmp_path), ["six"], None)
    out = proc.communicate(timeout=300)[0]
    if proc.returncode and ("Could not" in out or "connection" in out.lower()):
        pytest.skip(f"no package index reachable: {out[-200:]}")
    assert proc.returncode == 0, out
    assert (tmp_path / "six.py").exists()
    if constraints:
        os.remove(constraints)


# --- retarget -----------------------------------------------------------------------------------


def keyed_pose_source(addon, s, t, n: int, location):
    """A pose source animated by shape keys, keyed frame by frame with keyframe_insert (the plain
    way)."""
    pose = body(addon, "Walker", s["walk"][0], t.faces, location=location)
    pose.shape_key_add(name="Basis", from_mix=False)
    for k in range(n):
        kb = pose.shape_key_add(name=f"f{k}", from_mix=False)
        kb.data.foreach_set("co", s["walk"][k].ravel())
        for f, v in ((k, 0.0), (k + 1, 1.0), (k + 2, 0.0)):
            kb.value = v
            kb.keyframe_insert("value", frame=f)
    return pose


def test_retarget_shape_key_animation_matches_the_core(scene, addon, core, plays):
    nit, s, t = core
    n = 6
    keyed_pose_source(addon, s, t, n, location=(2.0, 1.0, 0.0))
    body(addon, "Chloe", s["rest"]["Chloe"], t.faces)
    scene.frame_set(1)
    r = bpy.ops.nit.retarget_animation(
        pose_object="Walker", identity_object="Chloe", frame_start=1, frame_end=n
    )
    assert r == {"FINISHED"}
    assert scene.frame_current == 1
    out = bpy.data.objects["Chloe in Walker"]
    assert len(out.data.shape_keys.key_blocks) == n + 1
    want = nit.transfer_sequence(
        s["walk"][:n] + np.float32([2.0, 1.0, 0.0]), s["rest"]["Chloe"], finetune="identity"
    )
    plays(out, want, range(1, n + 1))


def test_retarget_an_armature_animation(scene, addon, core, plays):
    """A pose source deformed by an animated armature (one bone turning the whole body about Z and
    lifting it): the operator reads it through the depsgraph, frame by frame."""
    nit, s, t = core
    pose = body(addon, "Rigged", s["walk"][2], t.faces, location=(0.5, 0.0, 0.0))
    arm = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
    scene.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    bone = arm.data.edit_bones.new("root")
    bone.head, bone.tail = (0.0, 0.0, 0.0), (0.0, 0.0, 0.3)
    bpy.ops.object.mode_set(mode="OBJECT")
    group = pose.vertex_groups.new(name="root")
    group.add(list(range(13718)), 1.0, "REPLACE")
    pose.modifiers.new("Armature", "ARMATURE").object = arm
    pb = arm.pose.bones["root"]
    pb.rotation_mode = "XYZ"
    for f, angle, lift in ((1, 0.0, 0.0), (3, 60.0, 0.2)):
        pb.rotation_euler = (0.0, np.radians(angle), 0.0)  # the bone's Y axis is world Z
        pb.location = (0.0, lift, 0.0)
        pb.keyframe_insert("rotation_euler", frame=f)
        pb.keyframe_insert("location", frame=f)
    body(addon, "Bruno", s["rest"]["Bruno"], t.faces)
    frames = []
    for f in (1, 2, 3):
        scene.frame_set(f)
        frames.append(evaluated_world(pose))
    assert np.abs(frames[2] - frames[0]).max() > 0.2  # the rig moves the body
    r = bpy.ops.nit.retarget_animation(
        pose_object="Rigged", identity_object="Bruno", frame_start=1, frame_end=3, finetune="none"
    )
    assert r == {"FINISHED"}
    want = nit.transfer_sequence(
        np.stack(frames).astype(np.float32), s["rest"]["Bruno"], finetune="none"
    )
    out = bpy.data.objects["Bruno in Rigged"]
    plays(out, want, (1, 2, 3))


def test_retarget_to_a_pc2_cache(scene, addon, core, plays, tmp_path):
    nit, s, t = core
    n = 4
    keyed_pose_source(addon, s, t, n, location=(0.0, 0.0, 0.0))
    body(addon, "Bruno", s["rest"]["Bruno"], t.faces)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "shot.blend"))
    r = bpy.ops.nit.retarget_animation(
        pose_object="Walker",
        identity_object="Bruno",
        frame_start=1,
        frame_end=n,
        finetune="none",
        output="PC2",
    )
    assert r == {"FINISHED"}
    out = bpy.data.objects["Bruno in Walker"]
    assert out.modifiers[0].type == "MESH_CACHE"
    assert (tmp_path / "shot_nit" / "Bruno_in_Walker.pc2").stat().st_size == 32 + n * 13718 * 12
    want = nit.transfer_sequence(s["walk"][:n], s["rest"]["Bruno"], finetune="none")
    plays(out, want, range(1, n + 1))


def test_retarget_failure_part_way_leaves_nothing(scene, addon, core):
    """A frame that goes bad in the middle of the clip (a NaN keyed in at frame 3)."""
    _, s, t = core
    pose = keyed_pose_source(addon, s, t, 4, location=(0.0, 0.0, 0.0))
    bad = pose.data.shape_keys.key_blocks["f2"]
    co = np.array(s["walk"][2])
    co[100] = np.nan
    bad.data.foreach_set("co", co.ravel())
    body(addon, "Bruno", s["rest"]["Bruno"], t.faces)
    before = set(bpy.data.objects.keys()), set(bpy.data.meshes.keys()), set(bpy.data.actions.keys())
    with pytest.raises(RuntimeError, match="frame 3.*NaN"):
        bpy.ops.nit.retarget_animation(
            pose_object="Walker", identity_object="Bruno", frame_start=1, frame_end=4
        )
    assert (
        set(bpy.data.objects.keys()),
        set(bpy.data.meshes.keys()),
        set(bpy.data.actions.keys()),
    ) == before
    assert bpy.context.scene.frame_current == 1


# --- morph --------------------------------------------------------------------------------------


def test_morph_slider_decodes_between_the_identities(scene, addon, core):
    nit, s, t = core
    body(addon, "Ada", s["walk"][7], t.faces, location=(0.0, 1.0, 0.0))
    body(addon, "Bruno", s["rest"]["Bruno"], t.faces)
    body(addon, "Chloe", s["rest"]["Chloe"], t.faces)
    assert bpy.ops.nit.morph_identity(
        identity_a="Bruno", identity_b="Chloe", pose_object="Ada", samples=5
    ) == {"FINISHED"}
    out = bpy.data.objects["Bruno to Chloe in Ada"]
    drivers = out.data.shape_keys.animation_data.drivers
    assert len(drivers) == 5 and all(d.driver.is_simple_expression for d in drivers)
    want = nit.morph(
        s["walk"][7] + np.float32([0.0, 1.0, 0.0]),
        s["rest"]["Bruno"],
        s["rest"]["Chloe"],
        [0.0, 0.5, 0.625, 1.0],
    )
    mid = 0.5 * (
        want[1]
        + nit.morph(
            s["walk"][7] + np.float32([0.0, 1.0, 0.0]),
            s["rest"]["Bruno"],
            s["rest"]["Chloe"],
            [0.75],
        )[0]
    )
    for w, expect in ((0.0, want[0]), (0.5, want[1]), (1.0, want[3]), (0.625, mid)):
        out["nit_morph"] = w
        out.data.shape_keys.update_tag()
        bpy.context.view_layer.update()
        assert np.abs(evaluated_world(out) - expect).max() < 1e-4, w
    out.keyframe_insert('["nit_morph"]', frame=1)  # the slider is keyframeable


# --- headless batch -----------------------------------------------------------------------------


def test_batch_script_round_trip(scene, addon, core, plays, tmp_path):
    nit, s, t = core
    keyed_pose_source(addon, s, t, 3, location=(1.0, 0.0, 0.0))
    body(addon, "Chloe", s["rest"]["Chloe"], t.faces)
    src = tmp_path / "in.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    out = tmp_path / "out.blend"
    cmd = [
        sys.executable,
        str(ROOT / "nit_batch.py"),
        str(src),
        "--pose-object",
        "Walker",
        "--identity-object",
        "Chloe",
        "--frames",
        "1-3",
        "--finetune",
        "none",
        "-o",
        str(out),
    ]
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path))
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "wrote 'Chloe in Walker'" in r.stdout
    bpy.ops.wm.open_mainfile(filepath=str(out))
    res = bpy.data.objects["Chloe in Walker"]
    want = nit.transfer_sequence(
        s["walk"][:3] + np.float32([1.0, 0.0, 0.0]), s["rest"]["Chloe"], finetune="none"
    )
    plays(res, want, (1, 2, 3))
    bad = subprocess.run(
        cmd[:4] + ["Nobody"] + cmd[5:] + ["--overwrite"],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert bad.returncode == 1 and "no object named 'Nobody'" in bad.stderr
    assert out.exists()  # the failed run left the earlier result alone


def test_batch_script_exports_alembic_that_blender_reads_back(scene, addon, core, plays, tmp_path):
    """--export OUT.abc: the retargeted object through Blender's own Alembic exporter, read back
    with its importer, plays the same frames."""
    nit, s, t = core
    keyed_pose_source(addon, s, t, 3, location=(0.0, 0.5, 0.0))
    ident = body(addon, "Chloe", s["rest"]["Chloe"], t.faces)
    ident.data.uv_layers.new(name="UVMap")
    src, out, abc = tmp_path / "in.blend", tmp_path / "out.blend", tmp_path / "walk.abc"
    bpy.ops.wm.save_as_mainfile(filepath=str(src))
    cmd = [
        sys.executable,
        str(ROOT / "nit_batch.py"),
        str(src),
        "--pose-object",
        "Walker",
        "--identity-object",
        "Chloe",
        "--frames",
        "1-3",
        "--finetune",
        "none",
        "-o",
        str(out),
        "--export",
        str(abc),
    ]
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path))
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert abc.stat().st_size > 0 and not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]
    bpy.ops.wm.read_homefile(use_empty=True)
    assert bpy.ops.wm.alembic_import(filepath=str(abc), as_background_job=False) == {"FINISHED"}
    (got,) = [o for o in bpy.data.objects if o.type == "MESH"]
    assert got.data.uv_layers.keys()  # the UVs travel too
    want = nit.transfer_sequence(
        s["walk"][:3] + np.float32([0.0, 0.5, 0.0]), s["rest"]["Chloe"], finetune="none"
    )
    plays(got, want[[0, 2]], (1, 3))
    assert (
        subprocess.run(
            [sys.executable, str(ROOT / "nit_batch.py"), "--help"], capture_output=True
        ).returncode
        == 0
    )
