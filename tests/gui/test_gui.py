"""The panel in a real Blender window: Debian's Blender 3.4.1 under Xvfb, the add-on enabled as a
legacy add-on from a fresh user folder, torch given to it through the add-on's own dependency
folder. tests/gui/blender_gui_driver.py does the clicking inside Blender; this checks what it
reports and the screenshot it takes. Set NIT_GUI_SCREENSHOT=path to keep the screenshot (the
README's is made so)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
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


def _start_xvfb() -> tuple[subprocess.Popen, int]:
    """Xvfb on a display it picks itself (``-displayfd``: it skips displays in use and clears
    the lock files of dead servers), and that display's number. Picking a number here had read a
    stale lock as a display in use, and every killed server left one: 50 runs used up 90-139."""
    read, write = os.pipe()
    xvfb = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", f"{WIDTH}x{HEIGHT}x24"]
        + ["-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        pass_fds=(write,),
        start_new_session=True,
    )
    os.close(write)
    with os.fdopen(read) as f:
        number = f.readline().strip()  # written once the server listens; empty if it died
    if not number.isdigit():
        _stop(xvfb)
        raise RuntimeError(f"Xvfb did not start (exit status {xvfb.poll()})")
    return xvfb, int(number)


def _stop(proc: subprocess.Popen) -> None:
    """Stop a process group: politely first (Xvfb removes its lock file and socket on SIGTERM,
    not on SIGKILL), then for sure."""
    if proc.poll() is not None:
        return
    os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def _install_addon(user: Path) -> None:
    """The add-on as Blender's tool packs it, unpacked as a legacy add-on, and this environment's
    packages (torch, numpy, scipy, safetensors) linked into the add-on's legacy dependency
    folder."""
    ext = _blender_ext()
    if ext is None:
        pytest.skip("the bpy wheel (for Blender's extension build tool) is not installed")
    out = user / "zip"
    out.mkdir()
    b = subprocess.run(
        [sys.executable, str(ext), "build", "--source-dir", str(ROOT), "--output-dir", str(out)],
        capture_output=True,
        text=True,
    )
    assert b.returncode == 0, b.stdout + b.stderr
    addon = user / "scripts" / "addons" / "nit"
    addon.mkdir(parents=True)
    zipfile.ZipFile(next(out.glob("*.zip"))).extractall(addon)
    # blender/site.py: the legacy add-on's dependency folder
    site = user / "scripts" / "nit_site" / f"py{sys.version_info.major}.{sys.version_info.minor}"
    site.mkdir(parents=True)
    for p in Path(sysconfig.get_paths()["purelib"]).iterdir():
        skip = (
            p.name.split("-")[0] in SKIP_FOR_NIT_SITE
            or p.name.endswith(".pth")
            or "__editable__" in p.name
        )
        if not skip:
            (site / p.name).symlink_to(p)


@pytest.fixture(scope="module")
def legacy_user(tmp_path_factory):
    """A fresh Blender user folder with the add-on installed as a legacy add-on."""
    reason = _missing()
    if reason:
        pytest.skip(reason)
    user = tmp_path_factory.mktemp("blender34")
    _install_addon(user)
    (user / "config").mkdir()
    return user


def _env(user: Path, **extra) -> dict:
    env = dict(
        os.environ,
        BLENDER_USER_SCRIPTS=str(user / "scripts"),
        BLENDER_USER_CONFIG=str(user / "config"),
        PYTHONNOUSERSITE="1",
        NIT_REPO=str(ROOT),
        **extra,
    )
    env.pop("BLENDER_USER_RESOURCES", None)
    return env


@pytest.fixture(scope="module")
def gui_run(legacy_user):
    user = legacy_user
    report, shot = user / "report.json", user / "screenshot.png"
    xvfb, display = _start_xvfb()
    blender = None
    try:
        env = _env(user, DISPLAY=f":{display}")
        driver = ROOT / "tests" / "gui" / "blender_gui_driver.py"
        cmd = [
            "blender",
            "--factory-startup",
            "--enable-event-simulate",
            "--python",
            str(driver),
            "--",
            str(report),
            str(shot),
            str(ROOT),
        ]
        blender = subprocess.Popen(
            cmd,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        log, _ = blender.communicate(timeout=600)
    finally:
        if blender is not None and blender.poll() is None:  # stopped whatever happened
            os.killpg(blender.pid, signal.SIGKILL)
            blender.wait()
        _stop(xvfb)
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
    assert rep["result"] and rep["shape_keys"] == ["Basis", "NIT transfer"], (
        json.dumps(rep) + log[-3000:]
    )


def test_the_modal_retarget_cancels_cleanly_and_finishes(gui_run):
    """Retarget Animation started as in the UI (modal, on a timer): Esc part-way leaves nothing and
    the scene on its frame; started again, it finishes with a shape key per frame (8 frames)."""
    rep, _, _ = gui_run
    assert rep["modal_start"] == ["RUNNING_MODAL"] and rep["modal_restart"] == ["RUNNING_MODAL"]
    assert rep["objects_added_by_cancelled_bake"] == 0 and rep["frame_after_cancel"] == 1
    assert rep["modal_result_keys"] == 9
    assert rep["after_undo"] == ["Bruno in Ada"]  # one undo removes the bake, and only the bake


def test_the_screenshot_is_a_real_picture_of_the_window(gui_run):
    from PIL import Image

    _, shot, _ = gui_run
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = np.asarray(Image.open(shot).convert("RGB"))
    assert img.shape[:2] == (HEIGHT, WIDTH)
    assert img.std() > 10  # not blank
    assert len(np.unique(img.reshape(-1, 3)[::7], axis=0)) > 200  # a UI, not a flat fill


def _blender_bg(user: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["blender", "-b", *args], env=_env(user), capture_output=True, text=True, timeout=600
    )


def test_blender_34_batch_script_retarget_and_morph(legacy_user, tmp_path):
    """Background Blender 3.4.1: the morph's drivers, then `blender -b IN.blend -P nit_batch.py --
    ...` retargeting three frames, read back from OUT.blend and compared with the core."""
    import nit_addon
    from nit_addon.samples import load_samples

    helper = str(ROOT / "tests" / "gui" / "blender34_background.py")
    blend_in, info = tmp_path / "in.blend", tmp_path / "info.json"
    r = _blender_bg(
        legacy_user,
        "--factory-startup",
        "--python",
        helper,
        "--",
        "build",
        str(blend_in),
        str(info),
    )
    assert info.exists(), r.stdout[-3000:] + r.stderr[-3000:]
    facts = json.loads(info.read_text())
    assert facts["morph_drivers_simple"] and facts["n_drivers"] == 3  # a key per sample
    s = load_samples()
    shift = np.float32([1.0, 0.0, 0.0])
    half = nit_addon.morph(s["walk"][1] + shift, s["rest"]["Bruno"], s["rest"]["Chloe"], [0.5])[0]
    assert np.abs(np.load(tmp_path / "info_morph.npy") - half).max() < 1e-4

    blend_out = tmp_path / "out.blend"
    r = _blender_bg(
        legacy_user,
        str(blend_in),
        "-P",
        str(ROOT / "nit_batch.py"),
        "--",
        "--pose-object",
        "Walker",
        "--identity-object",
        "Chloe",
        "--frames",
        "1-3",
        "--finetune",
        "none",
        "-o",
        str(blend_out),
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    baked = tmp_path / "baked.npz"
    r = _blender_bg(
        legacy_user,
        "--factory-startup",
        "--python",
        helper,
        "--",
        "read",
        str(blend_out),
        str(baked),
        "3",
    )
    assert baked.exists(), r.stdout[-3000:] + r.stderr[-3000:]
    got = np.load(baked)
    assert int(got["keys"]) == 4
    want = nit_addon.transfer_sequence(s["walk"][:3] + shift, s["rest"]["Chloe"], finetune="none")
    assert np.abs(got["frames"] - want).max() < 1e-4

    bad = _blender_bg(
        legacy_user,
        str(blend_in),
        "-P",
        str(ROOT / "nit_batch.py"),
        "--",
        "--pose-object",
        "Nobody",
        "--identity-object",
        "Chloe",
        "-o",
        str(tmp_path / "never.blend"),
    )
    assert bad.returncode == 1, bad.stdout[-2000:] + bad.stderr[-2000:]
    assert "no object named 'Nobody'" in bad.stderr and not (tmp_path / "never.blend").exists()
