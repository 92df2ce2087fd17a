# SPDX-License-Identifier: GPL-3.0-or-later
"""Progress of one operator run: the window's progress cursor and status bar in the UI, a line per
step in background mode, with an ETA from the average so far."""

from __future__ import annotations

import threading
import time

import bpy

# the bake in progress, for the panel's progress bar: (fraction done, text), or None
CURRENT: dict = {"bake": None}


def _redraw_sidebars(context) -> None:
    screen = getattr(context, "screen", None)
    for area in screen.areas if screen is not None else ():
        if area.type == "VIEW_3D":
            area.tag_redraw()


class Progress:
    """Progress for one operator run: the window's progress cursor, the status bar and the NIT
    panel's bar in the UI, a line per step in background mode, with an ETA from the average so
    far."""

    def __init__(self, context, label: str, total: int):
        self.context, self.label, self.total = context, label, max(int(total), 1)
        self.t0 = time.perf_counter()
        self.background = bpy.app.background
        self.last_print = 0.0
        wm = context.window_manager if not self.background else None
        if wm is not None:
            wm.progress_begin(0, self.total)

    def eta(self, done: int) -> float:
        el = time.perf_counter() - self.t0
        return el / done * (self.total - done) if done else float("nan")

    def text(self, phase: str, done: int) -> str:
        eta = self.eta(done)
        return f"{self.label}: {phase} {done}/{self.total}" + (
            f", about {eta:.0f} s left" if eta == eta else ""
        )

    def update(self, phase: str, done: int) -> None:
        msg = self.text(phase, done)
        if self.background:
            now = time.perf_counter()
            if now - self.last_print > 1.0 or done >= self.total:
                print(msg, flush=True)
                self.last_print = now
            return
        self.context.window_manager.progress_update(done)
        ws = getattr(self.context, "workspace", None)
        if ws is not None:
            ws.status_text_set(f"{msg}  (Esc cancels)")
        CURRENT["bake"] = (min(done / self.total, 1.0), msg)
        _redraw_sidebars(self.context)

    def end(self) -> None:
        if self.background:
            return
        CURRENT["bake"] = None
        _redraw_sidebars(self.context)
        self.context.window_manager.progress_end()
        ws = getattr(self.context, "workspace", None)
        if ws is not None:
            ws.status_text_set(None)


class Cancelled(Exception):
    """Raised inside a job's work at its next report once the user cancelled it."""


class Job:
    """``work(progress)`` in a thread, for a modal operator to watch: ``progress(fraction)``
    records how far it is and raises Cancelled once ``cancel()`` was called, so that the work
    stops at its next report. The work must not touch bpy."""

    def __init__(self, work):
        self.fraction = 0.0
        self.result = self.error = None
        self._cancelled = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(work,), daemon=True)

    def start(self) -> Job:
        self._thread.start()
        return self

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def cancel(self) -> None:
        """Stop the work at its next report and wait for it."""
        self._cancelled.set()
        self._thread.join()

    def _progress(self, fraction: float) -> None:
        if self._cancelled.is_set():
            raise Cancelled
        self.fraction = float(fraction)

    def _run(self, work) -> None:
        try:
            self.result = work(self._progress)
        except BaseException as e:  # handed to the operator, which reports it
            self.error = e
