"""One version: nit_addon.__version__, which pyproject reads, and which the extension's manifest
and the legacy add-on's bl_info repeat (Blender reads both without running any code)."""

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

import nit_addon

ROOT = Path(__file__).resolve().parents[2]


def test_the_manifest_bl_info_and_pyproject_agree_with_the_core():
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert manifest["version"] == nit_addon.__version__
    tree = ast.parse((ROOT / "__init__.py").read_text())
    (bl_info,) = [
        ast.literal_eval(node.value)
        for node in tree.body
        if isinstance(node, ast.Assign) and node.targets[0].id == "bl_info"
    ]
    assert ".".join(map(str, bl_info["version"])) == nit_addon.__version__
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert pyproject["project"]["dynamic"] == ["version"]
    assert pyproject["tool"]["setuptools"]["dynamic"]["version"] == {
        "attr": "nit_addon.__version__"
    }


def test_nit_version_and_python_m():
    r = subprocess.run(
        [sys.executable, "-m", "nit_addon", "--version"], capture_output=True, text=True
    )
    assert r.returncode == 0 and r.stdout.strip() == f"nit {nit_addon.__version__}"


def test_the_licence_is_the_gpl_everywhere():
    assert "GNU GENERAL PUBLIC LICENSE" in (ROOT / "LICENSE").read_text()[:200]
    assert "Version 3" in (ROOT / "LICENSE").read_text()[:200]
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert pyproject["project"]["license"] == "GPL-3.0-or-later"
    assert pyproject["project"]["license-files"] == ["LICENSE"]
    assert "GPL-3.0-or-later" in (ROOT / "README.md").read_text()


def test_the_blender_installer_pins_what_pyproject_pins():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    deps = pyproject["project"]["dependencies"]
    assert set(nit_addon.NETWORK_REQUIREMENTS.values()) <= set(deps)
    assert nit_addon.NUMPY_REQUIREMENT in deps
