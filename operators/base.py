# SPDX-License-Identifier: GPL-3.0-or-later
"""The operators' base class: ``execute`` runs ``run`` and turns a failure into one report."""

from __future__ import annotations

import traceback

import bpy

from ..blender import NitError


class NitOperator(bpy.types.Operator):
    """``run(context)`` does the work and returns the line to report; an error the user can fix
    (NitError, or the core's ValueError) is reported as it is, anything else with its traceback in
    the console, and either way the operator is cancelled with nothing made."""

    bl_options = {"REGISTER", "UNDO"}
    action = "run"  # "NIT <action> failed" names an unexpected failure
    meshes_needed = 0  # mesh objects the scene must hold for the operator to make sense
    roles = ""  # what they are, for the reason poll gives

    @classmethod
    def poll(cls, context):
        """Greys the operator in menus and F3 search, with the reason, where it cannot run; the
        objects themselves are checked when it runs (they may be passed by name)."""
        if cls.meshes_needed and context.mode != "OBJECT":
            cls.poll_message_set(
                "Switch to Object Mode: NIT reads the meshes as they are evaluated"
            )
            return False
        scene = getattr(context, "scene", None)
        meshes = sum(o.type == "MESH" for o in scene.objects) if scene is not None else 0
        if meshes < cls.meshes_needed:
            cls.poll_message_set(
                f"NIT needs {cls.meshes_needed} mesh objects in the scene ({cls.roles}); it has "
                f"{meshes}"
            )
            return False
        return True

    def run(self, context) -> str:
        raise NotImplementedError

    def execute(self, context):
        try:
            message = self.run(context)
        except Exception as e:
            return self.fail(e)
        if message:
            self.report({"INFO"}, message)
        return {"FINISHED"}

    def start_modal(self, context, interval: float) -> set[str]:
        """Run ``modal`` on a timer of ``interval`` seconds (the UI paths of long jobs)."""
        wm = context.window_manager
        self._timer = wm.event_timer_add(interval, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def stop_timer(self, context) -> None:
        if getattr(self, "_timer", None) is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None

    def fail(self, e: Exception) -> set[str]:
        """Report ``e`` as one readable line; unexpected errors also print their traceback."""
        if isinstance(e, NitError | ValueError):
            self.report({"ERROR"}, str(e))
        else:
            traceback.print_exc()
            self.report(
                {"ERROR"},
                f"NIT {self.action} failed ({type(e).__name__}: {e}); nothing was created",
            )
        return {"CANCELLED"}
