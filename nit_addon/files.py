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


def cannot_write_in(folder: str | os.PathLike) -> str | None:
    """Why ``folder`` cannot be made or written in (the system's reason), or None when it can;
    asked before any work. Leaves nothing behind: the folders it makes to try are removed."""
    import tempfile

    folder = Path(folder)
    made = []
    probe = folder
    while not probe.exists() and probe != probe.parent:
        made.append(probe)
        probe = probe.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as e:
        return e.strerror or str(e)
    finally:
        for path in made:  # innermost first
            # another process may ask at once about the same new folder: it may have removed it
            # already, or written in it since; either way it is not ours to remove
            try:
                if path.is_dir() and not any(path.iterdir()):
                    path.rmdir()
            except OSError:
                break
    return None
