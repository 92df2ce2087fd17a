# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender operators over nit_addon: thin adapters that read meshes from the scene, call the
core's front door and write new objects (``blender/`` holds what they share). Every operator runs
from Python and ``blender --background`` with its inputs as properties; ``execute`` is
synchronous, and modal wrappers exist only for the UI."""

from .install import NIT_OT_install_dependencies
from .morph import NIT_OT_morph_identity
from .register import NIT_OT_register_mesh
from .retarget import NIT_OT_retarget_animation
from .transfer import NIT_OT_transfer_identity

CLASSES = (
    NIT_OT_transfer_identity,
    NIT_OT_retarget_animation,
    NIT_OT_morph_identity,
    NIT_OT_register_mesh,
    NIT_OT_install_dependencies,
)
