"""Writing files whole or not at all: a temporary file beside the target, renamed over it only
once it is complete, and removed when anything fails."""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a hidden temporary path in ``path``'s folder to write to; on success it replaces
    ``path`` (one rename, so readers see the old file or the new one), on failure it is removed.
    ``suffix`` (default: ``path``'s) keeps writers that pick a format by extension working."""
    path = Path(path)
    tmp = temporary_beside(path, suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if os.path.lexists(tmp):
            os.remove(tmp)


def temporary_beside(path: Path, suffix: str | None = None) -> Path:
    """A hidden, unique temporary name in ``path``'s folder (``suffix``: ``path``'s by default)."""
    suffix = path.suffix if suffix is None else suffix
    return path.with_name(f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}{suffix}")


def atomic_write(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` whole or not at all; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)
