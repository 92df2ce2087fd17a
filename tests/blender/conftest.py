"""The bpy wheel's tests share one Blender (the wheel is one per process): a throw-away user folder
set before bpy is imported, the extension built by Blender's own tool and installed once, and the
core beside it. ``kit.py`` has the helpers that build and read scenes."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
# before bpy is imported: nothing touches the real profile
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="nit-blender-user-"))
ADDON = "bl_ext.user_default.nit"


def blender_ext() -> str:
    import bpy

    return os.path.join(
        bpy.utils.system_resource("SCRIPTS"), "addons_core", "bl_pkg", "cli", "blender_ext.py"
    )


@pytest.fixture(scope="session")
def zip_path(tmp_path_factory):
    """NIT's extension zip, validated and built by Blender's own tool."""
    pytest.importorskip("bpy")
    out = tmp_path_factory.mktemp("zip")
    v = subprocess.run(
        [sys.executable, blender_ext(), "validate", str(ROOT)], capture_output=True, text=True
    )
    assert v.returncode == 0, v.stdout + v.stderr
    cmd = [
        sys.executable,
        blender_ext(),
        "build",
        "--source-dir",
        str(ROOT),
        "--output-dir",
        str(out),
    ]
    b = subprocess.run(cmd, capture_output=True, text=True)
    assert b.returncode == 0, b.stdout + b.stderr
    (z,) = out.glob("nit-*.zip")
    return z


@pytest.fixture(scope="session")
def addon(zip_path):
    """The extension, installed into the user folder and enabled."""
    import importlib

    import bpy

    r = bpy.ops.extensions.package_install_files(
        filepath=str(zip_path), repo="user_default", enable_on_install=True
    )
    assert r == {"FINISHED"}
    assert ADDON in bpy.context.preferences.addons
    return importlib.import_module(ADDON)


@pytest.fixture(scope="session")
def core():
    import nit_addon

    return nit_addon, nit_addon.load_samples(), nit_addon.load_template()


@pytest.fixture
def scene(addon, core):
    """An empty scene with the extension enabled."""
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    assert ADDON in bpy.context.preferences.addons
    return bpy.context.scene
