# SPDX-License-Identifier: GPL-3.0-or-later
"""nit.retarget_animation: an animated pose source onto one identity, frame by frame.

The work is one generator (read the frames, transfer them, write the result) that ``execute`` runs
to the end, printing progress lines in background mode, and that the modal UI wrapper advances a
little per timer tick so that the progress, the ETA and Esc work. A cancel or a failure at any point
removes everything made so far and puts the scene back on its frame.
"""

from __future__ import annotations

import os
import time

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from . import _common as C
from .transfer import finish, identity_basis, report_failure

SHAPE_KEY_FRAME_LIMIT = 250  # longer clips go to a PC2 mesh cache in "AUTO" mode
FINETUNE_ITEMS = [
    (
        "identity",
        "Once per Identity",
        "Fine-tune once on a few frames of the clip, then every frame feed-forward",
    ),
    ("frame", "Every Frame", "Fine-tune for every frame (the paper's setting; slow)"),
    ("none", "None", "Feed-forward only (fastest)"),
]
OUTPUT_ITEMS = [
    (
        "AUTO",
        "Automatic",
        f"Shape keys up to {SHAPE_KEY_FRAME_LIMIT} frames, a PC2 mesh cache beyond",
    ),
    ("SHAPE_KEYS", "Shape Keys", "One shape key per frame, keyed 0/1: all inside the .blend"),
    (
        "PC2",
        "Mesh Cache (PC2)",
        "A PC2 file in <blend name>_nit/ beside the .blend, read by a Mesh Cache "
        "modifier: light for long clips",
    ),
]
TIMER_BUDGET_S = 0.08  # work per UI timer tick, so that the window stays responsive
VIEW_EVENTS = {
    "MIDDLEMOUSE",
    "WHEELUPMOUSE",
    "WHEELDOWNMOUSE",
    "TRACKPADPAN",
    "TRACKPADZOOM",
    "MOUSEMOVE",
    "INBETWEEN_MOUSEMOVE",
    "NDOF_MOTION",
}  # the viewport may still be turned during a bake


def pc2_path(obj_name: str) -> str:
    """<blend folder>/<blend name>_nit/<object name>.pc2, numbered rather than overwrite another
    cache."""
    blend = bpy.data.filepath
    stem = os.path.splitext(os.path.basename(blend))[0]
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in obj_name)
    path = os.path.join(os.path.dirname(blend), f"{stem}_nit", f"{safe}.pc2")
    n = 1
    while os.path.exists(path):
        path = os.path.join(os.path.dirname(blend), f"{stem}_nit", f"{safe}.{n:03d}.pc2")
        n += 1
    return path


