"""Run directories: :class:`~repro.sim.simulate.SimResult` <-> ``run.npz`` + ``meta.json`` (no pickle).

A run directory holds

- ``run.npz``: every array of the result (``np.load(..., allow_pickle=False)`` reads it back);
- ``meta.json``: the resolved config, its digest, seed, package versions, git revision, wall time
  and the per-run summary metrics;
- ``config.toml``-equivalent data lives in ``meta.json["config"]`` (plain JSON, never executed).

Files are written to a temporary name and renamed (atomic on POSIX), ``meta.json`` last, and
``meta.json`` records the SHA-256 of the ``run.npz`` bytes it describes (``run_sha256``). A run is
reused (:func:`is_complete`) or read back (:func:`load_run`) only when ``run.npz`` hashes to that
value, so an interrupted rewrite (new ``run.npz``, old ``meta.json``) is never taken for a finished
run: it is simulated again.
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
import platform
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

from repro.errors import DataFormatError
from repro.io import atomic as _atomic

RUN_FILE = "run.npz"
META_FILE = "meta.json"
FORMAT_VERSION = 1


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temporary file + rename)."""
    _atomic.atomic_write_text(path, text)


def atomic_write_json(path: str | Path, data: Any) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=True, default=_json_default, allow_nan=False) + "\n")


def _json_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o)}")


