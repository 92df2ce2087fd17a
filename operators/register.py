# SPDX-License-Identifier: GPL-3.0-or-later
"""nit.register_mesh: fit NIT's template onto a character of another mesh topology, once, and
keep the registration with its mesh in the .blend. In the UI the fit runs in a thread while the
status bar shows its progress, and Esc stops it with nothing stored; from scripts and in
background mode it runs to the end."""

from __future__ import annotations

from bpy.props import StringProperty

from ..blender import inputs
from ..blender.progress import Job
from .base import NitOperator

ROLE = "mesh to register"


class NIT_OT_register_mesh(NitOperator):
    """Fit NIT's template onto a mesh of another topology (about 40 s, any pose; a rigged mesh
    is read with its armature at rest, an animated one at its most standing frame) and store the
    registration with the mesh, so that NIT can use it as a pose source or an identity. Redone
    only when the mesh's topology changes"""

    bl_idname = "nit.register_mesh"
    bl_label = "Register Mesh"
    action = "registration"
    meshes_needed, roles = 1, "a character on another mesh"

    object_name: StringProperty(
        name="Object", description="The mesh to register (empty: the active object)"
    )

    def prepare(self, context):
        """(the object, its world vertices, triangles, and its stored registration if it still
        fits), or a line to report where there is nothing to do."""
        name = self.object_name or (context.active_object.name if context.active_object else "")
        if not name:
            raise inputs.NitError("no mesh to register: pass its name or make it active")
        obj = inputs.find_object(name, ROLE)
        if inputs.is_body_count(len(obj.data.vertices)):
            return f"NIT: {obj.name!r} is on NIT's own topology; it needs no registration"
        dg = context.evaluated_depsgraph_get()
        with inputs.unmasked(obj):
            world, tris, reg = inputs.registration_input(obj, dg, ROLE)
            if reg is not None:
                return (
                    f"NIT: {obj.name!r} is registered already ({reg.residual_mm:.1f} mm residual)"
                )
            world, tris = inputs.standing_read(obj, dg, ROLE, world, tris, context.scene)
        return obj, world, tris

    @staticmethod
    def done_line(obj, reg) -> str:
        return (
            f"NIT: registered {obj.name!r}: {reg.n_vertices:,} vertices, "
            f"{reg.residual_mm:.1f} mm residual"
        )

    def run(self, context) -> str:
        ready = self.prepare(context)
        if isinstance(ready, str):
            return ready
        obj, world, tris = ready
        wm = context.window_manager
        wm.progress_begin(0, 100)
        try:
            reg = inputs.fit_registration(
                obj.name, world, tris, ROLE, progress=lambda f: wm.progress_update(int(100 * f))
            )
        finally:
            wm.progress_end()
        inputs.store_registration(obj, reg)
        return self.done_line(obj, reg)

    def invoke(self, context, event):
        try:
            ready = self.prepare(context)
        except Exception as e:
            return self.fail(e)
        if isinstance(ready, str):
            self.report({"INFO"}, ready)
            return {"FINISHED"}
        obj, world, tris = ready
        self.target_name = obj.name
        self.job = Job(
            lambda progress: inputs.fit_registration(self.target_name, world, tris, ROLE, progress)
        ).start()
        context.window_manager.progress_begin(0, 100)
        return self.start_modal(context, 0.25)

    def modal(self, context, event):
        if event.type == "ESC" and event.value == "PRESS":
            self.job.cancel()
            self.stop(context)
            self.report(
                {"WARNING"}, f"NIT: registration of {self.target_name!r} cancelled; nothing kept"
            )
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if self.job.running:
            done = int(100 * self.job.fraction)
            context.window_manager.progress_update(done)
            context.workspace.status_text_set(
                f"NIT: registering {self.target_name!r}: {done}%  (Esc cancels)"
            )
            return {"RUNNING_MODAL"}
        self.stop(context)
        if self.job.error is not None:
            return self.fail(self.job.error)
        try:  # the object may have gone while the fit ran
            obj = inputs.find_object(self.target_name, ROLE)
        except Exception as e:
            return self.fail(e)
        inputs.store_registration(obj, self.job.result)
        self.report({"INFO"}, self.done_line(obj, self.job.result))
        return {"FINISHED"}

    def cancel(self, context):
        """Blender ends the modal operator (quitting, a new file): stop the fit too."""
        self.job.cancel()
        self.stop(context)

    def stop(self, context) -> None:
        self.stop_timer(context)
        context.window_manager.progress_end()
        context.workspace.status_text_set(None)
