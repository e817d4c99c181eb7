"""Run a scenario into a run directory, reusing a finished run of the same resolved config.

Edge module: it writes files (through :mod:`repro.io.results`) and may draw a progress bar.
"""

from __future__ import annotations

import time
from pathlib import Path

from repro.core import analysis, preflight
from repro.core.scenario import Scenario
from repro.io import results
from repro.sim.simulate import simulate


def default_backend():
    from repro.solvers import make_backend

    return make_backend


def run_scenario(s: Scenario, run_dir: str | Path, *, force: bool = False, progress: bool = True,
                 steps: int | None = None, batched: bool | None = None,
                 allow_divergent: bool = False, workers: int = 1) -> tuple[Path, bool]:
    """Simulate ``s`` into ``run_dir`` unless a finished run of the same config is there.

    ``allow_divergent`` flies a scenario whose reference model does not converge and ``workers`` > 1 steps the
    swarm on that many processes, with the same results (see :func:`repro.sim.simulate.simulate`). An aborted run is saved too, its summary marked ``aborted``.
    Returns ``(run_dir, reused)``.
    """
    run_dir = Path(run_dir)
    preflight.require_convergent(s, allow_divergent)  # before reuse and the progress bar: one clean line
    if not force and steps is None and results.is_complete(run_dir, s):
        return run_dir, True
    bar = None
    callback = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=steps or int(round(s.sim.duration / s.nmpc.h)), desc=f"{s.name}", unit="step",
                   leave=False, dynamic_ncols=True)
        callback = lambda k, K: bar.update(1)  # noqa: E731
    t0 = time.perf_counter()
    try:
        res = simulate(s, default_backend(), steps=steps, batched=batched, progress=callback,
                       allow_divergent=allow_divergent, workers=workers)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    summary = analysis.summarize(s, res)
    summary["wall_time_s"] = wall
    results.save_run(run_dir, res, s, summary=summary)
    return run_dir, False
