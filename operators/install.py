# SPDX-License-Identifier: GPL-3.0-or-later
"""nit.install_dependencies: torch, scipy and safetensors for Blender's own Python, with pip.

They go into the extension's user folder (``extension_path_user(..., path="site")``; for a legacy
add-on a folder under the user scripts), installed by Blender's Python with ``pip --target`` and
``PYTHONNOUSERSITE=1``, and that folder is put on ``sys.path`` at register time. Blender's own numpy
is kept: pip is held to its version and a numpy that pip copies in anyway is removed again.
"""

from __future__ import annotations

import glob
import importlib
import os
import shutil
import subprocess
import sys
import tempfile
import threading

import bpy

from .. import nit_addon as nit
from ..blender import NitError, dependencies
from ..blender.site import add_site_to_path, site_folder
from .base import NitOperator

CPU_INDEX = "https://download.pytorch.org/whl/cpu"


def pip_command(
    target: str, packages: list[str], constraints: str | None, index_url: str | None
) -> list[str]:
    cmd = [
        sys.executable,
        "-m",
        "pip",
        "install",
        "--target",
        target,
        "--no-input",
        "--disable-pip-version-check",
        "--progress-bar",
        "off",
    ]
    if constraints:
        cmd += ["--constraint", constraints]
    if index_url:
        cmd += ["--index-url", index_url, "--extra-index-url", "https://pypi.org/simple"]
    return cmd + packages


def blender_has_numpy() -> bool:
    return importlib.util.find_spec("numpy") is not None and not os.path.dirname(
        importlib.util.find_spec("numpy").origin or ""
    ).startswith(site_folder())


def numpy_constraint_file() -> str | None:
    """Hold pip to Blender's own numpy (None where Blender has none: then pip installs one)."""
    if not blender_has_numpy():
        return None
    import numpy

    fd, path = tempfile.mkstemp(prefix="nit-constraints-", suffix=".txt")
    with os.fdopen(fd, "w") as f:
        f.write(f"numpy=={numpy.__version__}\n")
    return path


def drop_copied_numpy(target: str, keep: bool) -> None:
    if keep:
        return
    for p in glob.glob(os.path.join(target, "numpy")) + glob.glob(
        os.path.join(target, "numpy-*.dist-info")
    ):
        shutil.rmtree(p, ignore_errors=True)
    for p in glob.glob(os.path.join(target, "numpy.libs")):
        shutil.rmtree(p, ignore_errors=True)


def start_pip(
    target: str, packages: list[str], index_url: str | None
) -> tuple[subprocess.Popen, str]:
    """Start pip (making sure Blender's Python has it); returns the process and its constraints
    file."""
    env = dict(os.environ, PYTHONNOUSERSITE="1")
    if subprocess.run(
        [sys.executable, "-m", "pip", "--version"], env=env, capture_output=True
    ).returncode:
        r = subprocess.run(
            [sys.executable, "-m", "ensurepip", "--upgrade"],
            env=env,
            capture_output=True,
            text=True,
        )
        if r.returncode:
            raise NitError(
                f"Blender's Python ({sys.executable}) has no pip and ensurepip failed; install pip "
                "for it (Debian: apt install python3-pip) or use an official Blender build"
            )
    constraints = numpy_constraint_file()
    if constraints is None and "numpy" not in packages:
        packages = [*packages, nit.NUMPY_REQUIREMENT]
    proc = subprocess.Popen(
        pip_command(target, packages, constraints, index_url),
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        bufsize=1,
    )
    return proc, constraints


