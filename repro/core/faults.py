"""Fault models of the closed loop: measurement drops, a UAV that stops, a wind gust (all off by default).

Measurement noise, delay and plant/model mismatch are applied directly by :mod:`repro.sim.simulate`
(``faults.position_noise_std`` ... ``faults.mismatch_drag``). This module holds the rest, as small
pure pieces the simulation calls:

- :func:`predict_own_states` and :func:`delay_views`: delay compensation
  (``faults.delay_compensation``). A UAV whose measurements are d steps old rolls its own state
  forward through its prediction model (eq. 2) with the inputs it applied since, and predicts the
  other UAVs forward by constant velocity (the paper's neighbour model, docs/model.md#prediction).

- :class:`NeighbourEstimator`: each UAV's own estimate of every other UAV when neighbour
  measurements are lost with probability ``faults.drop_probability``. A lost measurement is
  replaced by the last one received, aged by constant-velocity prediction (the same prediction the
  paper uses for neighbours, docs/model.md#prediction); the age is recorded. UAV i's estimate is built from what
  UAV i received only (the knowledge boundary of :mod:`repro.core.agent`).
- :class:`StopFault`: UAV ``faults.stop_uav`` fails at ``faults.stop_time``. In ``"hover"`` mode its
  NMPC output is replaced by a dumb position hold (:func:`hover_hold_input`) at the point where it
  failed; the others do not know (a silent failure): they keep it in their formation law and avoid
  it as any other UAV. In ``"dropout"`` mode it freezes where it is (a static obstacle) and the
  others drop it from their formation graph; they still sense and avoid it.
- :class:`Gust`: an additive acceleration ``a(t)`` on every UAV's plant, a "1 - cos" discrete gust
  of given start, duration and peak vector; :func:`disturbed_step` integrates the plant with it.

The new fault settings are read with ``getattr(s.faults, name, default)`` (:data:`FAULT_DEFAULTS`),
so this module works whether or not :class:`repro.core.scenario.FaultConfig` declares them yet.

Numerical core: numpy only; no files, no prints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from repro.core import dynamics, flatness
from repro.core.dynamics import QuadrotorParams
from repro.core.topology import Digraph
from repro.errors import ConfigError, ShapeError

__all__ = [
    "FAULT_DEFAULTS",
    "DROP_STREAM",
    "HOVER_KP",
    "HOVER_KD",
    "HOVER_ACCEL_MAX",
    "fault_setting",
    "predict_own_states",
    "predict_through_dead_time",
    "delay_views",
    "NeighbourEstimator",
    "view_sensing_sets",
    "hover_hold_input",
    "StopFault",
    "without_uav",
    "Gust",
    "disturbed_step",
]

FAULT_DEFAULTS: dict[str, object] = {
    "delay_compensation": False,
    "stop_uav": 0,
    "stop_time": 0.0,
    "stop_mode": "hover",
    "gust_start": 0.0,
    "gust_duration": 0.0,
    "gust_accel": (0.0, 0.0, 0.0),
}
"""Fault settings not (yet) in :class:`repro.core.scenario.FaultConfig`, with the values that mean "off"."""

DROP_STREAM = 0xD509
"""Tag of the random stream of measurement drops, ``default_rng([seed, DROP_STREAM])``: separate from
the noise stream ``default_rng(seed)``, so switching drops on leaves the noise realisation unchanged."""

HOVER_KP = 2.0
"""Position gain of the hover hold [1/s^2]: natural frequency 1.41 rad/s, far below the attitude
loop's 1/tau = 8.6 rad/s, so the first-order attitude lag barely matters."""
HOVER_KD = 2.0 * math.sqrt(HOVER_KP)
"""Velocity gain of the hover hold [1/s]: critical damping of the double integrator."""
HOVER_ACCEL_MAX = 4.0
"""Largest commanded hover-hold acceleration [m/s^2] (about g tan 0.4, what the tilt limit allows)."""


def fault_setting(faults, name: str):
    """A fault setting of a :class:`~repro.core.scenario.FaultConfig`, or its "off" default if not declared."""
    return getattr(faults, name, FAULT_DEFAULTS[name])


# --------------------------------------------------------------------------------------------------
# Delay compensation


def predict_own_states(x_meas: np.ndarray, u_since: np.ndarray, h: float, model: QuadrotorParams) -> np.ndarray:
    """Each UAV's own state now, from its d-step-old measurement ``x_meas`` (n, 9) and the inputs it applied
    since, ``u_since`` (d, n, 4), through the prediction model (forward Euler, eq. 2). d = 0 returns a copy.

    Row i uses UAV i's own measurement and inputs only.
    """
    x = np.array(x_meas, dtype=float, copy=True)
    for u in u_since:
        x = dynamics.euler_step(x, u, h, model)
    return x


