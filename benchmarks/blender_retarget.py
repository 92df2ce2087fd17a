# SPDX-License-Identifier: GPL-3.0-or-later
"""Retarget N frames in background Blender (the bpy wheel, or `blender -b -P`), as `nit bench
--blender` runs it: seconds split into evaluation, network and writing, and peak memory. Prints one
JSON line."""

from __future__ import annotations

import json
import os
import resource
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def main(frames: int = 100, finetune: str = "identity") -> dict:
    import bpy
    import numpy as np

    from nit_addon import load_samples, load_template
    from nit_batch import ensure_operators

    kit = ensure_operators(bpy).blender.scene
    s, t = load_samples(), load_template()
    walk = np.concatenate([s["walk"]] * (frames // len(s["walk"]) + 1))[:frames]
    out = {"frames": frames, "finetune": finetune}
    for output in ("SHAPE_KEYS", "PC2"):
        bpy.ops.wm.read_homefile(use_empty=True)
        bpy.ops.wm.save_as_mainfile(filepath=os.path.join(tempfile.mkdtemp(), "bench.blend"))
        scene = bpy.context.scene
        scene.frame_start, scene.frame_end = 1, frames
        pose = kit.body_object("Walker", walk[0], t.faces, location=(1.0, 0.0, 0.0))
        kit.animate_with_shape_keys(pose, walk, start=1)
        kit.body_object("Bruno", s["rest"]["Bruno"], t.faces)
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        t0 = time.perf_counter()
        bpy.ops.nit.retarget_animation(
            pose_object="Walker", identity_object="Bruno", finetune=finetune, output=output
        )
        total = time.perf_counter() - t0
        secs = dict(bpy.data.objects["Bruno in Walker"]["nit_seconds"])
        out[output] = {
            "total (s)": round(total, 2),
            **{f"{k} (s)": round(v, 2) for k, v in secs.items()},
            "peak RSS before (MB)": round(rss0),
            "peak RSS after (MB)": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
        }
    return out


if __name__ == "__main__":
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    n = int(argv[0]) if argv else 100
    print("NIT-BENCH " + json.dumps(main(n)), flush=True)
