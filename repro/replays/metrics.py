"""The paper's metrics of replayed states, and the numbers claim C19 (docs/claims.md) needs.

The metrics are :func:`repro.core.analysis.run_metrics`, the same code as for simulated runs, with
z = None (a log has no reference model).
"""

from __future__ import annotations

import numpy as np

from repro.core import analysis
from repro.core.analysis import RunMetrics
from repro.io.replay_config import ReplayConfig
from repro.replays.nanstats import nan_min
from repro.replays.states import ReplayStates

__all__ = ["C19_TIME_S", "C19_EPS_F_PER_EDGE_M", "C19_EPS_V_MPS", "C19_SEARCH_S", "replay_metrics", "c19_numbers"]

C19_TIME_S = 28.0
"""C19 (docs/claims.md) is checked at 28 s after the start (the paper's second snapshot)."""

C19_EPS_F_PER_EDGE_M = 0.05
"""C19: eps_f(28 s) / |E| below this [m]."""

C19_EPS_V_MPS = 0.02
"""C19: every eps_v^i(28 s) below this [m/s]."""

C19_SEARCH_S = 0.5
"""If a UAV is occluded at 28 s, C19 uses the nearest complete sample within this many seconds."""


def replay_metrics(cfg: ReplayConfig, states: ReplayStates) -> RunMetrics:
    """The paper's metrics of the replayed states (:func:`repro.core.analysis.run_metrics`, z = None)."""
    return analysis.run_metrics(cfg.scenario, states.t, states.x, None, None, states.phase)


def c19_numbers(cfg: ReplayConfig, states: ReplayStates, m: RunMetrics, at: float = C19_TIME_S) -> dict:
    """What claim C19 (docs/claims.md) needs, from a replay: values at ``at`` seconds and over the flight.

    At ``at`` [s] after the start (or the nearest complete sample within :data:`C19_SEARCH_S`):
    eps_f / |E| and max_i eps_v^i. Over the whole replay: the largest excursion outside the
    position box [p_min, p_max] (the flying bounds, 0.2-0.3 m inside the room's walls), min d_im
    and min d_ij. ``holds`` applies C19's tolerances (:data:`C19_EPS_F_PER_EDGE_M`,
    :data:`C19_EPS_V_MPS`, no box excursion, d_im > 0).
    """
    s = cfg.scenario
    ok = states.valid.all(axis=1) & np.isfinite(m.eps_f)
    near = np.flatnonzero(ok & (np.abs(states.t - at) <= C19_SEARCH_S + 1e-9))
    p = states.x[..., :3]
    lo, hi = np.asarray(s.scenario.p_min), np.asarray(s.scenario.p_max)
    excursion = np.nanmax(np.concatenate([(lo - p).reshape(-1, 3), (p - hi).reshape(-1, 3)]), initial=-np.inf)
    out: dict = {
        "time_s": at,
        "box_excursion_m": float(max(excursion, 0.0)),
        "inside_box": bool(excursion <= 0.0),
        "min_dim_m": nan_min(m.min_dim),
        "min_dij": nan_min(m.min_dij),
        "tolerances": {"eps_f_per_edge_m": C19_EPS_F_PER_EDGE_M, "eps_v_mps": C19_EPS_V_MPS},
    }
    if near.size == 0:
        ends = float(states.t[-1]) if states.t.size else 0.0
        short = ends < at - C19_SEARCH_S
        # a log that ends before the check time cannot decide C19 (None), one with a gap there fails it
        out.update(evaluated_at_s=None, eps_f_per_edge_m=None, max_eps_v_mps=None, eps_v_mps=None,
                   holds=None if short else False,
                   note=(f"not evaluated: the log ends {ends:.1f} s after the start, before {at:g} s" if short
                         else f"no complete sample within {C19_SEARCH_S:g} s of {at:g} s"))
        return out
    k = int(near[np.argmin(np.abs(states.t[near] - at))])
    eps_v = m.eps_v[k]
    min_dim = out["min_dim_m"]
    out.update(
        evaluated_at_s=float(states.t[k]),
        eps_f_per_edge_m=float(m.eps_f_per_edge[k]),
        max_eps_v_mps=float(np.max(eps_v)),
        eps_v_mps=[float(e) for e in eps_v],
        holds=bool(m.eps_f_per_edge[k] < C19_EPS_F_PER_EDGE_M and np.max(eps_v) < C19_EPS_V_MPS
                   and out["inside_box"] and (min_dim is None or min_dim > 0.0)),
    )
    return out