class NIT_OT_retarget_animation(bpy.types.Operator):
    """Retarget the pose source's animation onto the identity target: one new object that plays
    it"""

    bl_idname = "nit.retarget_animation"
    bl_label = "Retarget Animation"
    bl_options = {"REGISTER", "UNDO"}

    pose_object: StringProperty(
        name="Pose Source", description="Animated object (empty: the panel's picker)"
    )
    identity_object: StringProperty(
        name="Identity Target", description="Body to animate (empty: the panel's)"
    )
    frame_start: IntProperty(name="Start", description="First frame (not set: the scene's)")
    frame_end: IntProperty(name="End", description="Last frame (not set: the scene's)")
    finetune: EnumProperty(name="Fine-tune", items=FINETUNE_ITEMS, default="identity")
    finetune_steps: IntProperty(
        name="Fine-tune Steps",
        default=-1,
        min=-1,
        soft_max=200,
        description="-1: the add-on preferences' default",
    )
    refine: BoolProperty(
        name="Refine",
        default=False,
        description=C.REFINE_DESCRIPTION + "; off by default for animations, for speed",
    )
    output: EnumProperty(name="Output", items=OUTPUT_ITEMS, default="AUTO")
    method: EnumProperty(name="Method", items=C.METHOD_ITEMS, default="NETWORK")
    placement: EnumProperty(name="Place Result", items=C.PLACEMENT_ITEMS, default="AT_SOURCE")

    # --- the work ---------------------------------------------------------------------------------

    def frame_range(self, scene) -> list[int]:
        start = (
            self.frame_start
            if self.properties.is_property_set("frame_start")
            else scene.frame_start
        )
        end = self.frame_end if self.properties.is_property_set("frame_end") else scene.frame_end
        if end < start:
            raise C.NitError(
                f"the frame range {start}-{end} is empty: the end comes before the start"
            )
        return list(range(start, end + 1))

    def choose_output(self, n_frames: int) -> str:
        out = self.output
        if out == "AUTO":
            out = "SHAPE_KEYS" if n_frames <= SHAPE_KEY_FRAME_LIMIT else "PC2"
            if out == "PC2" and not bpy.data.filepath:
                self.report(
                    {"WARNING"},
                    f"{n_frames} frames as shape keys: save the .blend to get a PC2 cache",
                )
                out = "SHAPE_KEYS"
        elif out == "PC2" and not bpy.data.filepath:
            raise C.NitError("the PC2 cache is written beside the .blend: save the file first")
        return out

    def job(self, context):
        """Yields (phase, done, total) after each piece of work; the result object is
        self.result."""
        self.result = None
        scene = context.scene
        pose, ident = C.pick_pair(context, self.pose_object, self.identity_object)
        frames = self.frame_range(scene)
        n = len(frames)
        output = self.choose_output(n)
        nit = C.core(self.method)
        import numpy as np

        model = C.load_network(context) if self.method == "NETWORK" else None
        steps = C.finetune_steps(context, self.finetune_steps)
        prog = C.Progress(context, "NIT retarget", 3 * n)
        here = scene.frame_current
        made_file = None
        t = {"evaluate": 0.0, "network": 0.0, "write": 0.0}
        try:
            t0 = time.perf_counter()
            scene.frame_set(frames[0])
            dg = context.evaluated_depsgraph_get()
            ident_w, ident_b = C.read_body(nit, ident, dg, "identity target")
            bodies = np.empty((n, C.N_TEMPLATE, 3), dtype=np.float32)
            for k, f in enumerate(frames):
                if k:
                    scene.frame_set(f)
                    dg = context.evaluated_depsgraph_get()
                _, bodies[k] = C.read_body(nit, pose, dg, f"pose source (frame {f})")
                prog.update("reading frames", k + 1)
                yield
            scene.frame_set(here)
            t["evaluate"] = time.perf_counter() - t0

            t0 = time.perf_counter()
            results = np.empty((n, len(ident_w), 3), dtype=np.float32)
            if self.method == "PRIOR":
                prior = nit.prior.RotationPrior(ident_b)
                for k in range(n):
                    results[k] = C.result_to_mesh(nit, prior.pose_like(bodies[k]), ident_w)
                    prog.update("transferring", n + k + 1)
                    yield
            else:
                done = 0
                for s, chunk in nit.api.iter_transfer_sequence(
                    bodies,
                    ident_b,
                    finetune=self.finetune,
                    model=model,
                    chunk=4,
                    refine=self.refine,
                    _steps=steps,
                ):
                    if s is None:  # a fine-tune step: (done, total)
                        prog.update(f"fine-tuning, step {chunk[0]} of {chunk[1]}; frames", n + done)
                        yield
                        continue
                    done = s + len(chunk)
                    for j, r in enumerate(chunk):
                        results[s + j] = C.result_to_mesh(nit, r, ident_w)
                    prog.update("transferring", n + s + len(chunk))
                    yield
            t["network"] = time.perf_counter() - t0

            t0 = time.perf_counter()
            name = C.result_name(ident, pose, self.method)
            obj = self.result = C.new_result_object(
                context, ident, name, pose, identity_basis(ident_w, ident, pose)
            )
            if output == "SHAPE_KEYS":
                names = []
                for k, f in enumerate(frames):
                    names.append(C.add_shape_key(obj, f"NIT frame {f}", results[k], 0.0).name)
                    if k % 10 == 9:
                        prog.update("writing shape keys", 2 * n + k + 1)
                        yield
                C.key_shape_frames(obj, names, frames)
            else:
                path = pc2_path(obj.name)
                local = np.stack([C.to_local(r, obj.matrix_world) for r in results]).astype(
                    np.float32
                )
                C.write_pc2(path, local, start=float(frames[0]))
                made_file = path
                mod = obj.modifiers.new("NIT cache", "MESH_CACHE")
                mod.cache_format = "PC2"
                mod.filepath = bpy.path.relpath(path)
                mod.frame_start = float(frames[0])
            prog.update("written", 3 * n)
            finish(
                context,
                obj,
                pose,
                self.placement,
                pose_source=pose.name,
                identity=ident.name,
                method=self.method,
                frames=f"{frames[0]}-{frames[-1]}",
                finetune=self.finetune if self.method == "NETWORK" else "none",
                output=output,
                refine=self.refine and self.method == "NETWORK",
            )
            t["write"] = time.perf_counter() - t0
            self.timings = t
            obj["nit_seconds"] = {k: round(v, 3) for k, v in t.items()}  # how long each stage took
        except (
            BaseException
        ):  # a failure, or the generator closed by a cancel: leave nothing behind
            C.remove_object(self.result)
            self.result = None
            if made_file and os.path.exists(made_file):
                os.remove(made_file)
            raise
        finally:
            try:
                if scene.frame_current != here:
                    scene.frame_set(here)
            except (
                ReferenceError
            ):  # Blender is quitting mid-bake and has freed the scene: nothing to restore
                pass
            prog.end()

    # --- synchronous: Python and background mode --------------------------------------------------

    def execute(self, context):
        try:
            for _ in self.job(context):
                pass
        except Exception as e:
            return report_failure(self, e, "retarget")
        t = self.timings
        stage = "prior" if self.method == "PRIOR" else "network"
        self.report(
            {"INFO"},
            f"NIT: made {self.result.name!r} (reading {t['evaluate']:.1f} s, "
            f"{stage} {t['network']:.1f} s, writing {t['write']:.1f} s)",
        )
        return {"FINISHED"}

    # --- the UI: a modal wrapper with progress, ETA and Esc
    # -----------------------------------------

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        self._work = self.job(context)
        try:
            next(
                self._work
            )  # the input checks run here: a bad input is reported before anything starts
        except StopIteration:
            return self.finish(context)
        except Exception as e:
            return report_failure(self, e, "retarget")
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC" and event.value == "PRESS":
            self.stop_timer(context)
            self._work.close()  # runs the generator's cleanup
            self.report({"WARNING"}, "NIT retarget cancelled; nothing was created")
            return {"CANCELLED"}
        if event.type in VIEW_EVENTS:
            return {"PASS_THROUGH"}
        if event.type != "TIMER":
            return {"RUNNING_MODAL"}  # anything else could change the scene under the bake
        t_end = time.perf_counter() + TIMER_BUDGET_S
        try:
            while time.perf_counter() < t_end:
                next(self._work)
        except StopIteration:
            self.stop_timer(context)
            return self.finish(context)
        except Exception as e:
            self.stop_timer(context)
            return report_failure(self, e, "retarget")
        return {"RUNNING_MODAL"}

    def cancel(self, context):
        """Blender ends the modal bake (a closed window, quitting): clean up as for Esc."""
        self.stop_timer(context)
        self._work.close()

    def stop_timer(self, context):
        if getattr(self, "_timer", None) is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None

    def finish(self, context):
        self.report({"INFO"}, f"NIT: made {self.result.name!r}")
        return {"FINISHED"}
