# SPDX-License-Identifier: GPL-3.0-or-later
"""The README's main job: a Blender scene from the bundled sample characters, retargeted with NIT.

    python nit_demo.py [-o demo/nit_demo.blend] [--png demo/nit_demo.png] [--samples 16]   (bpy
    wheel) blender -b -P nit_demo.py -- [same options]

Ada walks (a 24-frame shape-key animation); Bruno and Chloe stand at rest. NIT retargets the walk
onto Bruno (nit.retarget_animation, one fine-tune for the identity) and morphs Bruno into Chloe in
Ada's pose (nit.morph_identity, its slider keyed from 0 to 1 over the walk). The scene is saved as a
.blend and frame 12 is rendered with Cycles on the CPU.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

COLOURS = {
    "source": (0.35, 0.45, 0.65, 1),
    "identity": (0.75, 0.62, 0.5, 1),
    "result": (0.85, 0.45, 0.2, 1),
    "morph": (0.55, 0.7, 0.35, 1),
}


def material(bpy, name: str, rgba):
    m = bpy.data.materials.new(name)
    m.use_nodes = True
    bsdf = m.node_tree.nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = rgba
    bsdf.inputs["Roughness"].default_value = 0.6
    m.diffuse_color = rgba
    return m


def label(bpy, text: str, x: float, z: float):
    curve = bpy.data.curves.new(f"label {text}", "FONT")
    curve.body = text
    curve.align_x = "CENTER"
    curve.size = 0.11
    obj = bpy.data.objects.new(f"label {text}", curve)
    obj.location = (x, -0.3, z)
    obj.rotation_euler = (1.5708, 0.0, 0.0)
    obj.data.materials.append(material(bpy, f"label {text}", (0.05, 0.05, 0.05, 1)))
    bpy.context.scene.collection.objects.link(obj)
    return obj


def build_scene(bpy, scene_kit, finetune: str = "identity") -> dict:
    """The demo's scene, built with the add-on's ``scene`` kit and run through its operators."""
    import numpy as np

    from nit_addon import load_samples, load_template

    s, t = load_samples(), load_template()
    walk = s["walk"]
    floor_z = float(min(walk[:, :, 2].min(), *(r[:, 2].min() for r in s["rest"].values())))
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, len(walk)
    walker = s["meta"]["walker"]
    xs = {"Chloe": -2.6, "Bruno": -1.3, walker: 0.0}
    objs = {}
    for name, x in xs.items():
        verts = walk[0] if name == walker else s["rest"][name]
        # rest bodies stand on the floor
        lift = 0.0 if name == walker else floor_z - float(verts[:, 2].min())
        obj = scene_kit.body_object(name, verts, t.faces, location=(x, 0.0, lift))
        obj.data.materials.append(
            material(bpy, name, COLOURS["source" if name == walker else "identity"])
        )
        objs[name] = obj
    scene_kit.animate_with_shape_keys(objs[walker], walk, start=1)
    scene.nit.pose_object, scene.nit.identity_object, scene.nit.identity_b = (
        objs[walker],
        objs["Bruno"],
        objs["Chloe"],
    )

    timings = {}
    t0 = time.perf_counter()
    bpy.ops.nit.retarget_animation(pose_object=walker, identity_object="Bruno", finetune=finetune)
    timings["retarget (s)"] = time.perf_counter() - t0
    result = bpy.data.objects[f"Bruno in {walker}"]
    result.location.x += 1.3
    result.data.materials[0] = material(bpy, "NIT result", COLOURS["result"])
    scene.frame_set(12)
    t0 = time.perf_counter()
    bpy.ops.nit.morph_identity(identity_a="Bruno", identity_b="Chloe", pose_object=walker)
    timings["morph (s)"] = time.perf_counter() - t0
    morph = bpy.data.objects[f"Bruno to Chloe in {walker}"]
    morph.location.x += 2.6
    morph.data.materials[0] = material(bpy, "NIT morph", COLOURS["morph"])
    for f, w in ((1, 0.0), (len(walk), 1.0)):
        morph["nit_morph"] = w
        morph.keyframe_insert('["nit_morph"]', frame=f)

    top = float(max(walk[:, :, 2].max(), *(r[:, 2].max() for r in s["rest"].values()))) + 0.12
    for text, x in (
        ("Chloe", -2.6),
        ("Bruno", -1.3),
        (f"{walker}: pose source", 0.0),
        ("NIT: Bruno in the walk", 1.3),
        ("morph: Bruno to Chloe", 2.6),
    ):
        label(bpy, text, x, top)
    bpy.ops.mesh.primitive_plane_add(size=12, location=(0.0, 1.0, floor_z))
    bpy.context.active_object.data.materials.append(material(bpy, "floor", (0.8, 0.8, 0.8, 1)))
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.location = (0.0, -8.0, (top + floor_z) / 2 + 0.5)
    cam.rotation_euler = (np.radians(86.0), 0.0, 0.0)
    cam.data.lens = 36
    scene.collection.objects.link(cam)
    scene.camera = cam
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.rotation_euler = (np.radians(50), np.radians(10), np.radians(-30))
    sun.data.energy = 3.0
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("World")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.6, 0.65, 0.7, 1)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.8
    scene.world = world
    scene.frame_set(12)
    return timings


def render(bpy, png: str, samples: int) -> None:
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = 1280, 560
    scene.render.film_transparent = False
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = png
    bpy.ops.render.render(write_still=True)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="nit_demo.py", description=__doc__.split("\n\n")[0])
    p.add_argument("-o", "--output", default=os.path.join("demo", "nit_demo.blend"))
    p.add_argument("--png", default=os.path.join("demo", "nit_demo.png"))
    p.add_argument("--samples", type=int, default=16, help="Cycles samples (0: no render)")
    a = p.parse_args(argv)
    import bpy

    from nit_addon import atomic_path
    from nit_batch import ensure_operators

    addon = ensure_operators(bpy)
    t0 = time.perf_counter()
    try:
        timings = build_scene(bpy, addon.scene)
    # an operator's report (RuntimeError) or anything else: one line, status 1
    except Exception as e:
        print(f"nit_demo: {str(e).strip()}", file=sys.stderr)
        return 1
    out = os.path.abspath(a.output)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with atomic_path(out) as tmp:
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp), check_existing=False, copy=True)
    print(
        f"nit_demo: wrote {out} in {time.perf_counter() - t0:.1f} s "
        f"({', '.join(f'{k} {v:.1f}' for k, v in timings.items())})",
        flush=True,
    )
    if a.samples > 0:
        t0 = time.perf_counter()
        render(bpy, os.path.abspath(a.png), a.samples)
        print(
            f"nit_demo: rendered {os.path.abspath(a.png)} in {time.perf_counter() - t0:.1f} s",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    code = main(argv)
    if "bpy" in sys.modules and not sys.argv[0].endswith("nit_demo.py"):
        sys.stdout.flush()
        os._exit(code)
    sys.exit(code)
