"""The figure kinds of the figure manifest (``configs/figures.toml``): each ``kind`` -> the routine that draws it
from loaded runs (:class:`repro.io.saved_run.LoadedRun`) and writes its files.

A routine is ``(runs, out_dir, stem, options) -> list of written paths``; ``options`` carries ``no_anim``,
``anim_frames`` and, for a manifest entry, its ``figure`` spec.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from repro.plotting import figures as F
from repro.plotting import style

__all__ = ["KINDS", "PER_RUN"]


def _save(plot, out: Path, stem: str) -> list[Path]:
    return style.save(plot.figure, out, stem, close=True)


def _cases(runs) -> list:
    return [r.case for r in runs]


def _topology(runs, out, stem, opts):
    return _save(F.topology([r.scenario for r in runs]), out, stem)


def _simple(fn: Callable) -> Callable:
    def draw(runs, out, stem, opts):
        return _save(fn(_cases(runs)), out, stem)

    draw.__name__ = f"_draw_{fn.__name__}"
    return draw


def _reciprocal(runs, out, stem, opts):
    by_mode = {}
    for r in runs:  # label each run by the mode it actually flew (from its saved config)
        mode = r.scenario.nmpc.reciprocal_mode
        by_mode[mode if mode not in by_mode else r.name] = r.case
    return _save(F.crossing_ablation(by_mode), out, stem)


def _animation(runs, out, stem, opts):
    if opts.get("no_anim"):
        return []
    (r,) = runs
    return F.animate(r.scenario, r.result, out / f"{stem}.gif", max_frames=opts.get("anim_frames", 150))


def _hardware_replay(runs, out, stem, opts):
    """The paper's hardware figures from a replayed log (:mod:`repro.plotting.replay_figures` names files)."""
    from repro.plotting.replay_figures import hardware_figures

    spec = opts["figure"]
    return hardware_figures(spec.log, spec.replay_config, out)


KINDS: dict[str, Callable] = {
    "topology": _topology,
    "trajectories": _simple(F.paper_trajectories),
    "safe_distance": _simple(F.paper_safe_distance),
    "formation_error": _simple(F.paper_formation_error),
    "velocity_error": _simple(F.paper_velocity_error),
    "error_real": _simple(F.paper_error_real),
    "traj_real": _simple(F.paper_traj_real),
    "formation_scenario": _simple(F.paper_formation_scenario),
    "reciprocal_ablation": _reciprocal,
    "animation": _animation,
    "hardware_replay": _hardware_replay,
}
"""Manifest ``kind`` -> drawing routine ``(runs, out_dir, stem, options) -> list of paths``."""

PER_RUN = (("topology", "topology"), ("traj", "trajectories"), ("safe_distance", "safe_distance"),
           ("formation_error", "formation_error"), ("velocity_error", "velocity_error"),
           ("anim", "animation"))
"""Figures of ``repro figures RUN_DIR``: (stem suffix, kind)."""
