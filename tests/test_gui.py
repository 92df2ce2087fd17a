"""The panel in a real Blender window: Debian's Blender 3.4.1 under Xvfb, the add-on enabled as a
legacy add-on from a fresh user folder, torch given to it through the add-on's own dependency folder.
tests/gui/blender_gui_driver.py does the clicking inside Blender; this checks what it reports and the
screenshot it takes. Set NIT_GUI_SCREENSHOT=path to keep the screenshot (the README's is made so)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import sysconfig
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SKIP_FOR_NIT_SITE = {"bpy", "__pycache__", "_pytest", "pytest", "ruff", "anny", "warp"}
WIDTH, HEIGHT = 1600, 1000


def _missing() -> str | None:
    for exe in ("blender", "Xvfb"):
        if shutil.which(exe) is None:
            return f"{exe} is not installed (`apt-get install blender xvfb`; .ci/run installs them)"
    return None


def _blender_ext() -> Path | None:
    for d in sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]:
        hits = list(Path(d).glob("bpy/*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
        if hits:
            return hits[0]
    return None


def _free_display() -> int:
    for n in range(90, 140):
        if not Path(f"/tmp/.X11-unix/X{n}").exists() and not Path(f"/tmp/.X{n}-lock").exists():
            return n
    raise RuntimeError("no free X display number in 90-139")


def _install_addon(user: Path) -> None:
    """The add-on as Blender's tool packs it, unpacked as a legacy add-on, and this environment's
    packages (torch, numpy, scipy, safetensors) linked into the add-on's legacy dependency folder."""
    ext = _blender_ext()
    if ext is None:
        pytest.skip("the bpy wheel (for Blender's extension build tool) is not installed")
    out = user / "zip"
    out.mkdir()
    b = subprocess.run([sys.executable, str(ext), "build", "--source-dir", str(ROOT), "--output-dir", str(out)],
                       capture_output=True, text=True)  # fmt: skip
    assert b.returncode == 0, b.stdout + b.stderr
    addon = user / "scripts" / "addons" / "nit"
    addon.mkdir(parents=True)
    zipfile.ZipFile(next(out.glob("*.zip"))).extractall(addon)
    site = user / "scripts" / "nit_site"  # operators/_site.py: the legacy add-on's dependency folder
    site.mkdir()
    for p in Path(sysconfig.get_paths()["purelib"]).iterdir():
        if p.name.split("-")[0] not in SKIP_FOR_NIT_SITE and not p.name.endswith(".pth") and "__editable__" not in p.name:
            (site / p.name).symlink_to(p)


@pytest.fixture(scope="module")
def gui_run(tmp_path_factory):
    reason = _missing()
    if reason:
        pytest.skip(reason)
    user = tmp_path_factory.mktemp("blender34")
    _install_addon(user)
    (user / "config").mkdir()
    display = _free_display()
    report, shot = user / "report.json", user / "screenshot.png"
    xvfb = subprocess.Popen(["Xvfb", f":{display}", "-screen", "0", f"{WIDTH}x{HEIGHT}x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)  # fmt: skip
    blender = None
    try:
        for _ in range(50):
            if Path(f"/tmp/.X11-unix/X{display}").exists():
                break
            time.sleep(0.1)
        env = dict(os.environ, DISPLAY=f":{display}", BLENDER_USER_SCRIPTS=str(user / "scripts"),
                   BLENDER_USER_CONFIG=str(user / "config"), PYTHONNOUSERSITE="1")  # fmt: skip
        env.pop("BLENDER_USER_RESOURCES", None)
        cmd = ["blender", "--factory-startup", "--enable-event-simulate", "--python",
               str(ROOT / "tests" / "gui" / "blender_gui_driver.py"), "--", str(report), str(shot), str(ROOT)]  # fmt: skip
        blender = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                   start_new_session=True)  # fmt: skip
        log, _ = blender.communicate(timeout=300)
    finally:
        for proc in (blender, xvfb):  # always stop Blender and Xvfb, whatever happened
            if proc is not None and proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    assert report.exists(), f"Blender wrote no report; its output:\n{log[-3000:]}"
    rep = json.loads(report.read_text())
    keep = os.environ.get("NIT_GUI_SCREENSHOT")
    if keep and shot.exists():
        shutil.copy(shot, keep)
    return rep, shot, log


def test_the_transfer_runs_through_the_panel(gui_run):
    rep, _, log = gui_run
    assert rep["errors"] == [], rep["errors"]
    assert rep["enabled"] and rep["blender"].startswith(("3.", "4."))
    assert rep["nit_tab_open"] and rep["drawn"]["panel"] > 0  # the panel's draw() ran in the window
    assert rep["operator"] == ["FINISHED"]
    assert rep["result"] and rep["shape_keys"] == ["Basis", "NIT transfer"]


def test_the_screenshot_is_a_real_picture_of_the_window(gui_run):
    from PIL import Image

    _, shot, _ = gui_run
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = np.asarray(Image.open(shot).convert("RGB"))
    assert img.shape[:2] == (HEIGHT, WIDTH)
    assert img.std() > 10  # not blank
    assert len(np.unique(img.reshape(-1, 3)[::7], axis=0)) > 200  # a UI, not a flat fill