def predict_through_dead_time(x: np.ndarray, u_sent: np.ndarray, dead_time: float,
                              model: QuadrotorParams) -> np.ndarray:
    """Each UAV's own state ``dead_time`` [s] ahead, when the input it computes now starts to act.

    A vehicle with an input dead time keeps responding to the input already sent, ``u_sent`` (n, 4),
    for ``dead_time`` after a new one is computed; the NMPC therefore plans from the state at that
    moment, predicted from ``x`` (n, 9) by the prediction model (eq. 1, one RK4 step with ZOH input).
    """
    if dead_time <= 0.0:
        return np.array(x, dtype=float, copy=True)
    return dynamics.rk4_step(x, u_sent, dead_time, model, substeps=2)


def delay_views(p: np.ndarray, v: np.ndarray, x_own: np.ndarray, age_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-UAV views (n, n, 3) with delayed measurements of the others predicted forward by ``age_s`` [s].

    ``p, v`` are (n, n, 3) views (row i: what UAV i received, :class:`NeighbourEstimator`) or (n, 3)
    measurements received alike by all; other UAVs are moved by constant velocity, ``p + age_s v``;
    the diagonal is each UAV's own predicted state ``x_own`` (n, 9) (:func:`predict_own_states`).
    """
    n = x_own.shape[0]
    p_view = np.broadcast_to(p, (n, n, 3)) + age_s * np.broadcast_to(v, (n, n, 3))
    v_view = np.array(np.broadcast_to(v, (n, n, 3)), copy=True)
    idx = np.arange(n)
    p_view[idx, idx] = x_own[:, :3]
    v_view[idx, idx] = x_own[:, 3:6]
    return p_view, v_view


# --------------------------------------------------------------------------------------------------
# Neighbour measurement drops


class NeighbourEstimator:
    """Every UAV's estimate of every other UAV under random loss of neighbour measurements.

    Entry ``[i, j]`` is what UAV i believes about UAV j. Each step each measurement (i, j), i != j, is
    lost independently with probability ``p_drop``; UAV i then keeps its last received p_j, v_j and
    predicts ``p_j + age h v_j`` (constant velocity). Its own state is never dropped. At the first
    step every measurement arrives (the mission starts with known positions).

    Parameters
    ----------
    n : int
        Number of UAVs.
    h : float
        Control period [s].
    p_drop : float
        Loss probability in [0, 1].
    rng : numpy.random.Generator
        Source of the losses (its own stream, :data:`DROP_STREAM`).
    """

    def __init__(self, n: int, h: float, p_drop: float, rng: np.random.Generator):
        if not 0.0 <= p_drop <= 1.0:
            raise ConfigError(f"faults.drop_probability: expected a probability in [0, 1], got {p_drop!r}")
        self.n, self.h, self.p_drop, self.rng = int(n), float(h), float(p_drop), rng
        self.last_p: np.ndarray | None = None  # (n, n, 3) last received p_j, per receiver i
        self.last_v: np.ndarray | None = None
        self.age = np.zeros((self.n, self.n), dtype=np.int64)  # steps since (i, j) was last received
        self.lost_count = 0
        self.measurement_count = 0
        self.max_age = 0

    def update(self, p: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Take this step's measurements ``p, v`` (n, 3); return ``(p_view, v_view)``, each (n, n, 3)."""
        n = self.n
        if p.shape != (n, 3) or v.shape != (n, 3):
            raise ShapeError(f"NeighbourEstimator.update: expected p, v of shape ({n}, 3), got {p.shape}, "
                             f"{v.shape}")
        if self.last_p is None:
            self.last_p = np.broadcast_to(p, (n, n, 3)).copy()
            self.last_v = np.broadcast_to(v, (n, n, 3)).copy()
            return self.last_p.copy(), self.last_v.copy()
        lost = self.rng.random((n, n)) < self.p_drop
        np.fill_diagonal(lost, False)
        self.age = np.where(lost, self.age + 1, 0)
        keep = lost[..., None]
        self.last_p = np.where(keep, self.last_p, p[None])
        self.last_v = np.where(keep, self.last_v, v[None])
        self.lost_count += int(lost.sum())
        self.measurement_count += n * (n - 1)
        self.max_age = max(self.max_age, int(self.age.max()))
        return self.last_p + (self.age[..., None] * self.h) * self.last_v, self.last_v.copy()

    def info(self) -> dict:
        """Summary numbers for the run's ``info``: lost fraction and the largest age [steps]."""
        frac = self.lost_count / self.measurement_count if self.measurement_count else 0.0
        return {"drop_lost_fraction": frac, "drop_max_age_steps": self.max_age}


def view_sensing_sets(p_view: np.ndarray, radius: float, max_count: int) -> np.ndarray:
    """Indices (n, max_count) of the nearest other UAVs within ``radius`` [m] *as UAV i believes*; -1 pads.

    Row i ranks the distances ``||p_view[i, j] - p_view[i, i]||``, i.e. UAV i's own estimates
    (:class:`NeighbourEstimator`), so a lost measurement moves j in i's view only. Dense O(n^2):
    used only when drops are on (the KD-tree of :func:`repro.core.agent.sensing_sets` serves the fresh case).
    """
    n = p_view.shape[0]
    out = np.full((n, max_count), -1, dtype=np.int64)
    if n < 2 or max_count == 0:
        return out
    own = p_view[np.arange(n), np.arange(n)]  # (n, 3)
    d = np.linalg.norm(p_view - own[:, None, :], axis=-1)
    np.fill_diagonal(d, np.inf)
    order = np.argsort(d, axis=1, kind="stable")[:, :max_count]
    near = np.take_along_axis(d, order, axis=1) <= radius
    out[:, : order.shape[1]] = np.where(near, order, -1)  # rows are sorted, so the -1 padding is a tail
    return out


# --------------------------------------------------------------------------------------------------
# A UAV that stops


def hover_hold_input(x: np.ndarray, p_hold: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """Input (4,) of a dumb position hold at ``p_hold`` from the UAV's own measured state ``x`` (9,).

    A critically damped PD, ``a = -k_p (p - p_hold) - k_d v`` (norm capped at
    :data:`HOVER_ACCEL_MAX`), turned into thrust and attitude references by differential flatness
    (docs/model.md#flatness, flat thrust), then clipped to the input box (eqs. 15-17). It avoids nothing.
    """
    a = -HOVER_KP * (x[:3] - p_hold) - HOVER_KD * x[3:6]
    norm = float(np.linalg.norm(a))
    if norm > HOVER_ACCEL_MAX:
        a *= HOVER_ACCEL_MAX / norm
    _, u = flatness.reference_attitude(a, x[3:6], x[8], params, thrust_ref="flat")
    return np.clip(u, params.u_min, params.u_max)


def without_uav(graph: Digraph, idx: int) -> Digraph:
    """``graph`` with every edge out of UAV ``idx`` (0-based) removed: nobody listens to it any more."""
    keep = [(e, w) for e, w in zip(graph.edges, graph.weights, strict=True) if e[0] != idx + 1]
    return Digraph.from_edges(graph.n, [e for e, _ in keep], [w for _, w in keep])


@dataclass(frozen=True)
class StopFault:
    """UAV ``uav`` (0-based) fails at step ``step``: it hovers, or it freezes and leaves the formation.

    Build with :meth:`from_scenario`; None means no stop fault.
    """

    uav: int
    step: int
    mode: str

    @classmethod
    def from_scenario(cls, s) -> StopFault | None:
        """The stop fault of scenario ``s`` (None when ``faults.stop_uav = 0``).

        Raises
        ------
        ConfigError
            On an id outside 1..n, a negative time, an unknown mode, or a dropout that leaves some
            later formation phase without a directed spanning tree among the remaining UAVs.
        """
        f = s.faults
        uid = fault_setting(f, "stop_uav")
        t_stop = float(fault_setting(f, "stop_time"))
        mode = fault_setting(f, "stop_mode")
        if isinstance(uid, bool) or not isinstance(uid, int | np.integer) or uid < 0:
            raise ConfigError(f"faults.stop_uav: expected a UAV id 1..{s.n_agents} (0 = no stop), "
                              f"got {uid!r}")
        if uid == 0:
            return None
        if uid > s.n_agents:
            raise ConfigError(f"faults.stop_uav: UAV {uid} does not exist; ids are 1..{s.n_agents}")
        if not (math.isfinite(t_stop) and t_stop >= 0):
            raise ConfigError(f"faults.stop_time: expected a time >= 0 [s], got {t_stop!r}")
        if mode not in ("hover", "dropout"):
            raise ConfigError(f"faults.stop_mode: expected one of 'hover', 'dropout', got {mode!r}")
        if mode == "dropout" and s.n_agents > 1:
            rest = [k for k in range(s.n_agents) if k != uid - 1]
            for k, ph in enumerate(s.phases):
                if k + 1 < len(s.phases) and s.phases[k + 1].t_start <= t_stop:
                    continue  # this phase is over before the UAV drops out
                new_id = {old + 1: k + 1 for k, old in enumerate(rest)}  # 1-based ids without the stopped UAV
                sub = Digraph.from_edges(len(rest), [(new_id[a], new_id[b]) for a, b in ph.edges
                                                     if a != uid and b != uid])
                if not sub.has_spanning_tree:
                    raise ConfigError(
                        f"faults.stop_mode = 'dropout': without UAV {uid} the graph of phases[{k}] "
                        f"({ph.name}) has no directed spanning tree, so the others cannot keep a formation; "
                        f"use stop_mode = 'hover' or stop another UAV")
        step = int(math.ceil(t_stop / s.nmpc.h - 1e-9))
        return cls(uav=uid - 1, step=step, mode=mode)


# --------------------------------------------------------------------------------------------------
# Wind gust


@dataclass(frozen=True)
class Gust:
    """A "1 - cos" gust, ``a(t) = a_peak (1 - cos(2 pi (t - start) / duration)) / 2`` while it blows.

    Attributes
    ----------
    start, duration : float
        [s]; ``duration = 0`` means no gust.
    accel : (3,) tuple
        Peak additive acceleration [m/s^2] on every UAV (a uniform wind field).
    """

    start: float
    duration: float
    accel: tuple[float, float, float]

    @classmethod
    def from_scenario(cls, s) -> Gust | None:
        """The gust of scenario ``s`` (None when ``faults.gust_duration = 0`` or the peak is zero)."""
        f = s.faults
        start = float(fault_setting(f, "gust_start"))
        duration = float(fault_setting(f, "gust_duration"))
        accel = tuple(float(a) for a in fault_setting(f, "gust_accel"))
        if len(accel) != 3 or not all(math.isfinite(a) for a in accel):
            raise ConfigError(f"faults.gust_accel: expected 3 finite numbers [m/s^2], got {accel!r}")
        if not (math.isfinite(start) and start >= 0 and math.isfinite(duration) and duration >= 0):
            raise ConfigError(f"faults.gust_start / gust_duration: expected times >= 0 [s], got {start!r}, "
                              f"{duration!r}")
        if duration == 0.0 or not any(accel):
            return None
        return cls(start=start, duration=duration, accel=accel)  # type: ignore[arg-type]

    def accel_at(self, t) -> np.ndarray:
        """Acceleration (..., 3) [m/s^2] at times ``t`` (...) [s]."""
        t = np.asarray(t, dtype=float)
        phase = (t - self.start) / self.duration
        inside = (phase >= 0.0) & (phase <= 1.0)
        shape = np.where(inside, 0.5 * (1.0 - np.cos(2.0 * np.pi * phase)), 0.0)
        return shape[..., None] * np.asarray(self.accel)

    def active(self, t0: float, t1: float) -> bool:
        """Whether the gust overlaps the interval [t0, t1] [s]."""
        return t1 > self.start and t0 < self.start + self.duration


def disturbed_step(x: np.ndarray, u: np.ndarray, h: float, params: QuadrotorParams, t0: float, gust: Gust,
                   plant: str = "rk4", substeps: int = 5) -> np.ndarray:
    """Advance the plant (..., 9) by ``h`` from time ``t0`` with the gust acceleration added to (1b).

    ``plant = "rk4"``: classical RK4 with ``substeps`` sub-steps and zero-order-hold input, the
    gust evaluated at each stage time (as :func:`repro.core.dynamics.rk4_step`); ``"euler"``: one
    forward-Euler step with the gust at ``t0`` (eq. 2).
    """

    def rhs(y, t):
        d = dynamics.f(y, u, params)
        d[..., 3:6] += gust.accel_at(t)
        return d

    if plant == "euler":
        return x + h * rhs(x, t0)
    dt = h / substeps
    y = np.array(x, dtype=float, copy=True)
    for m in range(substeps):
        t = t0 + m * dt
        k1 = rhs(y, t)
        k2 = rhs(y + 0.5 * dt * k1, t + 0.5 * dt)
        k3 = rhs(y + 0.5 * dt * k2, t + 0.5 * dt)
        k4 = rhs(y + dt * k3, t + dt)
        y = y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return y
