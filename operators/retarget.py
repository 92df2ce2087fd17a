# SPDX-License-Identifier: GPL-3.0-or-later
"""nit.retarget_animation: an animated pose source onto one identity, frame by frame.

The work is one generator (read the frames, transfer them, write the result) that ``execute`` runs
to the end, printing progress lines in background mode, and that the modal UI wrapper advances a
little per timer tick so that the progress, the ETA and Esc work. A cancel or a failure at any
point removes everything made so far and puts the scene back on its frame.
"""

from __future__ import annotations

import os
import time

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from .. import nit_addon as nit
from ..blender import NitError, dependencies, inputs, outputs
from ..blender.progress import Progress
from ..blender.properties import (
    FINETUNE_ITEMS,
    METHOD_ITEMS,
    finetune_steps_property,
    ground_property,
)
from .base import NitOperator

TIMER_BUDGET_S = 0.08  # work per UI timer tick, so that the window stays responsive
# the viewport may still be turned during a bake
VIEW_EVENTS = {
    "MIDDLEMOUSE",
    "WHEELUPMOUSE",
    "WHEELDOWNMOUSE",
    "TRACKPADPAN",
    "TRACKPADZOOM",
    "MOUSEMOVE",
    "INBETWEEN_MOUSEMOVE",
    "NDOF_MOTION",
}


