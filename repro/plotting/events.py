"""Events on a time axis: obstacle-contact windows and phase switches, found from a run and marked on axes."""

from __future__ import annotations

import numpy as np

from repro.core.analysis import RunMetrics
from repro.core.scenario import Scenario
from repro.plotting.plot import SWITCH_COLOR, WINDOW_COLOR

__all__ = ["CONTACT_DISTANCE_M", "phase_switches", "contact_distance", "contact_windows", "mark_events"]

CONTACT_DISTANCE_M = 1.5
"""A UAV closer than this to an inflated cylinder surface (d_im < 1.5 m) is "in obstacle contact".

Scaled down with the UAV size for small rooms: see :func:`contact_distance`."""


def phase_switches(s: Scenario, t_end: float | None = None) -> list[tuple[float, str, str]]:
    """``(t_switch [s], from name, to name)`` of every phase switch up to ``t_end``."""
    t_end = s.sim.duration if t_end is None else t_end
    return [(ph.t_start, s.phases[k - 1].name, ph.name) for k, ph in enumerate(s.phases)
            if k and ph.t_start <= t_end]


def contact_distance(s: Scenario) -> float:
    """Contact distance [m] of a scenario: 1.5 m, or 5 UAV radii if smaller (0.75 m in the hardware room)."""
    return min(CONTACT_DISTANCE_M, 5.0 * s.scenario.r_uav) if s.scenario.r_uav > 0 else CONTACT_DISTANCE_M


def contact_windows(m: RunMetrics, distance: float = CONTACT_DISTANCE_M) -> list[tuple[float, float]]:
    """Time intervals [s] in which some UAV is within ``distance`` [m] of an inflated cylinder surface.

    Uses ``m.min_dim`` (min over UAVs and cylinders of d_im, docs/model.md#metrics); none without obstacles.
    """
    close = np.asarray(m.min_dim) < distance
    if not close.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], close.astype(int), [0]])))
    t = np.asarray(m.t)
    return [(float(t[a]), float(t[b - 1])) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def mark_events(ax, s: Scenario, m: RunMetrics, *, windows: bool = True, switches: bool = True,
                names: bool = True, contact: float | None = None) -> dict[str, list]:
    """Shade the obstacle-contact windows and draw the phase switches as vertical lines on a time axis.

    ``contact`` is the contact distance [m] (default :func:`contact_distance`).
    """
    out: dict[str, list] = {"windows": [], "switches": []}
    if windows:
        dist = contact_distance(s) if contact is None else contact
        for k, (a, b) in enumerate(contact_windows(m, dist)):
            out["windows"].append(ax.axvspan(a, b, color=WINDOW_COLOR, alpha=0.35, lw=0, zorder=0,
                                             label=f"obstacle contact ($d_{{im}}$ < {dist:g} m)"
                                             if k == 0 else None))
    if switches:
        for k, (ts, a, b) in enumerate(phase_switches(s, float(m.t[-1]))):
            out["switches"].append(ax.axvline(ts, color=SWITCH_COLOR, ls=(0, (4, 2)), lw=0.8, zorder=1,
                                              label="phase switch" if k == 0 else None))
            if names:
                out["switches"].append(ax.text(ts, 0.97, f" {a}$\\rightarrow${b}", ha="left", va="top",
                                               fontsize=6, color=SWITCH_COLOR,
                                               transform=ax.get_xaxis_transform()))
    return out
