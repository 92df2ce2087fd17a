# SPDX-License-Identifier: GPL-3.0-or-later
"""The NIT tab of the 3D viewport's sidebar, the scene settings it edits, and the add-on
preferences. Every choice and default comes from the core's names; whether a button can run is
asked of the operators' own resolver (``blender.inputs``)."""

from __future__ import annotations

import sys

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, PointerProperty, StringProperty

from .. import nit_addon as nit
from ..blender import NitError, dependencies, inputs
from ..blender.outputs import OUTPUT_ITEMS, PLACEMENT_ITEMS
from ..blender.progress import CURRENT
from ..blender.properties import (
    FINETUNE_ITEMS,
    METHOD_ITEMS,
    finetune_steps_property,
    ground_property,
)
from ..blender.site import ROOT_PACKAGE, site_folder


def _is_mesh(_self, obj) -> bool:
    return obj.type == "MESH"


# kept alive: Blender needs the strings
_DEVICE_ITEMS = [("cpu", "CPU", "Run the network on the processor")]


def _devices(_self, _context):
    if len(_DEVICE_ITEMS) == 1 and "torch" in sys.modules:
        import torch

        if torch.cuda.is_available():
            name = torch.cuda.get_device_name(0)
            _DEVICE_ITEMS.append(("cuda", "CUDA", f"Run the network on {name}"))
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
    method: EnumProperty(name="Method", items=METHOD_ITEMS, default=nit.DEFAULT_METHOD.upper())
    placement: EnumProperty(name="Place Result", items=PLACEMENT_ITEMS, default="AT_SOURCE")
    ground: ground_property()
    finetune_steps: finetune_steps_property()
    finetune: EnumProperty(
        name="Fine-tune", items=FINETUNE_ITEMS, default=nit.DEFAULT_FINETUNE_MODE
    )
    refine: BoolProperty(
        name="Refine", default=nit.REFINE_TRANSFER, description=nit.REFINE_DESCRIPTION
    )
    refine_animation: BoolProperty(
        name="Refine Frames",
        default=nit.REFINE_SEQUENCE,
        description="Retarget: refine every frame (about 0.2 s a frame more)",
    )
    output: EnumProperty(name="Output", items=OUTPUT_ITEMS, default="AUTO")
    use_scene_range: BoolProperty(
        name="Scene Frame Range", default=True, description="Retarget the scene's frame range"
    )
    frame_start: IntProperty(name="Start", default=1)
    frame_end: IntProperty(name="End", default=250)  # as a new scene's end frame


def has_animation(obj) -> bool:
    """Whether anything animates the object's mesh: its own action, shape-key animation, an
    animated armature, or a mesh cache."""
    key = obj.data.shape_keys
    if obj.animation_data and obj.animation_data.action:
        return True
    if key and key.animation_data and (key.animation_data.action or key.animation_data.drivers):
        return True
    for mod in obj.modifiers:
        if mod.type == "MESH_CACHE":
            return True
        rig = getattr(mod, "object", None) if mod.type == "ARMATURE" else None
        if rig is not None and rig.animation_data and rig.animation_data.action:
            return True
    parent = obj.parent
    return bool(parent is not None and parent.animation_data and parent.animation_data.action)


def _needs(method: str) -> str | None:
    """Why a method cannot run for want of dependencies (a short reason), or None."""
    try:
        dependencies.core(method)
    except NitError as e:
        return e.short
    return None


def _button(layout, reason: str | None, op: str, text: str, icon: str):
    """An operator button, greyed out with its reason below when ``reason`` is set."""
    col = layout.column(align=True)
    col.enabled = reason is None
    btn = col.operator(op, text=text, icon=icon)
    if reason:
        layout.label(text=reason, icon="INFO")
    return btn


def _names(s) -> tuple[str, str]:
    return (
        s.pose_object.name if s.pose_object else "",
        s.identity_object.name if s.identity_object else "",
    )


