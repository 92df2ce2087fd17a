"""Peak memory against the clip's length, each case in its own process under `/usr/bin/time -v`:
the in-memory API (`transfer_sequence` on an array), the CLI retarget (files in, files out) and
the Blender bake to a PC2 cache (the bpy wheel, an armature-animated source), at 1 frame and at N.

    python benchmarks/memory.py [N=2000]

Prints one line per case, and the growth from 1 frame to N in MB.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

API = """
import numpy as np, nit_addon as nit
s = nit.load_samples()
poses = np.concatenate([s["walk"]] * ({n} // 24 + 1))[:{n}]
out = nit.transfer_sequence(poses, s["rest"]["Bruno"], finetune="identity")
print(out.shape)
"""

BLENDER = """
import sys
sys.path.insert(0, {root!r})
import bpy, numpy as np
from nit_batch import ensure_operators
kit = ensure_operators(bpy).scene
import nit_addon as nit
s, t = nit.load_samples(), nit.load_template()
bpy.ops.wm.read_homefile(use_empty=True)
bpy.ops.wm.save_as_mainfile(filepath={blend!r})
scene = bpy.context.scene
scene.frame_start, scene.frame_end = 1, {n}
pose = kit.body_object("Walker", s["walk"][0], t.faces)
arm = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
scene.collection.objects.link(arm)
bpy.context.view_layer.objects.active = arm
bpy.ops.object.mode_set(mode="EDIT")
bone = arm.data.edit_bones.new("root")
bone.head, bone.tail = (0.0, 0.0, 0.0), (0.0, 0.0, 0.3)
bpy.ops.object.mode_set(mode="OBJECT")
pose.vertex_groups.new(name="root").add(list(range(13718)), 1.0, "REPLACE")
pose.modifiers.new("Armature", "ARMATURE").object = arm
pb = arm.pose.bones["root"]
pb.rotation_mode = "XYZ"
for f in (1, {n}):
    pb.rotation_euler = (0.0, 0.02 * f, 0.0)
    pb.keyframe_insert("rotation_euler", frame=f)
kit.body_object("Bruno", s["rest"]["Bruno"], t.faces, location=(1.0, 0.0, 0.0))
r = bpy.ops.nit.retarget_animation(pose_object="Walker", identity_object="Bruno", output="PC2")
print(r)
"""


def peak_mb(cmd: list[str], env=None) -> float:
    r = subprocess.run(["/usr/bin/time", "-v", *cmd], capture_output=True, text=True, env=env)
    if r.returncode:
        raise RuntimeError(r.stderr[-3000:])
    kb = re.search(r"Maximum resident set size \(kbytes\): (\d+)", r.stderr)
    return int(kb.group(1)) / 1024


def cli_case(n: int, work: Path) -> list[str]:
    import numpy as np

    import nit_addon as nit

    s = nit.load_samples()
    frames = work / f"frames{n}"
    frames.mkdir()
    for k in range(n):
        nit.write_mesh(frames / f"f{k:05d}.ply", s["walk"][k % 24])
    nit.write_mesh(work / "ident.ply", np.asarray(s["rest"]["Bruno"]))
    return [
        sys.executable,
        "-m",
        "nit_addon",
        "retarget",
        "--pose",
        str(frames / "*.ply"),
        "--identity",
        str(work / "ident.ply"),
        "-o",
        str(work / f"out{n}"),
    ]


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        env = dict(os.environ, BLENDER_USER_RESOURCES=str(work / "user"))
        rows = {}
        for frames in (1, n):
            rows.setdefault("API transfer_sequence (in memory)", []).append(
                peak_mb([sys.executable, "-c", API.format(n=frames)])
            )
            rows.setdefault("CLI nit retarget (streamed)", []).append(
                peak_mb(cli_case(frames, work))
            )
            blend = str(work / f"shot{frames}.blend")
            script = BLENDER.format(root=str(ROOT), blend=blend, n=frames)
            rows.setdefault("Blender retarget to PC2 (streamed)", []).append(
                peak_mb([sys.executable, "-c", script], env)
            )
        for name, (one, many) in rows.items():
            print(
                f"{name:40s} 1 frame {one:7.0f} MB   {n} frames {many:7.0f} MB   "
                f"growth {many - one:6.0f} MB",
                flush=True,
            )


if __name__ == "__main__":
    main()
