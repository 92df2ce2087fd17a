# SPDX-License-Identifier: GPL-3.0-or-later
"""nit.transfer_identity and nit.morph_identity: one pose, a new object."""

from __future__ import annotations

import traceback
from typing import TYPE_CHECKING

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from . import _common as C

if TYPE_CHECKING:
    import numpy as np

MORPH_PROPERTY = "nit_morph"


def report_failure(op, e: Exception, what: str) -> set[str]:
    """Report a failure as one readable line; unexpected ones also print their traceback to the
    console."""
    if isinstance(e, C.NitError):
        op.report({"ERROR"}, str(e))
    else:
        traceback.print_exc()
        op.report({"ERROR"}, f"NIT {what} failed ({type(e).__name__}: {e}); nothing was created")
    return {"CANCELLED"}


def identity_basis(identity_world: np.ndarray, identity, pose) -> np.ndarray:
    """The identity's own shape, moved by the offset between the two objects: the result's Basis."""
    import numpy as np

    shift = np.array(pose.matrix_world.translation) - np.array(identity.matrix_world.translation)
    return identity_world + shift


def tag(obj, **fields) -> None:
    for k, v in fields.items():
        obj[f"nit_{k}"] = v


def make_active(context, obj) -> None:
    for o in context.selected_objects:
        o.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj


def finish(context, obj, pose, placement: str, **fields) -> None:
    """The last steps of every result: its provenance, its place, and the selection on it."""
    tag(obj, **fields)
    C.place(obj, pose, placement)
    make_active(context, obj)


class NIT_OT_transfer_identity(bpy.types.Operator):
    """Make a new object: the identity target's body in the pose source's pose"""

    bl_idname = "nit.transfer_identity"
    bl_label = "Transfer Identity"
    bl_options = {"REGISTER", "UNDO"}

    pose_object: StringProperty(
        name="Pose Source",
        description="Object whose pose is copied (empty: the "
        "panel's picker, else the selected object that is not active)",
    )
    identity_object: StringProperty(
        name="Identity Target",
        description="Object whose body is kept (empty: the panel's picker, else the active object)",
    )
    finetune_steps: IntProperty(
        name="Fine-tune Steps",
        default=-1,
        min=-1,
        soft_max=200,
        description="Test-time fine-tuning steps; -1: the add-on preferences' default; 0: none",
    )
    refine: BoolProperty(name="Refine", default=True, description=C.REFINE_DESCRIPTION)
    method: EnumProperty(name="Method", items=C.METHOD_ITEMS, default="NETWORK")
    placement: EnumProperty(name="Place Result", items=C.PLACEMENT_ITEMS, default="AT_SOURCE")

    def execute(self, context):
        try:
            obj = self.run(context)
        except Exception as e:
            return report_failure(self, e, "transfer")
        self.report({"INFO"}, f"NIT: made {obj.name!r}")
        return {"FINISHED"}

    def run(self, context):
        pose, ident = C.pick_pair(context, self.pose_object, self.identity_object)
        nit = C.core(self.method)
        dg = context.evaluated_depsgraph_get()
        _, pose_b = C.read_body(nit, pose, dg, "pose source")
        ident_w, ident_b = C.read_body(nit, ident, dg, "identity target")
        steps = C.finetune_steps(context, self.finetune_steps)
        if self.method == "PRIOR":
            result = nit.prior_transfer(pose_b, ident_b)
        else:
            result = nit.transfer(
                pose_b,
                ident_b,
                finetune_steps=steps,
                model=C.load_network(context),
                refine=self.refine,
            )
        result = C.result_to_mesh(nit, result, ident_w)
        obj = C.new_result_object(
            context,
            ident,
            C.result_name(ident, pose, self.method),
            pose,
            identity_basis(ident_w, ident, pose),
        )
        try:
            C.add_shape_key(obj, "NIT transfer", result, 1.0)
            finish(
                context,
                obj,
                pose,
                self.placement,
                pose_source=pose.name,
                identity=ident.name,
                method=self.method,
                finetune_steps=steps if self.method == "NETWORK" else 0,
                refine=self.refine and self.method == "NETWORK",
            )
        except Exception:
            C.remove_object(obj)
            raise
        return obj


class NIT_OT_morph_identity(bpy.types.Operator):
    """Make a new object in the pose source's pose whose body slides from identity A to identity B
    (the network's identity codes interpolated), driven by its keyframeable "nit_morph" property"""

    bl_idname = "nit.morph_identity"
    bl_label = "Morph Identities"
    bl_options = {"REGISTER", "UNDO"}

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
    placement: EnumProperty(name="Place Result", items=C.PLACEMENT_ITEMS, default="AT_SOURCE")

    def execute(self, context):
        try:
            obj = self.run(context)
        except Exception as e:
            return report_failure(self, e, "morph")
        self.report(
            {"INFO"}, f"NIT: made {obj.name!r}; animate its {MORPH_PROPERTY!r} property from 0 to 1"
        )
        return {"FINISHED"}

    def run(self, context):
        s = C.settings(context)
        a_name = self.identity_a or (s.identity_object.name if s and s.identity_object else "")
        b_name = self.identity_b or (s.identity_b.name if s and s.identity_b else "")
        p_name = self.pose_object or (s.pose_object.name if s and s.pose_object else "")
        for name, role in ((a_name, "identity A"), (b_name, "identity B"), (p_name, "pose source")):
            if not name:
                raise C.NitError(f"no {role}: set it in the NIT panel or pass its name")
        roles = ("pose source", "identity A", "identity B")
        objs = [C.find_object(n, r) for n, r in zip((p_name, a_name, b_name), roles, strict=True)]
        pose, ida, idb = objs
        if ida == idb:
            raise C.NitError(f"{ida.name!r} is both identity A and identity B; pick two characters")
        objs = [C.body_object(o.name, r) for o, r in zip(objs, roles, strict=True)]
        nit = C.core()
        dg = context.evaluated_depsgraph_get()
        worlds, bodies = zip(
            *(C.read_body(nit, o, dg, r) for o, r in zip(objs, roles, strict=True)), strict=True
        )
        import numpy as np

        weights = np.linspace(0.0, 1.0, self.samples)
        morphs = nit.api.morph(
            bodies[0], bodies[1], bodies[2], weights, model=C.load_network(context)
        )
        morphs = [C.result_to_mesh(nit, m, worlds[1]) for m in morphs]
        obj = C.new_result_object(
            context, ida, f"{ida.name} to {idb.name} in {pose.name}", pose, morphs[0]
        )
        try:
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
            for k in range(1, self.samples):
                kb = C.add_shape_key(obj, f"NIT morph {weights[k]:.3f}", morphs[k], 0.0)
                kb.slider_max = 1.0
                fc = kb.driver_add("value")
                drv = fc.driver
                drv.type = "SCRIPTED"
                var = drv.variables.new()
                var.name, var.type = "w", "SINGLE_PROP"
                var.targets[0].id_type = "OBJECT"
                var.targets[0].id = obj
                var.targets[0].data_path = f'["{MORPH_PROPERTY}"]'
                # a tent: neighbours blend linearly
                drv.expression = f"max(0.0, 1.0 - abs(w * {last} - {k}))"
            finish(
                context,
                obj,
                pose,
                self.placement,
                pose_source=pose.name,
                identity=ida.name,
                identity_b=idb.name,
                method="NETWORK",
            )
        except Exception:
            C.remove_object(obj)
            raise
        return obj
