"""``repro bench vicon``: peak memory and time of reading large Vicon Tracker logs.

Synthetic Tracker exports (10 subjects, helical rotations, 1 % of samples occluded, 10 significant digits as
:func:`repro.io.vicon_write.write_vicon` writes them) are generated in a temporary directory, removed afterwards,
and each is read by :func:`repro.io.vicon.read_vicon` in a fresh interpreter, which reports its own peak resident
set (``VmHWM``, or ``ru_maxrss`` without ``/proc``) after the imports and after the read. Measured, never asserted.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from repro.io.tables import fmt, table

#: frames of the generated logs: about 66 MB and 206 MB at 10 subjects (760 bytes per frame)
FRAMES = (86_700, 271_500)
QUICK_FRAMES = (8_670,)
SUBJECTS = 10

#: the child measures its own peak resident set: VmHWM of /proc/self/status where there is one (it starts afresh at
#: exec), else ru_maxrss (which on Linux carries over the parent's size from the fork: too high)
_CHILD = """
import json, resource, sys, time

def peak_kb():
    try:
        with open("/proc/self/status") as f:
            return next(int(ln.split()[1]) for ln in f if ln.startswith("VmHWM:"))
    except (OSError, StopIteration):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

from repro.io.vicon import read_vicon
after_imports = peak_kb()
t0 = time.perf_counter()
log = read_vicon(sys.argv[1])
seconds = time.perf_counter() - t0
peak = peak_kb()
print(json.dumps({"seconds": seconds, "after_imports_kb": after_imports, "peak_kb": peak,
                  "frames": log.n_frames, "subjects": len(log.subjects),
                  "frames_table_bytes": int(log.frames.memory_usage(deep=False).sum())}))
"""


def write_log(path: Path, n_frames: int, n_subjects: int = SUBJECTS, seed: int = 0) -> None:
    """A Tracker export of random-walk positions and random orientations, 1 % of the samples occluded."""
    from repro.io.vicon_write import write_vicon

    rng = np.random.default_rng(seed)
    subjects = {}
    for i in range(n_subjects):
        pos = np.cumsum(rng.normal(0, 1e-3, (n_frames, 3)), axis=0) + rng.uniform(-2, 2, 3)
        q = rng.normal(size=(n_frames, 4))
        subjects[f"cf{i + 1}"] = (pos, q / np.linalg.norm(q, axis=1, keepdims=True))
    write_vicon(path, np.arange(n_frames) / 100.0, subjects, rate_hz=100.0,
                missing_mask=rng.random((n_frames, n_subjects)) < 0.01)


def measure(path: Path) -> dict:
    """Read ``path`` in a fresh interpreter; its peak RSS [MB] and time [s]."""
    out = subprocess.run([sys.executable, "-c", _CHILD, str(path)], capture_output=True, text=True, check=True)
    r = json.loads(out.stdout)
    n_cols = 2 + 6 * r["subjects"]  # Frame, Sub Frame and RX..TZ per subject
    return {"file_mb": path.stat().st_size / 1e6, "frames": r["frames"], "subjects": r["subjects"],
            "seconds": r["seconds"], "peak_rss_mb": r["peak_kb"] / 1024,
            "after_imports_mb": r["after_imports_kb"] / 1024,
            "parsed_cells_mb": r["frames"] * n_cols * 8 / 2**20, "frames_table_mb": r["frames_table_bytes"] / 2**20}


def vicon_memory_benchmark(quick: bool = False, frames=None) -> dict:
    """Peak RSS of reading each generated log (:data:`FRAMES`, or :data:`QUICK_FRAMES` with ``quick``)."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in frames or (QUICK_FRAMES if quick else FRAMES):
            path = Path(tmp) / f"tracker_{n}.csv"
            write_log(path, n)
            rows.append(measure(path))
            path.unlink()
    return {"rows": rows}


def render_markdown(r: dict) -> str:
    """The BENCHMARKS.md section of :func:`vicon_memory_benchmark`'s numbers."""
    headers = ["file MB", "frames", "read s", "peak RSS MB", "after imports MB", "parsed cells MB", "frames table MB"]
    rows = [[fmt(row["file_mb"], 0, style="fixed"), row["frames"], fmt(row["seconds"], 1, style="fixed")]
            + [fmt(row[k], 0, style="fixed") for k in ("peak_rss_mb", "after_imports_mb", "parsed_cells_mb",
                                                       "frames_table_mb")]
            for row in r["rows"]]
    return "\n".join(["## Vicon reader memory (`repro bench vicon`)", "",
                      f"Synthetic Tracker logs ({SUBJECTS} subjects, helical, 1 % occluded), each read by `read_vicon` "
                      "in a fresh interpreter; peak RSS is the child's `VmHWM`. Parsed cells: 8 bytes per number of "
                      "the data rows.", "", table(headers, rows), ""])


__all__ = ["FRAMES", "QUICK_FRAMES", "write_log", "measure", "vicon_memory_benchmark", "render_markdown"]
