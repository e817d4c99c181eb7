"""Figures of a replayed motion-capture log: the paper's hardware figures (Sec. V) and replay diagnostics.

The three paper figures are drawn by the *same* functions as the simulated hardware-like run
(:mod:`repro.plotting.figures`), fed with :class:`repro.replays.states.ReplayStates` (which carries ``t``,
``x`` and ``phase`` like a SimResult) and :func:`repro.replays.metrics.replay_metrics`, so replayed and
simulated figures cannot drift apart. Only what a log needs on top is added here: views that
tolerate missing samples, snapshot times moved off occlusions, the safety ellipses, the title
naming the log, and two figures of the replay itself.

=============================== ================================ ===============================
file stem                       function                         content
=============================== ================================ ===============================
``formation_error_real``        :func:`fig_formation_error_real`  eps_f (upper), eps_v^i (lower)
``formation_traj_real``         :func:`fig_formation_traj_real`   top view of the room, paths
``formation_scenario``          :func:`fig_formation_scenario`    snapshots (default 0 s, 28 s)
``replay_trajectories``         :func:`fig_subject_trajectories`  per subject: top view, altitude
``controller_disagreement``     :func:`fig_controller_disagreement` commanded vs logged tilt
=============================== ================================ ===============================

Edge module: imports matplotlib (Agg, through :mod:`repro.plotting.style`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Ellipse, Patch

from repro.core.analysis import RunMetrics
from repro.core.scenario import Scenario
from repro.plotting import (
    figures,
    style,  # noqa: I001  (forces the Agg backend before pyplot)
)
from repro.plotting.figures import Plot

__all__ = [
    "STEMS",
    "fig_subject_trajectories",
    "fig_formation_error_real",
    "fig_formation_traj_real",
    "fig_formation_scenario",
    "fig_controller_disagreement",
    "draw_replay_figures",
    "hardware_figures",
]

STEMS = {
    "fig_formation_error_real": "fig:formation_error_real",
    "fig_formation_traj_real": "fig:formation_traj_real",
    "fig_formation_scenario": "fig:formation_scenario",
    "replay_trajectories": "(replay) each subject's path",
    "controller_disagreement": "(replay) commanded vs logged tilt",
}
"""File stem -> what it shows (paper label for the paper's figures)."""

SNAPSHOT_SEARCH_S = 0.5
"""A snapshot time at which a UAV is occluded moves to the nearest complete sample within this [s]."""


def _title(log_name: str | None, s: Scenario) -> str:
    return f"{s.name}: replay of {log_name}" if log_name else f"{s.name}: replay"


def _room_limits(s: Scenario, margin: float = 0.1):
    lo, hi = np.asarray(s.scenario.p_min[:2], float), np.asarray(s.scenario.p_max[:2], float)
    return (lo[0] - margin, hi[0] + margin), (lo[1] - margin, hi[1] + margin)


def _complete_times(states, times: Sequence[float]) -> list[float]:
    """Each requested time, or the nearest grid time within SNAPSHOT_SEARCH_S at which every UAV is seen."""
    ok = states.valid.all(axis=1)
    out = []
    for when in times:
        near = np.flatnonzero(ok & (np.abs(states.t - when) <= SNAPSHOT_SEARCH_S + 1e-9))
        if near.size:
            out.append(float(states.t[near[np.argmin(np.abs(states.t[near] - when))]]))
    return out


# --------------------------------------------------------------------------------------------------
# Without a config: what the log holds


def fig_subject_trajectories(log, fig=None) -> Plot:
    """Each subject's path in the log: top view (x-y, equal aspect) and altitude z over time.

    Parameters
    ----------
    log : repro.io.vicon.ViconLog
        Occluded samples are NaN and show as breaks in the lines.
    fig : Figure, optional
    """
    t, pos, _ = log.to_arrays(from_t0=True)
    if fig is None:
        style.apply_style()
        fig = plt.figure(figsize=(style.SINGLE_COLUMN_IN, 4.6))
    ax_xy, ax_z = fig.subplots(2, 1, gridspec_kw={"height_ratios": [2.2, 1.0]})
    plot = Plot(fig, [ax_xy, ax_z])
    for k, name in enumerate(log.subjects):
        c = style.uav_color(k)
        plot.add("paths", *ax_xy.plot(pos[:, k, 0], pos[:, k, 1], color=c, lw=0.7, label=name))
        first = np.flatnonzero(np.isfinite(pos[:, k, 0]))
        if first.size:
            plot.add("starts", *ax_xy.plot(pos[first[0], k, 0], pos[first[0], k, 1], "o", ms=3, color=c,
                                           mec="k", mew=0.4))
        plot.add("altitude", *ax_z.plot(t, pos[:, k, 2], color=c, lw=0.7, label=name))
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.set_xlabel("$x$ [m]")
    ax_xy.set_ylabel("$y$ [m]")
    ax_xy.set_title(f"{Path(log.source).name}: {len(log.subjects)} subjects, {log.rate_hz:g} Hz "
                    f"({log.format}); dots: first sample", fontsize=7)
    ax_z.set_xlabel("time since the first frame [s]")
    ax_z.set_ylabel("$z$ [m]")
    if t.size:
        ax_z.set_xlim(float(t[0]), float(t[-1]))
    plot.add("legend", ax_xy.legend(loc="lower left", bbox_to_anchor=(0.0, 1.08),
                                    ncol=min(len(log.subjects), 4), frameon=False, borderaxespad=0.0))
    fig.tight_layout(h_pad=0.6)
    return plot


# --------------------------------------------------------------------------------------------------
# The paper's hardware figures


def fig_formation_error_real(s: Scenario, states, m: RunMetrics, fig=None, *,
                             log_name: str | None = None) -> Plot:
    """`fig:formation_error_real`: eps_f(t) (upper) and eps_v^i(t) (lower) of the replayed flight.

    Drawn by :func:`repro.plotting.figures.paper_error_real` (the simulated run's figure) with the
    title naming the log. Occlusions show as breaks.
    """
    plot = figures.paper_error_real([(s, states, m)], fig=fig)
    plot.axes[0].set_title(_title(log_name, s), fontsize=7, pad=2)
    return plot


def _legend_handles(n: int) -> list:
    hs = [Line2D([], [], color=style.uav_color(i), lw=1.2, label=f"UAV {i + 1}") for i in range(n)]
    hs += [Patch(fc=style.OBSTACLE_COLOR, ec="none", label="pole ($R_{cyl}$)"),
           Line2D([], [], color=style.OBSTACLE_COLOR, ls=(0, (2.5, 1.5)), lw=0.8,
                  label="$R_{cyl} + r_{UAV}$"),
           Line2D([], [], color=style.SHAPE_COLOR, lw=3, label="formation shape"),
           Line2D([], [], color="0.3", lw=0.8, label="position box")]
    return hs


def fig_formation_traj_real(s: Scenario, states, m: RunMetrics, fig=None, *, log_name: str | None = None,
                            snapshot_times: Sequence[float] | None = None) -> Plot:
    """`fig:formation_traj_real`: top view of the room with every UAV's replayed path.

    :func:`repro.plotting.figures.trajectories` on the replayed states, limited to the position
    box (the room's flying bounds, drawn as a rectangle); the formation is drawn at the snapshot
    times (moved off occlusions, :data:`SNAPSHOT_SEARCH_S`).
    """
    if fig is None:
        fig, ax = style.new_figure(style.SINGLE_COLUMN_IN, 3.7)
    else:
        ax = fig.subplots()
    times = snapshot_times if snapshot_times is not None else (s.scenario.snapshot_times
                                                               or (0.0, float(states.t[-1])))
    xlim, ylim = _room_limits(s)
    plot = figures.trajectories(s, states, m, ax=ax, snapshot_times=_complete_times(states, times), xlim=xlim,
                                ylim=ylim, legend=False)
    plot.figure = fig
    lo, hi = np.asarray(s.scenario.p_min[:2]), np.asarray(s.scenario.p_max[:2])
    box = plt.Rectangle(tuple(lo), *(hi - lo), fill=False, ec="0.3", lw=0.8, zorder=1)
    ax.add_patch(box)
    plot.add("box", box)
    handles = _legend_handles(s.n_agents)
    plot.add("legend", ax.legend(handles=handles, labels=[h.get_label() for h in handles], loc="lower center",
                                 bbox_to_anchor=(0.5, 1.07), ncol=4, frameon=False, fontsize=6))
    ax.set_title(_title(log_name, s), fontsize=7, pad=2)
    fig.tight_layout()
    return plot


def fig_formation_scenario(s: Scenario, states, m: RunMetrics, times: Sequence[float] | None = None,
                           fig=None, *,
                           log_name: str | None = None) -> Plot:
    """`fig:formation_scenario`: the formation at the snapshot times (default the scenario's, 0 s and 28 s).

    Each panel (:func:`repro.plotting.figures.snapshot`) shows the paths so far, the formation
    shape, the communication graph's arrows, the pole, and each UAV as its Theta/2 ellipse (two
    bodies overlap exactly when d_ij < 1); the dotted ellipse of semi-axes Theta around each UAV is
    its safety ellipse, which no other UAV's centre may enter. A time at which some UAV is occluded
    moves to the nearest complete sample within :data:`SNAPSHOT_SEARCH_S`.
    """
    wanted = list(times if times is not None else (s.scenario.snapshot_times or (0.0, float(states.t[-1]))))
    use = _complete_times(states, wanted)
    if not use:
        raise ValueError(f"fig_formation_scenario: no complete sample near the snapshot times {wanted}")
    plot = figures.paper_formation_scenario([(s, states, m)], fig=fig, times=use)
    a, b = np.asarray(s.nmpc.theta[:2], float)
    for ax, when in zip(plot.axes, use, strict=True):
        k = int(np.argmin(np.abs(states.t - when)))
        for i in range(s.n_agents):
            ring = Ellipse(tuple(states.x[k, i, :2]), 2 * a, 2 * b, fill=False, ec=style.uav_color(i), lw=0.5,
                           ls=(0, (1, 1)), zorder=4)
            ax.add_patch(ring)
            plot.add("safety_ellipses", ring)
    fig = plot.axes[0].figure
    # above the figure's top edge: the saved bounding box ("tight") grows to hold it
    plot.add("title", fig.suptitle(_title(log_name, s), fontsize=7, y=1.0, va="bottom"))
    return plot


# --------------------------------------------------------------------------------------------------
# Where the flight and the controller disagree


def fig_controller_disagreement(states, ctrl, fig=None) -> Plot:
    """Per UAV: the tilt the NMPC would have commanded against the tilt the log shows.

    Tilt = angle of the thrust axis from vertical, acos(cos phi cos theta) [deg]. Solid: commanded
    (open-loop controller replay, :func:`repro.replays.controller.controller_replay`); thin grey: logged
    attitude; dotted: the reference the logged attitude implies through (1c)-(1d),
    (phi + tau phi_dot) / K. The attitude loop lags its reference by tau = 0.116 s, so the logged
    tilt trails the command; the implied reference does not. Shaded: steps at which an input bound
    of the QP was active (saturated command). Each panel also states how far the replayed
    reference model drifted from the logged position (max and final ||z - p||): commands that
    grow with that drift come from the open-loop replay, not from the flight (:mod:`repro.replays.controller`).
    """
    K, n = ctrl.u.shape[:2]
    if fig is None:
        style.apply_style()
        fig = plt.figure(figsize=(style.SINGLE_COLUMN_IN, 0.62 * n + 0.7))
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    plot = Plot(fig, list(axes))
    t = ctrl.t
    cmd = np.rad2deg(ctrl.commanded_tilt)
    att = states.x[:-1]
    logged = np.rad2deg(np.arccos(np.clip(np.cos(att[..., 6]) * np.cos(att[..., 7]), -1, 1)))
    imp = states.implied_tilt_ref[:-1]
    implied = np.rad2deg(np.arccos(np.clip(np.cos(imp[..., 0]) * np.cos(imp[..., 1]), -1, 1)))
    sat = ctrl.active[..., 0] > 0
    drift = np.linalg.norm(ctrl.z - states.x[: ctrl.z.shape[0], :, :3], axis=-1)  # ||z - p||, replayed
    for i, ax in enumerate(axes):
        c = style.uav_color(i)
        if sat[:, i].any():
            edges = np.flatnonzero(np.diff(np.concatenate([[0], sat[:, i].astype(int), [0]])))
            h = float(t[1] - t[0]) if t.size > 1 else 0.05
            for k0, k1 in zip(edges[::2], edges[1::2], strict=True):
                plot.add("saturation", ax.axvspan(t[k0], t[k1 - 1] + h, color="#f4c27a", alpha=0.45, lw=0,
                                                  zorder=0))
        plot.add("logged", *ax.plot(t, logged[:, i], color="0.55", lw=0.6))
        plot.add("implied", *ax.plot(t, implied[:, i], color="k", lw=0.6, ls=":"))
        plot.add("commanded", *ax.plot(t, cmd[:, i], color=c, lw=0.8))
        ok = np.flatnonzero(np.isfinite(drift[:, i]))
        if ok.size:
            plot.add("drift", ax.text(0.995, 0.93, f"$\\|z-p\\|$ max {np.nanmax(drift[:, i]):.2f} m, "
                                      f"end {drift[ok[-1], i]:.2f} m", transform=ax.transAxes, ha="right",
                                      va="top", fontsize=5.5, color="0.3"))
        ax.set_ylabel(f"{i + 1}", rotation=0, ha="right", va="center", fontsize=7)
        ax.tick_params(labelsize=6)
        top = np.nanmax(np.concatenate([cmd[:, i], logged[:, i]])) if np.isfinite(cmd[:, i]).any() else 1.0
        ax.set_ylim(0.0, max(float(top) * 1.1, 0.5))
    axes[-1].set_xlabel("time since the start of the formation flight [s]")
    if t.size:
        axes[-1].set_xlim(float(t[0]), float(t[-1]))
    handles = [Line2D([], [], color="k", lw=0.8, label="commanded (NMPC replay; UAV colour)"),
               Line2D([], [], color="0.55", lw=0.6, label="logged"),
               Line2D([], [], color="k", lw=0.6, ls=":", label="implied by log"),
               Patch(fc="#f4c27a", alpha=0.45, label="input bound active")]
    plot.add("legend", axes[0].legend(handles=handles, loc="lower left", bbox_to_anchor=(0.0, 1.05), ncol=2,
                                      frameon=False, borderaxespad=0.0, fontsize=6))
    fig.text(0.01, 0.5, "tilt per UAV [deg]", rotation=90, va="center", ha="left", fontsize=7)
    fig.tight_layout(rect=(0.04, 0, 1, 1), h_pad=0.15)
    return plot


# --------------------------------------------------------------------------------------------------
# Drawing everything a replay has


def draw_replay_figures(result, out_dir: str | Path) -> list[Path]:
    """Draw and save every figure a :class:`repro.replays.result.ReplayResult` supports; return the files.

    Always ``replay_trajectories``; with a config also ``fig_formation_error_real``,
    ``fig_formation_traj_real`` and ``fig_formation_scenario`` (snapshot times of the replay config);
    with a controller replay also ``controller_disagreement``. PDF and PNG each (:func:`style.save`).
    """
    out_dir = Path(out_dir)
    paths: list[Path] = []
    drawn = [("replay_trajectories", lambda: fig_subject_trajectories(result.log))]
    if result.config is not None:
        s, st, m = result.config.scenario, result.states, result.metrics
        name = Path(result.log.source).name
        times = result.config.snapshot_times or None
        drawn += [
            ("fig_formation_error_real", lambda: fig_formation_error_real(s, st, m, log_name=name)),
            ("fig_formation_traj_real",
             lambda: fig_formation_traj_real(s, st, m, log_name=name, snapshot_times=times)),
            ("fig_formation_scenario", lambda: fig_formation_scenario(s, st, m, times, log_name=name)),
        ]
        if result.controller is not None:
            drawn.append(("controller_disagreement",
                          lambda: fig_controller_disagreement(st, result.controller)))
    for stem, draw in drawn:
        plot = draw()
        try:
            paths += style.save(plot.figure, out_dir, stem)
        finally:
            plt.close(plot.figure)
    return paths


def hardware_figures(log_path: str | Path = "data/simulated_hardware_tracker.csv",
                     config_path: str | Path = "configs/replay/hardware.toml",
                     out_dir: str | Path = "figures", *,
                     controller: bool = False) -> list[Path]:
    """The paper's hardware figures drawn from a log through the replay (what ``make figures`` calls).

    Reads ``log_path`` with the replay config and saves ``formation_error_real``,
    ``formation_traj_real``, ``formation_scenario`` and ``replay_trajectories`` (plus
    ``controller_disagreement`` with ``controller=True``, which runs the NMPC at every step) into
    ``out_dir``.
    """
    from repro.replays.pipeline import replay

    return draw_replay_figures(replay(log_path, config_path, controller=controller), out_dir)
