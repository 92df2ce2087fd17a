# SPDX-License-Identifier: GPL-3.0-or-later
"""NIT as a Blender extension: registers the classes that ``operators/`` and ``panels/`` define.

The core (``nit_addon``) never imports bpy; the operators and panels are thin adapters over it.
"""

from . import operators, panels

CLASSES = (*operators.CLASSES, *panels.CLASSES)


def register():
    import bpy

    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    import bpy

    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
