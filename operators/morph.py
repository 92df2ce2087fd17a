# SPDX-License-Identifier: GPL-3.0-or-later
"""nit.morph_identity: one pose, a body that slides from one identity to another."""

from __future__ import annotations

from bpy.props import EnumProperty, IntProperty, StringProperty

from ..blender import dependencies, inputs, outputs
from ..blender.properties import ground_property
from .base import NitOperator

MORPH_PROPERTY = "nit_morph"


class NIT_OT_morph_identity(NitOperator):
    """Make a new object in the pose source's pose whose body slides from identity A to identity B
    (the network's identity codes interpolated), driven by its keyframeable "nit_morph" property"""

    bl_idname = "nit.morph_identity"
    bl_label = "Morph Identities"
    action = "morph"
    meshes_needed, roles = 3, "a pose source and two identities"

    identity_a: StringProperty(
        name="Identity A", description="Body at 0 (empty: the panel's identity target)"
    )
    identity_b: StringProperty(
        name="Identity B", description="Body at 1 (empty: the panel's second identity)"
    )
    pose_object: StringProperty(
        name="Pose Source", description="Pose of every body (empty: the panel's)"
    )
    samples: IntProperty(
        name="Samples",
        default=9,
        min=2,
        max=33,
        description="Bodies decoded between A and B; the slider blends neighbours",
    )
    placement: EnumProperty(name="Place Result", items=outputs.PLACEMENT_ITEMS, default="AT_SOURCE")
    ground: ground_property()

    def run(self, context) -> str:
        import numpy as np

        objs = inputs.pick_morph(context, self.identity_a, self.identity_b, self.pose_object)
        pose, ida, idb = objs
        core = dependencies.core()
        roles = ("pose source", "identity A", "identity B")
        with inputs.unmasked(*objs):
            dg = context.evaluated_depsgraph_get()
            read = [
                inputs.read_input(o, dg, r, context.scene) for o, r in zip(objs, roles, strict=True)
            ]
        (pose_b, pose_f), (a_b, a_f), (b_b, b_f) = read
        weights = np.linspace(0.0, 1.0, self.samples)
        model = dependencies.load_network(context)
        morphs = core.morph(
            pose_b,
            a_b,
            b_b,
            weights,
            ground=self.ground.lower(),
            model=model,
            pose_faces=pose_f,
            identity_a_faces=a_f,
            identity_b_faces=b_f,
        )
        if a_f is None:
            morphs = core.to_identity_mesh(morphs, a_b)
        name = f"{ida.name} to {idb.name} in {pose.name}"
        made = outputs.new_result_object(context, ida, name, pose, morphs.shape[1])
        obj = made.obj
        try:
            self.drive_keys(made, morphs, weights, ida, idb)
            outputs.finish(context, obj, pose, ida, self.placement, "NETWORK", identity_b=idb.name)
        except Exception:
            outputs.remove_object(obj)
            raise
        return f"NIT: made {obj.name!r}; animate its {MORPH_PROPERTY!r} property from 0 to 1"

    def drive_keys(self, made, morphs, weights, ida, idb) -> None:
        """A shape key per sample, each driven by a tent of the slider, so that neighbouring
        samples blend linearly."""
        obj = made.obj
        obj[MORPH_PROPERTY] = 0.0
        ui = obj.id_properties_ui(MORPH_PROPERTY)
        ui.update(
            min=0.0,
            max=1.0,
            soft_min=0.0,
            soft_max=1.0,
            description=f"0: {ida.name}, 1: {idb.name}",
        )
        last = self.samples - 1
        for k in range(self.samples):
            kb = outputs.add_shape_key(made, f"NIT morph {weights[k]:.3f}", morphs[k], 0.0)
            kb.slider_max = 1.0
            drv = kb.driver_add("value").driver
            drv.type = "SCRIPTED"
            var = drv.variables.new()
            var.name, var.type = "w", "SINGLE_PROP"
            var.targets[0].id_type = "OBJECT"
            var.targets[0].id = obj
            var.targets[0].data_path = f'["{MORPH_PROPERTY}"]'
            drv.expression = f"max(0.0, 1.0 - abs(w * {last} - {k}))"
