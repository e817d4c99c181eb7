"""Paths taken from users and from data: containment, output folders, input files.

Edge module (no numerics). Every path the toolkit derives from data (a run name or figure stem in
a manifest, a sweep key, a replay output name) goes through :func:`contained`, so nothing is ever
written outside the folder the user named. Every folder or file the user names on the command line
goes through :func:`output_dir`, :func:`output_file` or :func:`input_file`, which turn the ways a
path can be wrong (missing, a directory where a file belongs, ``/dev/null``, no permission) into one
:class:`~repro.errors.ConfigError` line naming the option or key and what was expected.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from repro.errors import ConfigError

__all__ = ["contained", "output_dir", "output_file", "input_file"]


def contained(root: str | Path, name: str, where: str) -> Path:
    """``root / name``, refused unless it stays inside ``root``.

    Parameters
    ----------
    root : str or Path
        The folder the user named (``--out``, ``--results``, a sweep directory).
    name : str
        A relative path taken from data: a run name, figure stem, key or file name.
    where : str
        What the name came from, for the error (``"M.toml: runs[0].name"``).

    Raises
    ------
    ConfigError
        For an empty or absolute name, a ``..`` component, a NUL byte, or a name whose resolved path
        (symbolic links followed) leaves ``root``.
    """
    text = str(name)
    parts = Path(text).parts
    bad = not text.strip() or "\0" in text or Path(text).is_absolute() or ".." in parts
    root = Path(root)
    target = root / text
    if not bad:
        base = root.resolve()
        try:
            target.resolve().relative_to(base)
        except ValueError:
            bad = True  # a symbolic link inside root points out of it
    if bad:
        raise ConfigError(f"{where}: expected a relative name that stays inside {root} (no '..', no absolute "
                          f"path), got {text!r}")
    return target


def _nearest_existing(path: Path) -> Path:
    """``path`` itself when it exists, else its nearest existing ancestor (``.`` at the latest)."""
    for p in [path, *path.parents]:
        if p.exists():
            return p
    return Path(".")


def output_dir(path: str | Path, what: str = "--out", *, create: bool = True) -> Path:
    """Check that ``path`` can be the output folder and create it (and parents); one-line ConfigError if not.

    Refuses an existing file or device (``/dev/null``), a path under a file, and folders that
    cannot be created or written to. ``create=False`` (a dry run) makes every one of these checks and
    creates nothing, so a dry run refuses exactly what the run refuses.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        kind = "a file" if path.is_file() else "a device, socket or pipe"
        raise ConfigError(f"{what} {path}: expected a directory to write into, got {kind}")
    nearest = _nearest_existing(path)
    if not nearest.is_dir():
        raise ConfigError(f"{what} {path}: expected a directory to write into, but {nearest} is not a directory")
    if not os.access(nearest, os.W_OK | os.X_OK):
        if nearest == path:
            raise ConfigError(f"{what} {path}: expected a writable directory, got one without write permission")
        raise ConfigError(f"{what} {path}: cannot create the directory ({nearest} is not writable)")
    if not create:
        return path
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{what} {path}: cannot create the directory ({exc.strerror or exc})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigError(f"{what} {path}: expected a writable directory, got one without write permission")
    return path


def output_file(path: str | Path, what: str = "--out") -> Path:
    """Check that ``path`` can be written as a regular file (its folder is created); returns it.

    Refuses a directory, a device such as ``/dev/null`` (an atomic write would replace it), and a
    folder that cannot be created or written to.
    """
    path = Path(path)
    if path.exists() and not path.is_file():
        kind = "a directory" if path.is_dir() else "not a regular file (a device, socket or pipe)"
        raise ConfigError(f"{what} {path}: expected a file to write, got {kind}")
    output_dir(path.parent, f"{what} {path}: folder")
    return path


def input_file(path: str | Path, what: str, *, max_bytes: int | None = None) -> Path:
    """Check that ``path`` is an existing regular file that may be read; returns it.

    A directory, a device (``/dev/zero`` never ends), a pipe or a missing file gets one line naming
    ``what``. With ``max_bytes``, a larger file is refused before it is read.
    """
    path = Path(path)
    if "\0" in str(path):  # the OS cannot name such a file (os.stat raises ValueError)
        raise ConfigError(f"{str(path)!r}: expected a {what} path, got one with a NUL byte")
    try:
        st = path.stat()
    except FileNotFoundError:
        raise ConfigError(f"{path}: {what} not found") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
    if stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"{path}: expected the {what} as a file, got a directory")
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"{path}: expected the {what} as a regular file, got a device, pipe or socket")
    if max_bytes is not None and st.st_size > max_bytes:
        raise ConfigError(f"{path}: expected a {what} of at most {max_bytes / 1e6:g} MB, got "
                          f"{st.st_size / 1e6:.1f} MB")
    if not os.access(path, os.R_OK):
        raise ConfigError(f"{path}: cannot read the {what} (permission denied)")
    return path
