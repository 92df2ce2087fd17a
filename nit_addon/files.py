"""Writing files whole or not at all: a temporary file beside the target, renamed over it only
once it is complete, and removed when anything fails."""

from __future__ import annotations

import errno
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
        _give_mode(tmp, path)
        os.replace(tmp, path)
    finally:
        if os.path.lexists(tmp):
            os.remove(tmp)


def _give_mode(tmp: Path, path: Path) -> None:
    """The permissions of the file that ``tmp`` replaces, or of a new file (0666 less the umask),
    whatever its writer gave it: safetensors writes its files readable by their owner alone."""
    try:
        mode = os.stat(path).st_mode & 0o7777
    except OSError:
        mode = 0o666 & ~_umask()
    if os.stat(tmp).st_mode & 0o7777 != mode:
        os.chmod(tmp, mode)


def _umask() -> int:
    """The process's umask, read without changing it where Linux tells it."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)  # elsewhere: set and put back at once
    os.umask(mask)
    return mask


def temporary_beside(path: Path, suffix: str | None = None) -> Path:
    """A hidden, unique temporary name in ``path``'s folder (``suffix``: ``path``'s by default)."""
    suffix = path.suffix if suffix is None else suffix
    return path.with_name(f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}{suffix}")


def cannot_write_in(folder: str | os.PathLike) -> str | None:
    """Why ``folder`` cannot be made or written in (the system's reason), or None when it can;
    asked before any work. Leaves nothing behind and touches nothing at ``folder`` itself: where
    it is not there yet, the folders it would need are made and written in under a private
    temporary folder beside the nearest one that is, and removed with it (another process may be
    asking about, or making, the same new folder at the same moment)."""
    import tempfile

    folder = Path(folder)
    there = folder
    while not there.exists() and there != there.parent:
        there = there.parent
    missing = folder.relative_to(there)
    try:
        if not there.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), str(there))
        if not missing.parts:
            with tempfile.TemporaryFile(dir=there):
                pass
            return None
        with tempfile.TemporaryDirectory(dir=there, prefix=".nit-probe-") as private:
            trial = Path(private, missing)
            trial.mkdir(parents=True)
            with tempfile.TemporaryFile(dir=trial):
                pass
    except OSError as e:
        return e.strerror or str(e)
    return None
