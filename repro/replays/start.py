"""Where the formation flight starts in a log: the moment the root UAV leaves rest.

``start = "auto"``: let s(t) be the root UAV's velocity along v*/|v*| (the mean over the root
component if it has several UAVs). Find the first time s exceeds ``start_speed_fraction |v*|`` and
stays above it for ``start_hold_s``; the start is the last sample at or before it with
s <= ``start_rest_fraction |v*|`` (the moment the root left rest). If s never exceeds the threshold
(or v* = 0) the log start is used and the summary says why. The root is the UAV every other one is
reachable from (Assumption 3.1): in the consensus law it is the only UAV whose motion is v* alone,
so its departure marks the start of the mission. A number for ``start`` is taken as seconds after
the first frame.
"""

from __future__ import annotations

import math

import numpy as np

from repro.core.scenario import Scenario
from repro.core.topology import Digraph
from repro.errors import ConfigError
from repro.io.replay_config import ReplayOptions

__all__ = ["flight_start", "root_indices"]


def flight_start(t, v_root, v_star, opts: ReplayOptions) -> tuple[float, str]:
    """Start of the formation flight on the log's time axis (module docstring).

    Parameters
    ----------
    t : array_like, shape (T,)
        Log times [s] (from the first frame).
    v_root : array_like, shape (T, 3)
        Root UAV velocity [m/s] (NaN where missing).
    v_star : array_like, shape (3,)
        Desired group velocity [m/s].
    opts : ReplayOptions

    Returns
    -------
    t_start : float
        [s].
    rule : str
        How it was found (goes into the summary).
    """
    t = np.asarray(t, dtype=float)
    if opts.start != "auto":
        start = float(opts.start)
        if not t[0] - 1e-9 <= start < t[-1]:
            raise ConfigError(f"replay.start: expected a time inside the log [{t[0]:g}, {t[-1]:g}) s, "
                              f"got {start:g}")
        return start, f"configured start {start:g} s"
    vs = np.asarray(v_star, dtype=float)
    speed = float(np.linalg.norm(vs))
    if speed == 0.0:
        return float(t[0]), "log start (v* = 0, so the root's departure is undefined)"
    along = np.asarray(v_root, dtype=float) @ (vs / speed)
    above = np.nan_to_num(along, nan=-np.inf) > opts.start_speed_fraction * speed
    dt = float(np.median(np.diff(t)))
    hold = max(1, int(math.ceil(opts.start_hold_s / dt - 1e-9)))
    if above.size >= hold:
        run = np.convolve(above.astype(np.int64), np.ones(hold, dtype=np.int64), mode="valid") == hold
        cross = np.flatnonzero(run)
    else:
        cross = np.array([], dtype=np.int64)
    if cross.size == 0:
        return float(t[0]), (f"log start (the root's speed along v* never exceeded "
                             f"{opts.start_speed_fraction:g} |v*| for {opts.start_hold_s:g} s)")
    i = int(cross[0])
    rest = np.flatnonzero(np.nan_to_num(along[: i + 1], nan=np.inf) <= opts.start_rest_fraction * speed)
    if rest.size == 0:
        return float(t[0]), (f"log start (the root already moved at {along[0]:.3g} m/s along v* at the "
                             "first sample)")
    j = int(rest[-1])
    return float(t[j]), (f"auto: root left rest (<= {opts.start_rest_fraction:g} |v*|) at {t[j]:.3f} s, "
                         f"exceeded {opts.start_speed_fraction:g} |v*| for {opts.start_hold_s:g} s from "
                         f"{t[i]:.3f} s")


def root_indices(s: Scenario) -> np.ndarray:
    """0-based UAVs of the root component of the first phase's graph (all UAVs if it has none)."""
    roots = Digraph.from_edges(s.n_agents, s.phases[0].edges).roots()
    return roots if roots.size else np.arange(s.n_agents)