class _InTheNitTab:
    """Where every NIT panel lives: the 3D viewport's sidebar, the NIT tab."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "NIT"


class NIT_PT_sidebar(_InTheNitTab, bpy.types.Panel):
    """The NIT tab: dependencies, the two characters, the method and one transfer."""

    bl_label = "Neural Identity Transfer"
    bl_idname = "NIT_PT_sidebar"

    def draw(self, context):
        layout = self.layout
        s = inputs.settings(context)
        if s is None:
            layout.label(text="NIT settings are not registered", icon="ERROR")
            return
        missing_network = dependencies.missing_dependencies()
        missing_prior = dependencies.missing_dependencies("PRIOR")
        box = layout.box()
        if missing_network:
            box.label(text=f"Missing: {', '.join(missing_network)}", icon="ERROR")
            if not missing_prior:  # numpy is there: the geometric prior works already
                box.label(text="Geometric prior: ready", icon="CHECKMARK")
            box.operator("nit.install_dependencies", icon="IMPORT")
        else:
            version = dependencies.torch_version().split("+")[0]
            box.label(text=f"PyTorch {version} ready", icon="CHECKMARK")
        col = layout.column(align=True)
        col.label(text="Pose Source (whose pose):")
        col.prop(s, "pose_object", text="", icon="ARMATURE_DATA")
        col.label(text="Identity (whose body):")
        col.prop(s, "identity_object", text="", icon="USER")
        for obj in (s.pose_object, s.identity_object):
            status = inputs.registration_status(obj)
            if status is not None:  # a mesh of another topology
                row = col.row(align=True)
                row.label(text=f"{obj.name}: {status}", icon="MESH_DATA")
                op = row.operator("nit.register_mesh", text="", icon="FILE_REFRESH")
                op.object_name = obj.name
        col = layout.column(align=True)
        col.prop(s, "method", text="")
        col.prop(s, "placement", text="")
        col.prop(s, "ground", text="")
        network = s.method == "NETWORK"
        row = col.row(align=True)
        row.enabled = network
        row.prop(s, "finetune_steps", text="Fine-tune Steps")
        if s.finetune_steps < 0 and network:
            steps = dependencies.default_finetune_steps(context, one=True)
            col.label(text=f"-1: default ({steps} steps)")
        row = col.row(align=True)
        row.enabled = network
        row.prop(s, "refine")
        problem = inputs.problem(context) or _needs(s.method)
        op = _button(layout, problem, "nit.transfer_identity", "Transfer Identity", "MOD_ARMATURE")
        op.pose_object, op.identity_object = _names(s)
        op.finetune_steps, op.method, op.placement = s.finetune_steps, s.method, s.placement
        op.refine, op.ground = s.refine, s.ground


class NIT_PT_animation(_InTheNitTab, bpy.types.Panel):
    """The pose source's animation onto the identity, and the bake's progress."""

    bl_label = "Animation"
    bl_idname = "NIT_PT_animation"
    bl_parent_id = "NIT_PT_sidebar"

    def draw_header(self, _context):
        self.layout.label(icon="ACTION")

    def draw(self, context):
        s = inputs.settings(context)
        if s is None:
            return
        box = self.layout
        bake = CURRENT["bake"]
        if bake is not None:  # a retarget running in this window
            if hasattr(box, "progress"):  # Blender 4.0+
                box.progress(factor=bake[0], type="BAR", text=bake[1])
            else:
                box.label(text=bake[1], icon="TIME")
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
            start, end = scene.frame_start, scene.frame_end
        else:
            row.prop(s, "frame_start")
            row.prop(s, "frame_end")
            start, end = s.frame_start, s.frame_end
        problem = inputs.problem(context) or _needs(s.method)
        if problem is None and end < start:
            problem = f"End frame {end} is before start {start}"
        op = _button(
            box, problem, "nit.retarget_animation", "Retarget Animation", "RENDER_ANIMATION"
        )
        op.pose_object, op.identity_object = _names(s)
        op.finetune, op.output, op.method = s.finetune, s.output, s.method
        op.finetune_steps, op.placement = s.finetune_steps, s.placement
        op.refine, op.ground = s.refine_animation, s.ground
        if not s.use_scene_range:
            op.frame_start, op.frame_end = s.frame_start, s.frame_end


class NIT_PT_morph(_InTheNitTab, bpy.types.Panel):
    """A body that slides between two identities in the pose source's pose."""

    bl_label = "Morph"
    bl_idname = "NIT_PT_morph"
    bl_parent_id = "NIT_PT_sidebar"
    bl_options = {"DEFAULT_CLOSED"}

    def draw_header(self, _context):
        self.layout.label(icon="SHAPEKEY_DATA")

    def draw(self, context):
        s = inputs.settings(context)
        if s is None:
            return
        box = self.layout
        box.label(text="Morph To (second identity):")
        box.prop(s, "identity_b", text="", icon="USER")
        problem = inputs.problem(context, morph=True)
        if problem is None and dependencies.missing_dependencies():
            problem = "Install dependencies first"
        if problem is None and s.method != "NETWORK":
            problem = "Needs the Neural method"
        op = _button(box, problem, "nit.morph_identity", "Morph Identities", "SHAPEKEY_DATA")
        op.pose_object, op.identity_a = _names(s)
        op.identity_b = s.identity_b.name if s.identity_b else ""
        op.placement, op.ground = s.placement, s.ground


class NIT_MT_object(bpy.types.Menu):
    """Object > NIT: the operators, greyed with their reason where they cannot run."""

    bl_label = "NIT"
    bl_idname = "NIT_MT_object"

    def draw(self, _context):
        layout = self.layout
        layout.operator("nit.transfer_identity", icon="MOD_ARMATURE")
        layout.operator("nit.retarget_animation", icon="RENDER_ANIMATION")
        layout.operator("nit.morph_identity", icon="SHAPEKEY_DATA")


def draw_object_menu(self, _context):
    self.layout.menu(NIT_MT_object.bl_idname)


class NITPreferences(bpy.types.AddonPreferences):
    bl_idname = ROOT_PACKAGE

    device: EnumProperty(name="Device", items=_devices, description="Where the network runs")
    finetune_steps: IntProperty(
        name="Default Fine-tune Steps",
        default=nit.DEFAULT_FINETUNE_STEPS,
        min=0,
        soft_max=200,
        description="Used where Retarget Animation's fine-tune steps are -1 (the paper's value)",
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
        layout = self.layout
        layout.prop(self, "device")
        layout.prop(self, "finetune_steps")
        layout.prop(self, "weights_path")
        if not self.weights_path:
            layout.label(text="Using the shipped weights", icon="INFO")
        box = layout.box()
        version = dependencies.torch_version()
        if version:
            box.label(text=f"PyTorch {version} found", icon="CHECKMARK")
        else:
            missing = ", ".join(dependencies.missing_dependencies())
            box.label(text=f"Missing: {missing}", icon="ERROR")
        box.prop(self, "torch_variant")
        box.operator("nit.install_dependencies", icon="IMPORT")
        box.label(text=f"Installs into {site_folder()}")


CLASSES = (
    NITSettings,
    NITPreferences,
    NIT_PT_sidebar,
    NIT_PT_animation,
    NIT_PT_morph,
    NIT_MT_object,
)
MENUS = ((bpy.types.VIEW3D_MT_object, draw_object_menu),)
