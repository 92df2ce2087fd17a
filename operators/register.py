# SPDX-License-Identifier: GPL-3.0-or-later
"""nit.register_mesh: fit NIT's template onto a character of another mesh topology, once, and
keep the registration with its mesh in the .blend."""

from __future__ import annotations

from bpy.props import StringProperty

from ..blender import inputs
from .base import NitOperator


class NIT_OT_register_mesh(NitOperator):
    """Fit NIT's template onto a mesh of another topology (about 15 s; best with the character in
    its rest pose) and store the registration with the mesh, so that NIT can use it as a pose
    source or an identity. Redone only when the mesh's topology changes"""

    bl_idname = "nit.register_mesh"
    bl_label = "Register Mesh"
    action = "registration"
    meshes_needed, roles = 1, "a character on another mesh"

    object_name: StringProperty(
        name="Object", description="The mesh to register (empty: the active object)"
    )

    def run(self, context) -> str:
        name = self.object_name or (context.active_object.name if context.active_object else "")
        if not name:
            raise inputs.NitError("no mesh to register: pass its name or make it active")
        obj = inputs.find_object(name, "mesh to register")
        if inputs.is_body_count(len(obj.data.vertices)):
            return f"NIT: {obj.name!r} is on NIT's own topology; it needs no registration"
        wm = context.window_manager
        wm.progress_begin(0, 100)
        try:
            with inputs.unmasked(obj):
                dg = context.evaluated_depsgraph_get()
                reg, _ = inputs.register_object(
                    obj, dg, "mesh", progress=lambda f: wm.progress_update(int(100 * f))
                )
        finally:
            wm.progress_end()
        return (
            f"NIT: registered {obj.name!r}: {reg.n_vertices:,} vertices, "
            f"{reg.residual_mm:.1f} mm residual"
        )
