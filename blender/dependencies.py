# SPDX-License-Identifier: GPL-3.0-or-later
"""What each method needs and whether Blender's Python has it, the core once it does, and the
network that the add-on preferences name. Importing the core's front door needs nothing; its
functions need numpy, and the network torch, which ``core`` checks before handing it out."""

from __future__ import annotations

import importlib.metadata
import importlib.util
import sys

import bpy

from .. import nit_addon as nit
from . import NitError
from .site import ROOT_PACKAGE

DEPENDENCIES = ("numpy", *nit.NETWORK_REQUIREMENTS)
PRIOR_DEPENDENCIES = ("numpy",)  # the geometric prior runs on Blender's own numpy


def missing_dependencies(method: str = "NETWORK") -> list[str]:
    """The dependencies of a method ("NETWORK" or "PRIOR") that cannot be imported (cheap:
    imported ones are not looked up again)."""

    def missing(m: str) -> bool:
        if sys.modules.get(m) is not None:
            return False
        if m in sys.modules:  # None: imports of it are blocked
            return True
        try:
            return importlib.util.find_spec(m) is None
        except (ImportError, ValueError):
            return True

    return [m for m in (PRIOR_DEPENDENCIES if method == "PRIOR" else DEPENDENCIES) if missing(m)]


def torch_version() -> str | None:
    """The installed torch's version, from its metadata (cheap enough for a panel's draw)."""
    if missing_dependencies():
        return None
    try:
        return importlib.metadata.version("torch")
    except importlib.metadata.PackageNotFoundError:
        return getattr(sys.modules.get("torch"), "__version__", "unknown version")


def core(method: str = "NETWORK"):
    """The core's front door (``nit_addon``), or a NitError that says how to get what the method
    needs. The geometric prior ("PRIOR") needs numpy alone; the network needs torch too."""
    missing = missing_dependencies(method)
    if missing:
        what = "geometric prior" if method == "PRIOR" else "network"
        hint = ""
        if "numpy" not in missing:
            hint = " (or choose the Geometric prior method, which needs only numpy)"
        raise NitError(
            f"NIT's {what} needs {', '.join(missing)}, which Blender's Python cannot import: use "
            f"Install Dependencies in the NIT panel or the add-on preferences{hint}",
            short="Install, or pick Geometric prior" if hint else "Install dependencies first",
        )
    return nit


def preferences(context=None):
    context = context or bpy.context
    addon = context.preferences.addons.get(ROOT_PACKAGE)
    return addon.preferences if addon is not None else None


def default_finetune_steps(context=None, one: bool = False) -> int:
    """The fine-tune steps that an operator's -1 stands for: an animation's, the preferences';
    ``one`` transfer's, the core's (``TRANSFER_FINETUNE_STEPS``: refined, not fine-tuned)."""
    if one:
        return nit.TRANSFER_FINETUNE_STEPS
    prefs = preferences(context)
    return int(prefs.finetune_steps) if prefs is not None else nit.DEFAULT_FINETUNE_STEPS


def finetune_steps(context, requested: int, one: bool = False) -> int:
    """An operator's fine-tune steps: -1 means the default (``default_finetune_steps``)."""
    return requested if requested >= 0 else default_finetune_steps(context, one)


def load_network(context=None):
    """The network that the preferences name (the shipped weights by default) on their device; the
    core keeps it loaded until the file changes."""
    core()
    prefs = preferences(context)
    path = None
    if prefs is not None and prefs.weights_path:
        path = bpy.path.abspath(prefs.weights_path)
    device = (prefs.device if prefs is not None else "") or "cpu"
    try:
        return nit.load_model(path, device=device)
    except nit.WeightsError as e:
        raise NitError(
            f"{e}. Choose another weights file in the preferences, or use the Geometric prior "
            "method, which needs no weights"
        ) from e
    except ValueError as e:  # a device torch cannot use
        raise NitError(f"{e}: choose CPU in the add-on preferences") from e
