"""What ``iter_transfer_sequence`` yields: progress while it fine-tunes, and finished frames."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Progress(NamedTuple):
    """Work in a stage that yields no frames yet: the fine-tune, ``done`` steps of ``total``."""

    stage: str
    done: int
    total: int


class Frames(NamedTuple):
    """Finished results: ``vertices`` (n, 13718, 3) float32, frames ``start`` to start + n - 1."""

    start: int
    vertices: np.ndarray
