# SPDX-License-Identifier: GPL-3.0-or-later
"""The operators' and the panel's dropdowns and shared properties, derived from the core's
names (``nit_addon.defaults``) so that every front end offers the same choices."""

from __future__ import annotations

from bpy.props import EnumProperty, IntProperty

from .. import nit_addon as nit

# Blender's enum identifiers are the core's names in capitals
METHOD_ITEMS = [(k.upper(), label, text) for k, (label, text) in nit.METHODS.items()]
FINETUNE_ITEMS = [(k, label, text) for k, (label, text) in nit.FINETUNE_MODES.items()]
GROUND_ITEMS = [(k.upper(), label, text) for k, (label, text) in nit.GROUNDS.items()]


def ground_property():
    """Where a result stands up and down: feet on the source's floor, or pelvis on its pelvis."""
    return EnumProperty(name="Ground", items=GROUND_ITEMS, default=nit.DEFAULT_GROUND.upper())


def finetune_steps_property(description: str = "Test-time fine-tuning steps"):
    """The fine-tune steps of an operator or of the panel: -1 stands for the default
    (``dependencies.default_finetune_steps``)."""
    return IntProperty(
        name="Fine-tune Steps",
        default=-1,
        min=-1,
        soft_max=200,
        description=f"{description}; -1: the default (one transfer: none, it measured no "
        "better; an animation: the add-on preferences'); 0: none",
    )
