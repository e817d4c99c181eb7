"""A saved run read back for drawing and checking: its scenario, arrays, metrics and provenance.

:func:`load_case` reads a run directory (``run.npz`` + ``meta.json``, :func:`repro.io.results.load_run`) and
computes the run's metrics (:func:`repro.core.analysis.run_metrics`); figures and claims take the result as
:class:`LoadedRun`, so they only ever read results, never simulate.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from repro.errors import DataFormatError

__all__ = ["LoadedRun", "load_case"]


@dataclass
class LoadedRun:
    """A saved run read back: scenario, arrays, metrics and provenance."""

    name: str
    scenario: object  # repro.core.scenario.Scenario
    result: object | None  # repro.sim.simulate.SimResult (None: config only)
    metrics: object | None  # repro.core.analysis.RunMetrics
    meta: dict
    run_dir: Path | None

    @property
    def case(self):
        """``(Scenario, SimResult, RunMetrics)``, what the figure functions take."""
        return self.scenario, self.result, self.metrics


def load_case(run_dir: str | Path, name: str | None = None) -> LoadedRun:
    """Read ``run_dir`` (``run.npz`` + ``meta.json``) and compute its metrics; ``name`` defaults to the directory's.

    Raises
    ------
    DataFormatError
        When the run directory is unreadable or its ``meta.json`` has no ``config`` entry.
    """
    from repro.core.analysis import run_metrics
    from repro.io.config import scenario_from_dict
    from repro.io.results import load_run

    run_dir = Path(run_dir)
    res, meta = load_run(run_dir)
    try:
        s = scenario_from_dict(meta["config"], source=str(meta.get("source") or run_dir))
    except KeyError as exc:
        raise DataFormatError(f"{run_dir}/meta.json: no 'config' entry; rerun `repro simulate`") from exc
    m = run_metrics(s, res.t, res.x, res.z, res.z_v, res.phase)
    return LoadedRun(name or run_dir.name, s, res, m, meta, run_dir)