def git_revision(root: str | Path | None = None, ignore: tuple[str, ...] = ()) -> str:
    """The git commit of the working tree (``+dirty`` if modified outside the folders ``ignore``), or ``unknown``."""
    root = Path(root or Path(__file__).resolve().parent.parent)
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".",
                                *(f":(exclude){p}" for p in ignore)], cwd=root,
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def versions() -> dict[str, str]:
    """Versions of Python, the platform and the numerical dependencies."""
    import importlib.metadata as md

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for name in ("mracon-repro", "numpy", "scipy", "osqp", "daqp", "clarabel", "numba", "pandas", "matplotlib",
                 "control", "rotorpy"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = "not installed"
    return out


#: the code that determines a run's numbers, relative to repro/: every module of these packages and these files
#: (edges such as plotting and the CLI do not); a whole package, so that a module added to it is never missed
_CORE_PACKAGES = ("core", "solvers", "sim")
_CORE_FILES = ("io/config.py",)
#: the libraries whose builds the flight's numbers depend on (solver iterates, JIT kernels, the RotorPy plant);
#: plotting and table libraries do not fly anything
FLIGHT_LIBRARIES = ("python", "numpy", "scipy", "osqp", "daqp", "clarabel", "numba", "rotorpy")


def _core_sources(root: Path) -> list[Path]:
    files = [f for pkg in _CORE_PACKAGES for f in (root / pkg).glob("*.py")]
    return sorted(files + [root / f for f in _CORE_FILES])


@functools.cache
def code_digest() -> str:
    """Hash of what flies a run: the numerical core's source and the versions of :data:`FLIGHT_LIBRARIES`.

    A run is reused only if its config *and* this are unchanged. Computed once per process (a sweep asks for
    every run; neither the source nor the installed libraries change under it).
    """
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for path in _core_sources(root):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    v = versions()
    for name in FLIGHT_LIBRARIES:
        h.update(f"{name}=={v[name]}\0".encode())
    return h.hexdigest()[:16]


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def save_run(run_dir: str | Path, result, scenario, summary: dict | None = None, extra: dict | None = None) -> Path:
    """Write ``result`` (a SimResult) and its provenance to ``run_dir``; returns the directory.

    ``run.npz`` is built in memory, hashed, written atomically, then ``meta.json`` (with the hash)
    is written atomically: between the two renames the directory holds a ``run.npz`` that its
    ``meta.json`` does not describe, which :func:`is_complete` detects.
    """
    run_dir = Path(run_dir)
    arrays = result.arrays()
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    data = buf.getvalue()
    _atomic.atomic_write(run_dir / RUN_FILE, lambda fh: fh.write(data))
    meta = {
        "format_version": FORMAT_VERSION,
        "run_sha256": _sha256(data),
        "scenario": scenario.name,
        "source": scenario.source,
        "digest": scenario.digest(),
        "code_digest": code_digest(),
        "seed": scenario.scenario.seed,
        "config": scenario.to_dict(),
        "versions": versions(),
        "git_revision": git_revision(),
        "info": result.info,
        "summary": summary or {},
        **(extra or {}),
    }
    atomic_write_json(run_dir / META_FILE, meta)
    return run_dir


def read_meta(run_dir: str | Path) -> dict:
    path = Path(run_dir) / META_FILE
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise DataFormatError(f"{path}: no such file; is {run_dir} a finished run directory "
                              "(written by `repro simulate`)?") from exc
    except json.JSONDecodeError as exc:
        raise DataFormatError(f"{path}:{exc.lineno}: not valid JSON: {exc.msg}") from exc
    except UnicodeDecodeError as exc:
        raise DataFormatError(f"{path}: expected UTF-8 JSON, got the byte {exc.object[exc.start]:#04x}") from exc
    except RecursionError:
        raise DataFormatError(f"{path}: expected JSON nested a few levels deep, got deeper nesting") from None
    except OSError as exc:
        raise DataFormatError(f"{path}: cannot read it ({exc.strerror or exc}); is {run_dir} a run directory?") from exc
    if not isinstance(meta, dict) or meta.get("format_version") != FORMAT_VERSION:
        raise DataFormatError(f"{path}: expected format_version {FORMAT_VERSION}, got "
                              f"{meta.get('format_version') if isinstance(meta, dict) else meta!r}")
    return meta


def _run_bytes(run_dir: Path, meta: dict) -> bytes:
    """``run.npz`` of ``run_dir`` as bytes, checked against the hash its ``meta.json`` records."""
    path = run_dir / RUN_FILE
    try:
        data = path.read_bytes()
    except FileNotFoundError as exc:
        raise DataFormatError(f"{path}: missing although {META_FILE} exists; delete {run_dir} and rerun") from exc
    except OSError as exc:
        raise DataFormatError(f"{path}: cannot read the run archive ({exc.strerror or exc})") from exc
    expected = meta.get("run_sha256")
    if expected != _sha256(data):
        why = "records no digest of it (written by an older version)" if expected is None else \
            "describes other arrays (an interrupted rewrite?)"
        raise DataFormatError(f"{path}: {META_FILE} {why}; rerun `repro simulate --force` into {run_dir}")
    return data


def load_run(run_dir: str | Path):
    """Read a run directory back: (SimResult, meta dict). Never unpickles.

    Raises DataFormatError unless ``run.npz`` is the archive ``meta.json`` describes (its SHA-256).
    """
    from repro.sim.simulate import SimResult

    run_dir = Path(run_dir)
    meta = read_meta(run_dir)
    path = run_dir / RUN_FILE
    data = _run_bytes(run_dir, meta)
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (ValueError, OSError, EOFError) as exc:
        raise DataFormatError(f"{path}: not a valid run archive ({exc})") from exc
    import dataclasses

    from repro.sim.simulate import TRACE_PREFIX

    names = {f.name for f in dataclasses.fields(SimResult)} - {"info", "trace"}
    if missing := sorted(names - set(arrays)):
        raise DataFormatError(f"{path}: missing arrays {missing}; it was written by an older version, rerun it")
    trace = {k[len(TRACE_PREFIX):]: a for k, a in arrays.items() if k.startswith(TRACE_PREFIX)}
    return SimResult(info=meta.get("info", {}), trace=trace, **{k: arrays[k] for k in names}), meta


def is_complete(run_dir: str | Path, scenario) -> bool:
    """Whether ``run_dir`` holds a finished run of exactly this resolved scenario.

    True only if ``meta.json`` matches the scenario's digest and the code's digest *and*
    ``run.npz`` hashes to the ``run_sha256`` that ``meta.json`` records.
    """
    run_dir = Path(run_dir)
    try:
        meta = read_meta(run_dir)
    except DataFormatError:
        return False
    if meta.get("digest") != scenario.digest() or meta.get("code_digest") != code_digest():
        return False
    try:
        _run_bytes(run_dir, meta)
    except DataFormatError:
        return False
    return True
