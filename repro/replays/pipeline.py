"""Replay a motion-capture log of a formation flight (paper Sec. V, docs/scenarios.md#hardware-like, claim C19).

I/O edge (it reads TOML and Vicon files and, through :mod:`repro.replays.outputs`, writes CSV/JSON; it
may use pandas); the numerical core never imports it, and it never imports matplotlib (figures:
:mod:`repro.plotting.replay_figures`). What :func:`replay` does, in order, and which module owns each step:

1. **Parse** the Vicon export (:func:`repro.io.vicon.read_vicon`). Without a replay config that is
   all; :func:`repro.replays.outputs.write_replay` then writes ``trajectories.csv`` (``time_s`` =
   frame / rate, missing samples empty) and ``gaps.csv``.
2. **States on the control grid** (:mod:`repro.replays.states`): short gaps filled, Savitzky-Golay
   velocities (:mod:`repro.replays.filters`), attitude as ZYX Euler angles, time aligned to the
   start of the formation flight (:mod:`repro.replays.start`), resampled to ``t_start + k h``.
3. **Metrics** through :func:`repro.core.analysis.run_metrics` (the same code as simulated runs, with
   z = None) and C19's numbers (:mod:`repro.replays.metrics`).
4. **Controller replay**, open loop (:mod:`repro.replays.controller`): the logged states go into
   every UAV's reference model and NMPC; what the controller would have commanded is recorded.

Simulated logs for testing the whole chain come from :mod:`repro.replays.simulated`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np

from repro.io import results, vicon
from repro.io.replay_config import ReplayConfig, load_replay_config
from repro.replays.controller import controller_replay, controller_summary, reference_init_mode
from repro.replays.metrics import C19_TIME_S, c19_numbers, replay_metrics
from repro.replays.nanstats import last_finite, nan_max, nan_min
from repro.replays.outputs import marker_summary
from repro.replays.result import ReplayResult
from repro.replays.states import replay_states

__all__ = ["replay"]


def replay(log_path: str | Path, config: str | Path | ReplayConfig | None = None, *,
           controller: bool = True, backend_factory=None,
           progress: Callable[[int, int], None] | None = None) -> ReplayResult:
    """Read a log and, given a replay config, compute states, metrics, C19 and the controller replay.

    Parameters
    ----------
    log_path : path
        Vicon Tracker or Nexus export.
    config : path or ReplayConfig, optional
        Replay config; without it only the log is parsed.
    controller : bool
        Run the open-loop controller replay (the slow part: one NMPC solve per UAV and step).
    backend_factory : callable, optional
        QP backend factory (default: OSQP).
    progress : callable ``(k, K)``, optional
        Progress of the controller replay.

    Returns
    -------
    ReplayResult
        The parsed log and, with a config, the states on the control grid, metrics, C19 numbers and
        the controller replay.
    """
    cfg = load_replay_config(config) if isinstance(config, str | Path) else config
    rotation = cfg.options.rotation if cfg is not None else "helical"
    log = vicon.read_vicon(log_path, rotation=rotation)
    out = ReplayResult(log=log, config=cfg)
    out.summary = {
        "log": {"source": str(log.source), "format": log.format, "rate_hz": log.rate_hz,
                "pose_section": log.pose_section, "rotation": log.rotation, "subjects": list(log.subjects),
                "n_frames": log.n_frames, "first_frame": log.start_frame,
                "duration_s": (log.n_frames - 1) / log.rate_hz,
                "gaps": log.gaps.to_dict(orient="records"), **marker_summary(log)},
        "git_revision": results.git_revision(),
    }
    if cfg is None:
        return out
    s = cfg.scenario
    out.states = replay_states(log, cfg)
    out.metrics = replay_metrics(cfg, out.states)
    m, st = out.metrics, out.states
    out.summary.update({
        "config": {"source": str(cfg.source), "scenario": str(cfg.scenario_path), "scenario_name": s.name,
                   "digest": s.digest(), "options": dataclasses.asdict(cfg.options),
                   "subjects": {name: k + 1 for k, name in enumerate(cfg.subjects)}},
        "alignment": {"t_start_s": st.t_start, "rule": st.start_rule, "h_s": s.nmpc.h,
                      "steps": int(st.t.size - 1), "attitude_source": st.attitude_source,
                      "incomplete_steps": int(np.sum(~st.valid.all(axis=1)))},
        "metrics": {"min_dij": nan_min(m.min_dij), "min_dim_m": nan_min(m.min_dim),
                    "final_eps_f_per_edge_m": last_finite(m.eps_f_per_edge),
                    "final_max_eps_v_mps": last_finite(np.max(m.eps_v, axis=1)),
                    "max_speed_mps": nan_max(m.speed)},
        "c19": c19_numbers(cfg, st, m, at=C19_TIME_S if cfg.options.c19_time_s is None else cfg.options.c19_time_s),
    })
    if controller:
        if backend_factory is None:
            from repro.solvers import make_backend as backend_factory
        out.controller = controller_replay(cfg, st, backend_factory, progress)
        out.summary["controller"] = controller_summary(out.controller, st)
        out.summary["controller"]["reference_resync_s"] = cfg.options.reference_resync_s
        out.summary["controller"]["reference_init"] = reference_init_mode(cfg)
    return out
