"""Killing only a sweep's main process leaves no worker and no resource tracker behind (repro.experiments.workers).

Oracle: the kernel's process table (/proc). The children of the sweep's main process are listed
while its runs are in flight, the main process is SIGKILLed (no handler can run), and every child
must be gone within a bound: 10 s, twenty times the workers' 0.5 s watch period, slack for a loaded
2-core machine (the Linux parent-death signal normally ends them at once).
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "configs" / "hexagon_short.toml"

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")


def _children(pid: int) -> set[int]:
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:  # field 4: ppid (after the command name)
                out.add(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has exited; it only waits for its (new) parent to reap it


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killing_the_sweep_main_process_ends_its_workers(tmp_path, sig):
    """SIGKILL: no handler runs, the workers notice on their own. SIGTERM: the main process shuts
    its pool down and exits with the interrupted status 130."""
    spec = tmp_path / "long.toml"
    # two runs long enough (60 s of flight each) to be in flight when the main process is killed
    spec.write_text(f'base = "{SHORT}"\n[set]\n"sim.duration" = 60.0\n"scenario.snapshot_times" = []\n'
                    '[axes]\n"law.gamma" = [1.0, 1.5]\n')
    out = tmp_path / "sweep"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "repro.cli", "sweep", str(spec), "--out", str(out),
                             "--workers", "2", "--no-progress", "--no-figures"], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 90
    try:
        while len(list((out / ".running").glob("*.pid"))) < 2:  # both workers are inside a run
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "the sweep's runs did not start"
            time.sleep(0.05)
        workers = {int(p.read_text()) for p in (out / ".running").glob("*.pid")}
        children = _children(proc.pid)
        assert workers <= children and len(children) >= 3  # two workers and the resource tracker
    finally:
        os.kill(proc.pid, sig)
        code = proc.wait(timeout=30)
    assert code == (-signal.SIGKILL if sig == signal.SIGKILL else 130), proc.stderr.read().decode()
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in children) and time.monotonic() < deadline:
        time.sleep(0.1)
    survivors = [p for p in children if _alive(p)]
    for p in survivors:  # do not leave them running on the test machine either way
        os.kill(p, signal.SIGKILL)
    assert survivors == [], f"{len(survivors)} of {len(children)} children outlived the sweep"
