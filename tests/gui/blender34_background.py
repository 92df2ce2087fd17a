"""Runs inside Debian's Blender 3.4.1 in background mode (tests/test_gui.py): builds a scene with
the legacy add-on, runs the morph, saves IN.blend for the batch script, or reads a baked OUT.blend
back. Args after "--": build IN.blend OUT.json | read OUT.blend OUT.npz FRAMES"""

import json
import os
import sys

import addon_utils
import bpy

mode, path, out, *rest = sys.argv[sys.argv.index("--") + 1 :]
sys.path.append(os.environ["NIT_REPO"])  # the sample characters
addon_utils.enable("nit", default_set=True)
import numpy as np  # noqa: E402  (from the add-on's dependency folder, on sys.path once it is enabled)


def world(obj):
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    me = ev.to_mesh()
    co = np.empty(len(me.vertices) * 3, dtype=np.float32)
    me.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    m = np.array(ev.matrix_world, dtype=np.float64)
    return co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]


if mode == "build":
    from nit_addon import load_samples, load_template

    kit = sys.modules["nit"].scene
    bpy.ops.wm.read_homefile(use_empty=True)
    s, t = load_samples(), load_template()
    pose = kit.body_object("Walker", s["walk"][0], t.faces, location=(1.0, 0.0, 0.0))
    kit.animate_with_shape_keys(pose, s["walk"][:3], start=1)
    kit.body_object("Bruno", s["rest"]["Bruno"], t.faces)
    kit.body_object("Chloe", s["rest"]["Chloe"], t.faces)
    bpy.context.scene.frame_set(2)
    bpy.ops.nit.morph_identity(
        identity_a="Bruno", identity_b="Chloe", pose_object="Walker", samples=3
    )
    morph = bpy.data.objects["Bruno to Chloe in Walker"]
    morph["nit_morph"] = 0.5
    morph.update_tag()
    morph.data.shape_keys.update_tag()
    bpy.context.view_layer.update()
    half = world(morph)
    drivers = morph.data.shape_keys.animation_data.drivers
    simple = all(d.driver.is_simple_expression for d in drivers)
    bpy.data.objects.remove(morph)
    bpy.context.scene.frame_set(1)
    bpy.ops.wm.save_as_mainfile(filepath=path)
    np.save(out.replace(".json", "_morph.npy"), half)
    with open(out, "w") as f:
        json.dump(
            {
                "blender": bpy.app.version_string,
                "morph_drivers_simple": simple,
                "n_drivers": len(drivers),
            },
            f,
        )
else:
    bpy.ops.wm.open_mainfile(filepath=path)
    res = bpy.data.objects["Chloe in Walker"]
    frames = []
    for f in range(1, int(rest[0]) + 1):
        bpy.context.scene.frame_set(f)
        frames.append(world(res))
    np.savez(
        out,
        frames=np.stack(frames),
        keys=len(res.data.shape_keys.key_blocks),
        version=bpy.app.version_string,
    )
