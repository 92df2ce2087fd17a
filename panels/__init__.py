# SPDX-License-Identifier: GPL-3.0-or-later
"""The NIT tab of the 3D viewport's sidebar, the scene settings it edits, and the add-on
preferences."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, PointerProperty, StringProperty

from ..operators import _common as C
from ..operators.retarget import FINETUNE_ITEMS, OUTPUT_ITEMS

DRAWN = {"panel": 0, "preferences": 0}  # how often each has drawn: the GUI test reads it


def _is_mesh(_self, obj) -> bool:
    return obj.type == "MESH"


_DEVICE_ITEMS = [
    ("cpu", "CPU", "Run the network on the processor")
]  # kept alive: Blender needs the strings


def _devices(_self, _context):
    if len(_DEVICE_ITEMS) == 1 and "torch" in __import__("sys").modules:
        import torch

        if torch.cuda.is_available():
            _DEVICE_ITEMS.append(
                ("cuda", "CUDA", f"Run the network on {torch.cuda.get_device_name(0)}")
            )
    return _DEVICE_ITEMS


class NITSettings(bpy.types.PropertyGroup):
    """The panel's inputs, stored in the scene (``scene.nit``)."""

    pose_object: PointerProperty(
        name="Pose Source",
        type=bpy.types.Object,
        poll=_is_mesh,
        description="The character whose pose (or animation) is copied",
    )
    identity_object: PointerProperty(
        name="Identity",
        type=bpy.types.Object,
        poll=_is_mesh,
        description="The character whose body shape is kept",
    )
    identity_b: PointerProperty(
        name="Morph To",
        type=bpy.types.Object,
        poll=_is_mesh,
        description="Second identity for Morph Identities (the slider's 1 end)",
    )
    method: EnumProperty(name="Method", items=C.METHOD_ITEMS, default="NETWORK")
    placement: EnumProperty(name="Place Result", items=C.PLACEMENT_ITEMS, default="AT_SOURCE")
    finetune_steps: IntProperty(
        name="Fine-tune Steps",
        default=-1,
        min=-1,
        soft_max=200,
        description="Test-time fine-tuning steps; -1: the preferences' default",
    )
    finetune: EnumProperty(name="Fine-tune", items=FINETUNE_ITEMS, default="identity")
    refine: BoolProperty(
        name="Refine",
        default=True,
        description="Transfer: average four answers (direct, mirrored, reverse), ~0.2 s more",
    )
    refine_animation: BoolProperty(
        name="Refine Frames",
        default=False,
        description="Retarget: refine every frame (~0.2 s a frame more)",
    )
    output: EnumProperty(name="Output", items=OUTPUT_ITEMS, default="AUTO")
    use_scene_range: BoolProperty(
        name="Scene Frame Range", default=True, description="Retarget the scene's frame range"
    )
    frame_start: IntProperty(name="Start", default=1)
    frame_end: IntProperty(name="End", default=250)


def pair_problem(s, second=None) -> str | None:
    """Why the panel's inputs cannot run (for greying a button), or None."""
    if s.pose_object is None:
        return "Pick a pose source"
    if s.identity_object is None:
        return "Pick an identity"
    if s.pose_object == s.identity_object:
        return "Pick two different objects"
    for obj, role in ((s.pose_object, "Pose source"), (s.identity_object, "Identity")):
        n = len(obj.data.vertices)
        if not C.is_body_count(n):
            return f"{role}: {n:,} vertices, not a NIT body"
    if second == "morph":
        if s.identity_b is None:
            return "Set Morph To first"
        if s.identity_b == s.identity_object:
            return "Morph To is the identity"
        n = len(s.identity_b.data.vertices)
        if not C.is_body_count(n):
            return f"Morph To: {n:,} vertices, not a NIT body"
    return None


def has_animation(obj) -> bool:
    """Whether anything animates the object's mesh: its own action, shape-key animation, an animated
    armature, or a mesh cache."""
    key = obj.data.shape_keys
    if (
        obj.animation_data
        and obj.animation_data.action
        or key
        and key.animation_data
        and (key.animation_data.action or key.animation_data.drivers)
    ):
        return True
    for mod in obj.modifiers:
        if mod.type == "MESH_CACHE":
            return True
        rig = getattr(mod, "object", None) if mod.type == "ARMATURE" else None
        if rig is not None and rig.animation_data and rig.animation_data.action:
            return True
    parent = obj.parent
    return bool(parent is not None and parent.animation_data and parent.animation_data.action)


def _button(layout, enabled: bool, reason: str | None, op: str, text: str, icon: str):
    col = layout.column(align=True)
    col.enabled = enabled
    btn = col.operator(op, text=text, icon=icon)
    if reason and not enabled:
        layout.label(text=reason, icon="INFO")
    return btn


