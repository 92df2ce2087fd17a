# SPDX-License-Identifier: GPL-3.0-or-later
"""NIT as a Blender extension (4.2+, blender_manifest.toml) or a legacy add-on (3.4 - 4.1,
bl_info): registers the classes that ``operators/`` and ``panels/`` define, and the scene settings.

The core (``nit_addon``) never imports bpy; the operators and panels are thin adapters over its
front door, with what they share in ``blender/``. Nothing here imports numpy or torch: without them
the panel still draws and offers to install them.
"""

bl_info = {
    "name": "NIT: Neural Identity Transfer",
    "description": "Put one character's body into another character's pose",
    "author": "NIT developers",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "3D Viewport > Sidebar > NIT",
    "category": "Animation",
}

# imports only bpy: puts the installed dependencies on sys.path
from .blender import site  # noqa: E402

site.add_site_to_path()  # before anything imports numpy, which Debian's Blender 3.4 lacks
site.keep_triton_out()
from . import operators, panels  # noqa: E402
from .blender import scene  # noqa: E402, F401  (public: bodies and animations from arrays)

CLASSES = (*operators.CLASSES, *panels.CLASSES)


def register():
    import bpy

    site.add_site_to_path()
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.nit = bpy.props.PointerProperty(type=panels.NITSettings)
    for menu, draw in panels.MENUS:
        menu.append(draw)


def unregister():
    import bpy

    for menu, draw in panels.MENUS:
        menu.remove(draw)
    del bpy.types.Scene.nit
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
    site.remove_site_from_path()
