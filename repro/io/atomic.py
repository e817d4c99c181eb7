"""Atomic file writes: write beside the target, then rename over it (POSIX ``os.replace``).

A reader never sees a half-written file, and an interrupted run leaves the previous version in
place. Files get the usual ``0644 & ~umask`` mode (``mkstemp`` alone would make them private). A
target that is a directory or a device (``/dev/null``) is refused with a one-line ConfigError: it
would fail to be replaced, or be replaced by a regular file.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

from repro.errors import ConfigError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path``, on error it is removed."""
    path = Path(path)
    if path.exists() and not path.is_file():  # os.replace would fail on a directory, or replace a device
        kind = "a directory" if path.is_dir() else "a device, pipe or socket"
        raise ConfigError(f"{path}: expected a file to write, got {kind}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot create its folder {path.parent} ({exc.strerror or exc})") from None
    # the real suffix stays last: writers (Pillow, ffmpeg) pick the format from it
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.tmp.", suffix=path.suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write(path: str | Path, write: Callable[[BinaryIO], object]) -> None:
    """Call ``write(fh)`` on a binary file handle, flushed and fsynced, then rename into place."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        write(fh)
        fh.flush()
        os.fsync(fh.fileno())


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8, line ends as given) to ``path`` atomically."""
    atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))
