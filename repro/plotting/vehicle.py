"""What a vehicle knew and the model did not, for one UAV of a saved run (``repro trace``, docs/vehicle.md).

Drawn from a run directory only: the states and inputs of run.npz and its ``trace_*`` arrays (the plant's
telemetry, e.g. RotorPy's rotor speeds, and with ``sim.trace`` the controller's obstacle row and
linearisation point, :data:`repro.sim.simulate.TRACE_PREFIX`).
"""

from __future__ import annotations

import numpy as np

from repro.core.scenario import Scenario
from repro.errors import DataFormatError
from repro.plotting import style  # noqa: I001  (forces the Agg backend before pyplot)
from repro.plotting.plot import THRESHOLD_COLOR, Plot
from repro.sim.simulate import SimResult

__all__ = ["TRACE_NEEDED", "vehicle_trace", "obstacle_distance"]

#: the trace arrays the figure needs (a RotorPy run with sim.trace = true has them all)
TRACE_NEEDED = ("rotor_speed", "rotor_clipped", "thrust_delivered", "obstacle_slack", "obstacle_dual", "p_lin1")


def obstacle_distance(s: Scenario, p: np.ndarray) -> np.ndarray:
    """d_im of positions ``p`` (K, 3) to the nearest cylinder: centre distance minus (r_o + r_UAV) [m], (K,)."""
    obs = s.obstacles_array()
    if obs.size == 0:
        return np.full(p.shape[0], np.inf)
    d = np.linalg.norm(p[:, None, :2] - obs[None, :, :2], axis=-1) - obs[None, :, 2] - s.scenario.r_uav
    return d.min(axis=1)


def vehicle_trace(s: Scenario, res: SimResult, uav: int, t_range: tuple[float, float] | None = None) -> Plot:
    """Seven panels over time for UAV ``uav`` (1-based): tilt, thrust, altitude, rotor saturation, the obstacle
    row (distance and slack), its multiplier with the fallback steps, and the linearisation point's error.

    The linearisation point of stage 1 predicts the position ``nmpc.input_delay + h`` after the measurement;
    it is compared with the true position at that time (linear between samples).
    """
    if missing := [k for k in TRACE_NEEDED if k not in res.trace]:
        raise DataFormatError(f"the run has no trace arrays {missing}: fly it with [plant] kind = \"rotorpy\" and "
                              "sim.trace = true")
    i = uav - 1
    if not 0 <= i < res.x.shape[1]:
        raise DataFormatError(f"--uav: expected 1..{res.x.shape[1]}, got {uav}")
    tr, t, x, u = res.trace, res.t, res.x[:, i], res.u[:, i]
    tk = t[:-1]
    fig, ax = style.new_figure(style.SINGLE_COLUMN_IN * 1.6, 9.0, nrows=7, sharex=True)
    plot = Plot(fig, list(ax))
    tilt = np.arccos(np.clip(np.cos(x[:, 6]) * np.cos(x[:, 7]), -1.0, 1.0))
    tilt_cmd = np.arccos(np.clip(np.cos(u[:, 1]) * np.cos(u[:, 2]), -1.0, 1.0))
    plot.add("tilt", *ax[0].plot(t, tilt, color="k", lw=0.9, label="tilt"))
    plot.add("tilt_cmd", *ax[0].plot(tk, tilt_cmd, color="C1", lw=0.6, label="commanded"))
    ax[0].set_ylabel("tilt [rad]")
    plot.add("thrust_cmd", *ax[1].plot(tk, u[:, 0], color="C1", lw=0.6, label="commanded $T$"))
    plot.add("thrust", *ax[1].plot(tk, tr["thrust_delivered"][:, i], color="k", lw=0.9, label="rotors deliver"))
    ax[1].set_ylabel("$T$ [m/s$^2$]")
    plot.add("z", *ax[2].plot(t, x[:, 2], color="k", lw=0.9, label="$p_z$"))
    plot.add("z_ref", *ax[2].plot(t, res.z[:, i, 2], color="C0", lw=0.6, ls="--", label="$z_z$"))
    ax[2].set_ylabel("altitude [m]")
    w = tr["rotor_speed"][:, i]
    plot.add("clipped", *ax[3].plot(tk, tr["rotor_clipped"][:, i], color="C3", lw=0.9, label="rotor command clipped"))
    plot.add("rotor_max", *ax[3].plot(tk, w.max(axis=1) / np.nanmax(w), color="k", lw=0.5, label="max rotor / peak"))
    ax[3].set_ylabel("saturation")
    d = obstacle_distance(s, x[:, :3])
    plot.add("d_im", *ax[4].plot(t, d, color="k", lw=0.9, label="$d_{im}$"))
    plot.add("slack", *ax[4].plot(tk, tr["obstacle_slack"][:, i], color="C3", lw=0.7, label="obstacle slack"))
    plot.add("zero", ax[4].axhline(0.0, color=THRESHOLD_COLOR, ls="--", lw=0.8))
    ax[4].set_ylabel("[m]")
    ax[4].set_ylim(-0.1, 0.4)
    dual = tr["obstacle_dual"][:, i]
    plot.add("dual", *ax[5].plot(tk, dual, color="k", lw=0.8, label="obstacle multiplier (OSQP)"))
    fb = np.flatnonzero(res.fallback[:, i])
    plot.add("fallback", *ax[5].plot(tk[fb], np.full(fb.size, 1.0), "|", color="C3", ms=6,
                                     label="solved by the fallback (no multiplier)"))
    ax[5].set_yscale("symlog", linthresh=1.0)
    ax[5].set_ylabel("$|y|$")
    lead = float(s.nmpc.input_delay) + float(s.nmpc.h)
    p_true = np.stack([np.interp(tk + lead, t, x[:, a]) for a in range(3)], axis=1)
    err = np.linalg.norm(tr["p_lin1"][:, i] - p_true, axis=1)
    keep = tk + lead <= t[-1]
    plot.add("lin_err", *ax[6].plot(tk[keep], 1e3 * err[keep], color="k", lw=0.8,
                                    label="linearisation point - true position, stage 1"))
    ax[6].set_ylabel("[mm]")
    ax[6].set_xlabel("time [s]")
    for a in ax:
        a.legend(loc="upper left", fontsize="x-small", frameon=False, ncol=2)
    if t_range is not None:
        ax[-1].set_xlim(*t_range)
    fig.suptitle(f"{s.name}: UAV {uav}", fontsize="small")
    return plot
