# SPDX-License-Identifier: GPL-3.0-or-later
"""nit.transfer_identity: one pose, a new object."""

from __future__ import annotations

from bpy.props import BoolProperty, EnumProperty, StringProperty

from .. import nit_addon as nit
from ..blender import dependencies, inputs, outputs
from ..blender.properties import METHOD_ITEMS, finetune_steps_property, ground_property
from .base import NitOperator


class NIT_OT_transfer_identity(NitOperator):
    """Make a new object: the identity target's body in the pose source's pose"""

    bl_idname = "nit.transfer_identity"
    bl_label = "Transfer Identity"
    action = "transfer"
    meshes_needed, roles = 2, "a pose source and an identity"

    pose_object: StringProperty(
        name="Pose Source",
        description="Object whose pose is copied (empty: the panel's picker, else the selected "
        "object that is not active)",
    )
    identity_object: StringProperty(
        name="Identity Target",
        description="Object whose body is kept (empty: the panel's picker, else the active object)",
    )
    finetune_steps: finetune_steps_property()
    refine: BoolProperty(
        name="Refine", default=nit.REFINE_TRANSFER, description=nit.REFINE_DESCRIPTION
    )
    method: EnumProperty(name="Method", items=METHOD_ITEMS, default=nit.DEFAULT_METHOD.upper())
    placement: EnumProperty(name="Place Result", items=outputs.PLACEMENT_ITEMS, default="AT_SOURCE")
    ground: ground_property()

    def run(self, context) -> str:
        pose, ident = inputs.pick_pair(context, self.pose_object, self.identity_object)
        core = dependencies.core(self.method)
        network = self.method == "NETWORK"
        with inputs.unmasked(pose, ident):
            dg = context.evaluated_depsgraph_get()
            pose_b, pose_faces = inputs.read_input(pose, dg, "pose source", context.scene)
            ident_b, identity_faces = inputs.read_input(ident, dg, "identity target", context.scene)
        steps = dependencies.finetune_steps(context, self.finetune_steps, one=True)
        model = dependencies.load_network(context) if network else None
        result = core.transfer(
            pose_b,
            ident_b,
            method=self.method.lower(),
            finetune_steps=steps,
            refine=self.refine,
            ground=self.ground.lower(),
            model=model,
            pose_faces=pose_faces,
            identity_faces=identity_faces,
        )
        if identity_faces is None:
            result = core.to_identity_mesh(result, ident_b)
        name = outputs.result_name(ident, pose, self.method)
        made = outputs.new_result_object(context, ident, name, pose, len(result))
        obj = made.obj
        try:
            outputs.add_shape_key(made, "NIT transfer", result, 1.0)
            outputs.finish(
                context,
                obj,
                pose,
                ident,
                self.placement,
                self.method,
                finetune_steps=steps if network else 0,
                refine=self.refine and network,
            )
        except Exception:
            outputs.remove_object(obj)
            raise
        return f"NIT: made {obj.name!r}"