class NIT_OT_retarget_animation(NitOperator):
    """Retarget the pose source's animation onto the identity target: one new object that plays
    it"""

    bl_idname = "nit.retarget_animation"
    bl_label = "Retarget Animation"
    action = "retarget"
    meshes_needed, roles = 2, "an animated pose source and an identity"
    # no REGISTER: F9's redo would run the whole bake again, synchronously
    bl_options = {"UNDO"}

    pose_object: StringProperty(
        name="Pose Source", description="Animated object (empty: the panel's picker)"
    )
    identity_object: StringProperty(
        name="Identity Target", description="Body to animate (empty: the panel's)"
    )
    frame_start: IntProperty(name="Start", description="First frame (not set: the scene's)")
    frame_end: IntProperty(name="End", description="Last frame (not set: the scene's)")
    finetune: EnumProperty(
        name="Fine-tune", items=FINETUNE_ITEMS, default=nit.DEFAULT_FINETUNE_MODE
    )
    finetune_steps: finetune_steps_property("Fine-tune steps")
    refine: BoolProperty(
        name="Refine",
        default=nit.REFINE_SEQUENCE,
        description=nit.REFINE_DESCRIPTION + "; off by default for animations, for speed",
    )
    output: EnumProperty(name="Output", items=outputs.OUTPUT_ITEMS, default="AUTO")
    cache_dir: StringProperty(
        name="Cache Folder",
        subtype="DIR_PATH",
        description="Where a PC2 cache goes (empty: <blend name>_nit beside the .blend)",
        options={"SKIP_SAVE"},
    )
    method: EnumProperty(name="Method", items=METHOD_ITEMS, default=nit.DEFAULT_METHOD.upper())
    placement: EnumProperty(name="Place Result", items=outputs.PLACEMENT_ITEMS, default="AT_SOURCE")
    ground: ground_property()

    # --- the work -----------------------------------------------------------------------------

    def frame_range(self, scene) -> list[int]:
        start = (
            self.frame_start
            if self.properties.is_property_set("frame_start")
            else scene.frame_start
        )
        end = self.frame_end if self.properties.is_property_set("frame_end") else scene.frame_end
        if end < start:
            raise NitError(
                f"the frame range {start}-{end} is empty: the end comes before the start"
            )
        return list(range(start, end + 1))

    def job(self, context):
        """Yields after each piece of work; the result object is self.result and the seconds of
        each stage self.timings. Frames stream: each chunk is read, transferred and written (a
        shape key per frame, or into the PC2 file) before the next is read, so that memory stays
        flat however long the clip."""
        self.result = None
        scene = context.scene
        pose, ident = inputs.pick_pair(context, self.pose_object, self.identity_object)
        frames = self.frame_range(scene)
        n = len(frames)
        output, warning = outputs.choose_output(self.output, n, self.cache_dir)
        if warning:
            self.report({"WARNING"}, warning)
        core = dependencies.core(self.method)
        model = dependencies.load_network(context) if self.method == "NETWORK" else None
        steps = dependencies.finetune_steps(context, self.finetune_steps)
        prog = Progress(context, "NIT retarget", 2 * n)
        here = scene.frame_current
        made_file = None
        t = {"evaluate": 0.0, "network": 0.0, "write": 0.0}
        t_all = time.perf_counter()
        try:
            # made before the masks are switched off for reading: the copy keeps them on
            name = outputs.result_name(ident, pose, self.method)
            made = outputs.new_result_object(context, ident, name, pose, len(ident.data.vertices))
            obj = self.result = made.obj
            with inputs.unmasked(pose, ident):
                t0 = time.perf_counter()
                scene.frame_set(frames[0])
                dg = context.evaluated_depsgraph_get()
                ident_b, identity_faces = inputs.read_input(ident, dg, "identity target", scene)
                pose_faces = inputs.read_input(pose, dg, "pose source", scene)[1]
                given = ident_b.given if identity_faces is None else ident_b
                outputs.check_result_count(ident, len(given))
                t["evaluate"] += time.perf_counter() - t0
                reader = inputs.FrameReader(context, pose, frames, "pose source", t, prog)
                if output == "SHAPE_KEYS":
                    sink = outputs.ShapeKeySink(made, frames)
                else:
                    made_file = outputs.reserve_pc2(obj.name, self.cache_dir)
                    sink = outputs.PC2Sink(made, frames, made_file)
                with sink:
                    events = core.iter_transfer_sequence(
                        reader,
                        ident_b,
                        method=self.method.lower(),
                        finetune=self.finetune,
                        finetune_steps=steps,
                        refine=self.refine,
                        ground=self.ground.lower(),
                        model=model,
                        chunk=4,
                        pose_faces=pose_faces,
                        identity_faces=identity_faces,
                    )
                    for event in events:
                        if isinstance(event, core.Progress):
                            step = f"fine-tuning, step {event.done} of {event.total}; frames"
                            prog.update(step, n + sink.written)
                        else:
                            t0 = time.perf_counter()
                            done = event.vertices
                            if identity_faces is None:
                                done = core.to_identity_mesh(done, ident_b)
                            sink.write(event.start, done)
                            t["write"] += time.perf_counter() - t0
                            prog.update("transferring", n + sink.written)
                        yield
            prog.update("written", 2 * n)
            network = self.method == "NETWORK"
            outputs.finish(
                context,
                obj,
                pose,
                ident,
                self.placement,
                self.method,
                frames=f"{frames[0]}-{frames[-1]}",
                finetune=self.finetune if network else "none",
                output=output,
                refine=self.refine and network,
            )
            t["network"] = time.perf_counter() - t_all - t["evaluate"] - t["write"]
            self.timings = t
            obj["nit_seconds"] = {k: round(v, 3) for k, v in t.items()}  # how long each stage took
        except BaseException:  # a failure, or the generator closed by a cancel: leave nothing
            outputs.remove_object(self.result)
            self.result = None
            if made_file and os.path.exists(made_file):
                os.remove(made_file)
            raise
        finally:
            try:
                if scene.frame_current != here:
                    scene.frame_set(here)
            except ReferenceError:  # Blender is quitting mid-bake and has freed the scene
                pass
            prog.end()

    # --- synchronous: Python and background mode ----------------------------------------------

    def run(self, context) -> str:
        for _ in self.job(context):
            pass
        t = self.timings
        stage = "prior" if self.method == "PRIOR" else "network"
        return (
            f"NIT: made {self.result.name!r} (reading {t['evaluate']:.1f} s, {stage} "
            f"{t['network']:.1f} s, writing {t['write']:.1f} s)"
        )

    # --- the UI: a modal wrapper with progress, ETA and Esc -------------------------------------

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        self._work = self.job(context)
        try:
            # the input checks run here: a bad input is reported before anything starts
            next(self._work)
        except StopIteration:
            return self.finish(context)
        except Exception as e:
            return self.fail(e)
        return self.start_modal(context, 0.01)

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
            return self.fail(e)
        return {"RUNNING_MODAL"}

    def cancel(self, context):
        """Blender ends the modal bake (a closed window, quitting): clean up as for Esc."""
        self.stop_timer(context)
        self._work.close()

    def finish(self, context):
        self.report({"INFO"}, f"NIT: made {self.result.name!r}")
        return {"FINISHED"}
