"""One function per simulation figure of the paper, drawn from a run's arrays (never simulating).

Every function takes a :class:`~repro.core.scenario.Scenario`, a :class:`~repro.sim.simulate.SimResult` and
its :class:`~repro.core.analysis.RunMetrics` (or, for `fig:Topology`, scenarios and phases only),
draws into the axes it is given (or a new styled figure) and returns a :class:`Plot`: the figure,
its axes and the artists grouped by name, so tests can check structure rather than pixels.

Paper figure (label) -> function; the ``paper_*`` functions stack two scenarios (hexagon upper,
letters lower) the way the captions describe:

============================== ========================= ==================================
label                          one run / axes            paper layout
============================== ========================= ==================================
``fig:Topology``               :func:`draw_topology`     :func:`topology`
``fig:UAV_Traj``               :func:`trajectories`      :func:`paper_trajectories`
``fig:safe_distance``          :func:`safe_distance`     :func:`paper_safe_distance`
``fig:formation_error``        :func:`formation_error`   :func:`paper_formation_error`
``fig:velocity_tracking_error`` :func:`velocity_error`   :func:`paper_velocity_error`
``fig:formation_error_real``   (hardware-like run)       :func:`paper_error_real`
``fig:formation_traj_real``    :func:`trajectories`      :func:`paper_traj_real`
``fig:formation_scenario``     :func:`snapshot`          :func:`paper_formation_scenario`
(ablation, docs/scenarios.md#crossing, C12)     -                         :func:`crossing_ablation`
(animation)                    -                         :func:`animate`
============================== ========================= ==================================

The functions live in one module per figure family; this module is their index (the names below are the
package's figure API, re-exported unchanged):

- :mod:`repro.plotting.plot`: :class:`Plot` and the shared axes helpers;
- :mod:`repro.plotting.events`: contact windows and phase switches on a time axis;
- :mod:`repro.plotting.topology`: `fig:Topology`;
- :mod:`repro.plotting.trajectories`: top / side views, snapshots (`fig:UAV_Traj`, the hardware-like views);
- :mod:`repro.plotting.timeseries`: margins and errors over time;
- :mod:`repro.plotting.crossing`: the reciprocal-mode ablation;
- :mod:`repro.plotting.animation`: the animation.

Edge module: imports matplotlib (through :mod:`repro.plotting.style`, which forces Agg).
"""

from __future__ import annotations

from repro.plotting.animation import animate
from repro.plotting.crossing import crossing_ablation, crossing_finding
from repro.plotting.events import CONTACT_DISTANCE_M, contact_distance, contact_windows, mark_events, phase_switches
from repro.plotting.plot import Plot
from repro.plotting.timeseries import (
    FORMATION_TOL_PER_EDGE_M,
    VELOCITY_TOL_MPS,
    formation_error,
    paper_error_real,
    paper_formation_error,
    paper_safe_distance,
    paper_velocity_error,
    safe_distance,
    velocity_error,
)
from repro.plotting.topology import draw_topology, topology
from repro.plotting.trajectories import (
    has_z_offsets,
    paper_formation_scenario,
    paper_traj_real,
    paper_trajectories,
    side_view,
    snapshot,
    trajectories,
)

__all__ = [
    "CONTACT_DISTANCE_M",
    "FORMATION_TOL_PER_EDGE_M",
    "VELOCITY_TOL_MPS",
    "Plot",
    "contact_distance",
    "contact_windows",
    "phase_switches",
    "mark_events",
    "draw_topology",
    "topology",
    "has_z_offsets",
    "side_view",
    "trajectories",
    "snapshot",
    "safe_distance",
    "formation_error",
    "velocity_error",
    "crossing_finding",
    "crossing_ablation",
    "animate",
    "paper_trajectories",
    "paper_safe_distance",
    "paper_formation_error",
    "paper_velocity_error",
    "paper_error_real",
    "paper_traj_real",
    "paper_formation_scenario",
]
