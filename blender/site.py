# SPDX-License-Identifier: GPL-3.0-or-later
"""Where the dependency installer puts torch (and numpy where Blender has none), and putting that
folder on sys.path. Imports nothing but bpy, so that it works before the dependencies exist."""

import os
import sys

import bpy

# the add-on's package: "bl_ext.user_default.nit" as an extension, "nit" as a legacy add-on
ROOT_PACKAGE = __package__.rpartition(".")[0]


# the installed packages are built for one Python: Blender 5.1 moves to 3.13, and a 3.11 torch
# must not look installed there
PYTHON_TAG = f"py{sys.version_info.major}.{sys.version_info.minor}"


def site_folder(create: bool = False) -> str:
    """The folder for this Python's dependencies: in the extension's own user folder (4.2+), or
    under the user scripts for a legacy add-on (Blender 3.4 - 4.1, which has no
    extension_path_user)."""
    ext_path = getattr(bpy.utils, "extension_path_user", None)
    if ext_path is not None and ROOT_PACKAGE.startswith("bl_ext."):
        base = ext_path(ROOT_PACKAGE, path="site", create=create)
    else:
        base = os.path.join(bpy.utils.user_resource("SCRIPTS"), "nit_site")
    path = os.path.join(base, PYTHON_TAG)
    if create:
        os.makedirs(path, exist_ok=True)
    return path


def add_site_to_path() -> None:
    """The folder goes last on sys.path: Blender's own packages, and other extensions', are never
    shadowed by the copies of sympy, jinja2 or networkx that torch brings."""
    path = site_folder()
    if os.path.isdir(path) and path not in sys.path:
        sys.path.append(path)


def keep_triton_out() -> None:
    """Blender before 4.2 (Debian's 3.4.1 here) crashes when torch loads triton's native library,
    which PyPI's Linux torch brings along and which torch's optimiser imports on first use (seen: a
    segfault in triton/knobs.py on the first fine-tune). NIT never uses triton (it is for
    torch.compile on GPUs), so there its import is made to fail cleanly, before torch is loaded."""
    if bpy.app.version < (4, 2, 0) and "triton" not in sys.modules and "torch" not in sys.modules:
        sys.modules["triton"] = None


def remove_site_from_path() -> None:
    path = site_folder()
    while path in sys.path:
        sys.path.remove(path)