class NIT_PT_sidebar(bpy.types.Panel):
    bl_label = "Neural Identity Transfer"
    bl_idname = "NIT_PT_sidebar"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "NIT"

    def draw(self, context):
        DRAWN["panel"] += 1
        layout = self.layout
        s = C.settings(context)
        if s is None:
            layout.label(text="NIT settings are not registered", icon="ERROR")
            return
        missing_network, missing_prior = C.missing_dependencies(), C.missing_dependencies("PRIOR")
        missing = missing_prior if s.method == "PRIOR" else missing_network
        box = layout.box()
        if missing_network:
            box.label(text=f"Missing: {', '.join(missing_network)}", icon="ERROR")
            if not missing_prior:  # numpy is there: the geometric prior works already
                box.label(text="Geometric prior: ready", icon="CHECKMARK")
            box.operator("nit.install_dependencies", icon="IMPORT")
        else:
            box.label(text=f"PyTorch {C.torch_version().split('+')[0]} ready", icon="CHECKMARK")

        col = layout.column(align=True)
        col.label(text="Pose Source (whose pose):")
        col.prop(s, "pose_object", text="", icon="ARMATURE_DATA")
        col.label(text="Identity (whose body):")
        col.prop(s, "identity_object", text="", icon="USER")
        col = layout.column(align=True)
        col.prop(s, "method", text="")
        col.prop(s, "placement", text="")
        row = col.row(align=True)
        row.enabled = s.method == "NETWORK"
        row.prop(s, "finetune_steps", text="Fine-tune Steps")
        if s.finetune_steps < 0 and s.method == "NETWORK":
            col.label(text=f"-1: default ({C.default_finetune_steps(context)} steps)")
        row = col.row(align=True)
        row.enabled = s.method == "NETWORK"
        row.prop(s, "refine")

        need = (
            "Install, or pick Geometric prior"
            if s.method == "NETWORK"
            else "Install dependencies first"
        )
        problem = pair_problem(s) or (need if missing else None)
        op = _button(
            layout,
            problem is None,
            problem,
            "nit.transfer_identity",
            "Transfer Identity",
            "MOD_ARMATURE",
        )
        op.pose_object = s.pose_object.name if s.pose_object else ""
        op.identity_object = s.identity_object.name if s.identity_object else ""
        op.finetune_steps, op.method, op.placement = s.finetune_steps, s.method, s.placement
        op.refine = s.refine

        box = layout.box()
        box.label(text="Animation", icon="ACTION")
        if s.pose_object is not None and not has_animation(s.pose_object):
            box.label(text="Source not animated", icon="INFO")
        col = box.column(align=True)
        col.prop(s, "finetune", text="")
        sub = col.row(align=True)
        sub.enabled = s.method == "NETWORK"
        sub.prop(s, "refine_animation")
        col.prop(s, "output", text="")
        box.prop(s, "use_scene_range")
        scene = context.scene
        row = box.row(align=True)
        if s.use_scene_range:
            row.label(text=f"Frames {scene.frame_start} - {scene.frame_end}")
        else:
            row.prop(s, "frame_start")
            row.prop(s, "frame_end")
        start, end = (
            (scene.frame_start, scene.frame_end)
            if s.use_scene_range
            else (s.frame_start, s.frame_end)
        )
        anim_problem = problem or (
            f"End frame {end} is before start {start}" if end < start else None
        )
        op = _button(
            box,
            anim_problem is None,
            anim_problem,
            "nit.retarget_animation",
            "Retarget Animation",
            "RENDER_ANIMATION",
        )
        op.pose_object = s.pose_object.name if s.pose_object else ""
        op.identity_object = s.identity_object.name if s.identity_object else ""
        op.finetune, op.output, op.method, op.finetune_steps = (
            s.finetune,
            s.output,
            s.method,
            s.finetune_steps,
        )
        op.placement, op.refine = s.placement, s.refine_animation
        if not s.use_scene_range:
            op.frame_start, op.frame_end = s.frame_start, s.frame_end

        box = layout.box()
        box.label(text="Morph", icon="SHAPEKEY_DATA")
        box.label(text="Morph To (second identity):")
        box.prop(s, "identity_b", text="", icon="USER")
        morph_problem = pair_problem(s, "morph") or (
            "Install dependencies first" if missing_network else None
        )
        if morph_problem is None and s.method != "NETWORK":
            morph_problem = "Needs the Neural method"
        op = _button(
            box,
            morph_problem is None,
            morph_problem,
            "nit.morph_identity",
            "Morph Identities",
            "SHAPEKEY_DATA",
        )
        op.identity_a = s.identity_object.name if s.identity_object else ""
        op.identity_b = s.identity_b.name if s.identity_b else ""
        op.pose_object = s.pose_object.name if s.pose_object else ""
        op.placement = s.placement


class NITPreferences(bpy.types.AddonPreferences):
    bl_idname = C.ROOT_PACKAGE

    device: EnumProperty(name="Device", items=_devices, description="Where the network runs")
    finetune_steps: IntProperty(
        name="Default Fine-tune Steps",
        default=50,
        min=0,
        soft_max=200,
        description="Used where an operator's fine-tune steps are -1 (paper: 50)",
    )
    weights_path: StringProperty(
        name="Weights",
        subtype="FILE_PATH",
        default="",
        description="A NIT .safetensors weights file; empty: the shipped weights",
    )
    torch_variant: EnumProperty(
        name="PyTorch Build",
        default="CPU",
        items=[
            ("CPU", "CPU only (about 200 MB)", "PyTorch's CPU wheels"),
            (
                "DEFAULT",
                "PyPI default (CUDA on Linux, GBs)",
                "PyPI's torch: CUDA on Linux, CPU-only elsewhere",
            ),
        ],
    )

    def draw(self, context):
        DRAWN["preferences"] += 1
        layout = self.layout
        layout.prop(self, "device")
        layout.prop(self, "finetune_steps")
        layout.prop(self, "weights_path")
        if not self.weights_path:
            layout.label(text="Using the shipped weights", icon="INFO")
        box = layout.box()
        version = C.torch_version()
        if version:
            box.label(text=f"PyTorch {version} found", icon="CHECKMARK")
        else:
            box.label(text=f"Missing: {', '.join(C.missing_dependencies())}", icon="ERROR")
        box.prop(self, "torch_variant")
        box.operator("nit.install_dependencies", icon="IMPORT")
        box.label(text=f"Installs into {C.site_folder()}")


CLASSES = (NITSettings, NITPreferences, NIT_PT_sidebar)