class NIT_OT_install_dependencies(NitOperator):
    """Download and install PyTorch, SciPy and safetensors (and NumPy where Blender has none) for
    NIT into this add-on's own folder"""

    bl_idname = "nit.install_dependencies"
    bl_label = "Install Dependencies"
    bl_options = {"REGISTER", "INTERNAL"}

    def to_install(self) -> list[str]:
        """The requirements of what is missing, pinned as pyproject pins them (numpy is added by
        start_pip where Blender has none)."""
        wanted = nit.NETWORK_REQUIREMENTS
        missing = [wanted[m] for m in dependencies.missing_dependencies() if m in wanted]
        return missing or list(wanted.values())

    action = "dependency install"

    def check_start(self):
        """What is missing, or None (reported) when nothing is."""
        missing = dependencies.missing_dependencies()
        if not missing:
            version = dependencies.torch_version()
            self.report(
                {"INFO"},
                f"PyTorch {version}, SciPy and safetensors are already importable: nothing to do",
            )
            return None
        # Blender 4.2+; older ones have no such switch
        if not getattr(bpy.app, "online_access", True):
            raise NitError(
                "Blender's online access is off: allow it in Preferences > System > Network, "
                "or start Blender without --offline-mode, then install again"
            )
        return missing

    def index_url(self, context) -> str | None:
        prefs = dependencies.preferences(context)
        return CPU_INDEX if prefs is None or prefs.torch_variant == "CPU" else None

    def run(self, context) -> str:
        """The whole install in the foreground (Python, background mode)."""
        if self.check_start() is None:
            return ""
        target = site_folder(create=True)
        proc, constraints = start_pip(target, self.to_install(), self.index_url(context))
        lines = []
        try:
            for line in proc.stdout:
                lines.append(line.rstrip())
                print(f"NIT pip: {line.rstrip()}", flush=True)
            proc.wait()
        finally:
            if constraints:
                os.remove(constraints)
        return self.done(proc.returncode, lines, target, keep_numpy=constraints is None)

    def invoke(self, context, event):
        """In the UI pip runs in the background; the status bar shows its last line, Esc stops
        it."""
        try:
            if self.check_start() is None:
                return {"FINISHED"}
            self.target = site_folder(create=True)
            self.proc, self.constraints = start_pip(
                self.target, self.to_install(), self.index_url(context)
            )
        except Exception as e:
            return self.fail(e)
        self.lines: list[str] = []
        self.reader = threading.Thread(
            target=lambda: self.lines.extend(ln.rstrip() for ln in self.proc.stdout), daemon=True
        )
        self.reader.start()
        self.report({"INFO"}, self.download_note(context))
        return self.start_modal(context, 0.5)

    def modal(self, context, event):
        if event.type == "ESC" and event.value == "PRESS":
            self.proc.terminate()
            self.proc.wait()
            self.stop(context)
            self.report({"WARNING"}, "Dependency install cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        last = self.lines[-1] if self.lines else "starting pip"
        context.workspace.status_text_set(f"NIT: installing PyTorch: {last[:120]}  (Esc cancels)")
        if self.proc.poll() is None:
            return {"RUNNING_MODAL"}
        self.reader.join(timeout=5)
        self.stop(context)
        try:
            message = self.done(
                self.proc.returncode, self.lines, self.target, keep_numpy=self.constraints is None
            )
        except NitError as e:
            return self.fail(e)
        self.report({"INFO"}, message)
        return {"FINISHED"}

    def cancel(self, context):
        """Blender ends the modal install (quitting): stop pip too."""
        self.proc.terminate()
        self.proc.wait()
        self.stop(context)

    def stop(self, context):
        self.stop_timer(context)
        context.workspace.status_text_set(None)
        if self.constraints and os.path.exists(self.constraints):
            os.remove(self.constraints)

    def download_note(self, context) -> str:
        if self.index_url(context):
            return (
                "Downloads the CPU build of PyTorch (about 200 MB) with SciPy and safetensors "
                "from PyPI"
            )
        return (
            "Downloads PyPI's PyTorch: with CUDA on Linux (several GB of NVIDIA libraries), "
            "CPU-only elsewhere"
        )

    def done(self, returncode: int, lines: list[str], target: str, keep_numpy: bool) -> str:
        """After pip: the line to report, or a NitError that says what went wrong."""
        drop_copied_numpy(target, keep=keep_numpy)
        add_site_to_path()
        importlib.invalidate_caches()
        if returncode:
            tail = " | ".join(ln for ln in lines[-4:] if ln.strip())
            raise NitError(f"pip failed (exit {returncode}): {tail}")
        missing = dependencies.missing_dependencies()
        if missing:
            raise NitError(
                f"pip finished but {', '.join(missing)} still cannot be imported; see the console, "
                "or restart Blender and try again"
            )
        return f"Installed PyTorch {dependencies.torch_version()} into {target}"
