"""System identification of a vehicle for the NMPC's model: dead time, tau and K per attitude axis,
the thrust lag and the linear drag, by least squares (:func:`scipy.optimize.least_squares`).

Data: a record of commanded inputs ``u`` (K, n, 4) and true or measured states ``x`` (K+1, n, 9)
sampled every ``h`` seconds (a step test, :func:`step_test_inputs`, or any closed-loop run that
saved its inputs). Every UAV of the record contributes to one fit (they are the same vehicle type).

Models fitted (inputs held constant over each sample, as the plant receives them):

- attitude axis ``a`` in (phi, theta), commanded ``r`` = phi_ref or theta_ref:
  ``a'(t) = (K r(t - t_d) - a(t)) / tau``. The delayed zero-order-hold input switches inside a
  sample; both pieces are integrated exactly (:func:`lag_response`), so the fit is exact on a
  plant that is this model (the toolkit's own, with ``t_d = 0``) and smooth in ``t_d``. Output
  error: the response is simulated over the whole record from the first measured angle.
- thrust lag and drag, from the velocity: the delivered specific thrust ``T_e' = (T - T_e) / tau_T``
  and ``v' = R(phi, theta, psi) e3 T_e - g e3 - D_a v``, with the measured attitude. Equation
  error: one-sample-ahead predictions of v (open-loop integration of a double integrator would
  drift and swamp the drag).

Quality: per fitted signal the RMS residual and ``R^2 = 1 - SS_res / SS_tot``.

Numerical core: numpy/scipy only, no files, no prints.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares

from repro.core import dynamics
from repro.errors import DataFormatError

__all__ = ["StepTestPlan", "step_test_inputs", "run_step_test", "lag_response", "AxisFit", "Identification", "identify",
           "velocity_prediction_error", "position_prediction_error", "speed_margin", "toml_fragment",
           "resonant_response", "ResonantFit", "fit_resonant", "tube_margins", "RATE_WEIGHT",
           "saturation_probe_inputs", "run_saturation_probe"]

APPROXIMATION_SPEED_MARGIN = 0.02
"""m/s: the part of ``nmpc.speed_margin`` that covers the QP's own approximation of the speed ball (its
tangent at the linearisation velocity, and the samples between stages), needed on the toolkit's own
plant too; the default ``speed_margin`` is this value (docs/model.md#limits)."""


@dataclass(frozen=True)
class StepTestPlan:
    """An open-loop doublet per input channel around hover: roll, pitch, then thrust.

    Each doublet is ``+amp`` for ``hold`` s, ``-amp`` for ``hold`` s, then ``rest`` s at the trim.
    """

    angle_step: float = 0.1  # rad
    thrust_step: float = 1.0  # m/s^2
    hold: float = 1.0  # s: long enough for the attitude to settle (the K fit needs the steady state)
    rest: float = 1.0  # s
    lead: float = 0.5  # s at hover before the first doublet


def step_test_inputs(plan: StepTestPlan, h: float, n: int, g: float) -> np.ndarray:
    """The step-test inputs (K, n, 4) [m/s^2, rad, rad, rad/s] at period ``h`` [s] for ``n`` vehicles."""
    def seg(seconds):
        return int(round(seconds / h))

    rows = [np.tile([g, 0.0, 0.0, 0.0], (seg(plan.lead), 1))]
    for channel, amp in ((1, plan.angle_step), (2, plan.angle_step), (0, plan.thrust_step)):
        for sign, seconds in ((1.0, plan.hold), (-1.0, plan.hold), (0.0, plan.rest)):
            block = np.tile([g, 0.0, 0.0, 0.0], (seg(seconds), 1))
            block[:, channel] += sign * amp
            rows.append(block)
    u = np.concatenate(rows)
    return np.repeat(u[:, None, :], n, axis=1)


def run_step_test(plant, x0: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fly the open-loop inputs ``u`` (K, n, 4) on ``plant`` (:class:`repro.core.plant.Plant`) from ``x0`` (n, 9):
    times (K+1,) [s] and true states (K+1, n, 9)."""
    x = np.empty((u.shape[0] + 1,) + np.shape(x0))
    x[0] = plant.reset(x0)
    try:
        for k in range(u.shape[0]):
            x[k + 1] = plant.step(u[k], k * plant.h)
    finally:
        plant.close()
    return np.arange(u.shape[0] + 1) * plant.h, x


def saturation_probe_inputs(angle: float, h: float, g: float, hold: float = 0.3, lead: float = 0.2) -> np.ndarray:
    """The saturation probe (K, 1, 4) at period ``h`` [s]: hover for ``lead`` s, then ``phi_ref = +angle`` for
    ``hold`` s, ``-angle`` for ``hold`` s (a step of ``2 angle``, the largest the input box allows when
    ``angle = angle_max``: a bang-bang reversal), then level for ``hold`` s; thrust at hover throughout.

    The doublets of :class:`StepTestPlan` are small (0.1 rad) so that the fits see the linear response; this
    asks whether the vehicle's own attitude loop can follow the largest step the NMPC may command without
    asking a rotor for a speed it does not have (RotorPy's Hummingbird cannot: kp_att 544 through 5 ms motors
    drives a rotor to 0 rad/s on a 0.3 rad error).
    """
    def seg(seconds):
        return int(round(seconds / h))

    rows = [np.tile([g, 0.0, 0.0, 0.0], (seg(lead), 1))]
    for sign in (1.0, -1.0, 0.0):
        block = np.tile([g, 0.0, 0.0, 0.0], (seg(hold), 1))
        block[:, 1] = sign * angle
        rows.append(block)
    return np.concatenate(rows)[:, None, :]


def run_saturation_probe(plant, x0: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Fly the probe ``u`` (K, n, 4) open loop on ``plant``: (true states (K+1, n, 9), rotor-clipped fraction
    (K, n) per sample from the plant's ``telemetry()``), or None for a plant that reports no rotor telemetry
    (the toolkit's own plant has no rotors to saturate)."""
    x = np.empty((u.shape[0] + 1,) + np.shape(x0))
    clipped = np.empty(u.shape[:2])
    x[0] = plant.reset(x0)
    try:
        for k in range(u.shape[0]):
            x[k + 1] = plant.step(u[k], k * plant.h)
            telemetry = getattr(plant, "telemetry", None)
            if telemetry is None or "rotor_clipped" not in (tm := telemetry()):
                return None
            clipped[k] = tm["rotor_clipped"]
    finally:
        plant.close()
    return x, clipped


def lag_response(r: np.ndarray, y0, h: float, tau: float, gain: float, dead_time: float) -> np.ndarray:
    """Exact samples (K+1, ...) of ``y' = (gain r(t - dead_time) - y) / tau`` for a zero-order-hold input
    ``r`` (K, ...) of period ``h`` [s] (``r[k]`` held on [k h, (k+1) h); before t = 0 it is ``r[0]``).

    With ``dead_time = m h + delta`` (0 <= delta < h), on [t_k, t_k + delta) the input is r[k-m-1] and on
    [t_k + delta, t_{k+1}) it is r[k-m]; each piece is the exact first-order step.
    """
    r = np.asarray(r, dtype=float)
    m = int(np.floor(dead_time / h + 1e-12))
    delta = dead_time - m * h
    idx = np.arange(r.shape[0])
    r_late = gain * r[np.clip(idx - m, 0, None)]
    r_early = gain * r[np.clip(idx - m - 1, 0, None)]
    a1, a2 = np.exp(-delta / tau), np.exp(-(h - delta) / tau)
    y = np.empty((r.shape[0] + 1,) + r.shape[1:])
    y[0] = y0
    for k in range(r.shape[0]):  # a scalar recursion per sample; records are a few thousand samples
        y1 = a1 * y[k] + (1.0 - a1) * r_early[k]
        y[k + 1] = a2 * y1 + (1.0 - a2) * r_late[k]
    return y


def resonant_response(r: np.ndarray, y0, h: float, tau: float, omega: float, zeta: float, gain: float,
                      dead_time: float) -> np.ndarray:
    """Exact samples (K+1, ...) of a first-order lag in series with a resonant pair, from rest at ``y0``:

    ``w' = (gain r(t - dead_time) - w) / tau``, ``y'' = omega^2 (w - y) - 2 zeta omega y'`` (unit DC gain of the
    pair), for a zero-order-hold input ``r`` (K, ...) of period ``h`` [s]. This is the shape of an attitude loop
    whose PD law acts through first-order motors (a real pole and a lightly damped pair); ``omega -> inf``
    gives :func:`lag_response`. The delayed input is split within each sample as there; each piece is the
    exact transition ``x+ = e^(A dt) x + A^-1 (e^(A dt) - I) B r`` of ``x = (y, y', w)``.
    """
    from scipy.linalg import expm

    r = np.asarray(r, dtype=float)
    m = int(np.floor(dead_time / h + 1e-12))
    delta = dead_time - m * h
    idx = np.arange(r.shape[0])
    r_late, r_early = r[np.clip(idx - m, 0, None)], r[np.clip(idx - m - 1, 0, None)]
    A = np.array([[0.0, 1.0, 0.0], [-omega**2, -2.0 * zeta * omega, omega**2], [0.0, 0.0, -1.0 / tau]])
    B = np.array([0.0, 0.0, gain / tau])
    steps = []
    for dt in (delta, h - delta):
        E = expm(A * dt)
        steps.append((E, np.linalg.solve(A, (E - np.eye(3)) @ B)))
    state = np.zeros(r.shape[1:] + (3,))
    state[..., 0] = y0
    state[..., 2] = y0  # at rest: w = y
    y = np.empty((r.shape[0] + 1,) + r.shape[1:])
    y[0] = state[..., 0]
    for k in range(r.shape[0]):  # a 3-state recursion per sample; records are a few thousand samples
        for (E, G), rk in zip(steps, (r_early[k], r_late[k]), strict=True):
            state = state @ E.T + np.multiply.outer(rk, G)
        y[k + 1] = state[..., 0]
    return y


@dataclass(frozen=True)
class ResonantFit:
    """One attitude axis as :func:`resonant_response`: dead time [s], tau [s], natural frequency omega [rad/s],
    damping zeta [-], gain K [-], RMS residual [rad], R^2 [-]. ``rings`` when the pair has a resonant peak
    (zeta < 1/sqrt(2)) inside the control bandwidth (omega below the Nyquist rate of the 0.01 s record)."""

    dead_time: float
    tau: float
    omega: float
    zeta: float
    gain: float
    rms: float
    r2: float

    @property
    def rings(self) -> bool:
        return self.zeta < 1.0 / np.sqrt(2.0)

    @property
    def frequency_hz(self) -> float:
        """Damped frequency of the pair, ``omega sqrt(1 - zeta^2) / 2 pi`` [Hz] (0 when not oscillatory)."""
        if not np.isfinite(self.omega) or self.zeta >= 1.0:
            return 0.0
        return float(self.omega * np.sqrt(1.0 - self.zeta**2) / (2.0 * np.pi))


def fit_resonant(ref: np.ndarray, y: np.ndarray, h: float, first: AxisFit | None = None) -> ResonantFit:
    """Fit (dead time, tau, omega, zeta, K) of one attitude axis by output error: ``ref`` (K, n), ``y`` (K+1, n).

    Started from the first-order fit ``first`` (tau, K, dead time) with a pair at 25 rad/s, zeta 0.3. The
    first-order model is the limit omega -> inf, outside the bounds (omega up to the Nyquist rate); when no pair
    beats it, the first-order fit is returned with omega = inf (no ringing).
    """
    ref, y = np.asarray(ref, float), np.asarray(y, float)
    first = first or _fit_axis(ref, y, h)

    def residual(p):
        return (resonant_response(ref, y[0], h, p[1], p[2], p[3], p[4], p[0]) - y).ravel()

    x0 = [min(first.dead_time, 9 * h), first.tau, 25.0, 0.3, first.gain]
    fit = least_squares(residual, x0=x0, bounds=([0.0, 1e-3, 2.0, 0.01, 0.05], [10 * h, 2.0, 0.5 * np.pi / h, 3.0, 5.0]),
                        x_scale=[h, 0.1, 10.0, 0.3, 1.0], xtol=1e-10, ftol=1e-10, gtol=1e-10)
    res = residual(fit.x)
    rms = float(np.sqrt(np.mean(res**2)))
    if rms >= first.rms:  # no pair improves on the lag (a first-order plant): the lag is the answer, omega = inf
        return ResonantFit(dead_time=first.dead_time, tau=first.tau, omega=float("inf"), zeta=1.0, gain=first.gain,
                           rms=first.rms, r2=first.r2)
    return ResonantFit(dead_time=float(fit.x[0]), tau=float(fit.x[1]), omega=float(fit.x[2]), zeta=float(fit.x[3]),
                       gain=float(fit.x[4]), rms=rms, r2=_r2(res, y.ravel()))


@dataclass(frozen=True)
class AxisFit:
    """One attitude axis: dead time [s], tau [s], K [-], RMS residual [rad], R^2 [-]."""

    dead_time: float
    tau: float
    gain: float
    rms: float
    r2: float


@dataclass(frozen=True)
class Identification:
    """The fitted model: per attitude axis, thrust lag tau_T [s], drag (3,) [1/s] and the velocity fit quality."""

    phi: AxisFit
    theta: AxisFit
    thrust_tau: float
    drag: tuple[float, float, float]
    velocity_rms: float
    velocity_r2: float
    samples: int

    def as_dict(self) -> dict:
        out = {}
        for name in ("phi", "theta"):
            a = getattr(self, name)
            out[name] = {"dead_time_s": a.dead_time, "tau_s": a.tau, "k": a.gain, "rms_rad": a.rms, "r2": a.r2}
        out.update(thrust_tau_s=self.thrust_tau, drag_per_s=list(self.drag), velocity_rms_m_s=self.velocity_rms,
                   velocity_r2=self.velocity_r2, samples=self.samples)
        return out


def _r2(res: np.ndarray, y: np.ndarray) -> float:
    ss = float(np.sum((y - np.mean(y)) ** 2))
    return 1.0 - float(np.sum(res**2)) / ss if ss > 0 else float("nan")


def _fit_axis(ref: np.ndarray, y: np.ndarray, h: float) -> AxisFit:
    """Fit (dead time, tau, K) of one attitude axis: ``ref`` (K, n) commanded, ``y`` (K+1, n) measured."""
    def residual(p):
        return (lag_response(ref, y[0], h, p[1], p[2], p[0]) - y).ravel()

    fit = least_squares(residual, x0=[0.5 * h, 0.1, 1.0], bounds=([0.0, 1e-3, 0.05], [10 * h, 2.0, 5.0]),
                        x_scale=[h, 0.1, 1.0], xtol=1e-12, ftol=1e-12, gtol=1e-12)
    res = residual(fit.x)
    return AxisFit(dead_time=float(fit.x[0]), tau=float(fit.x[1]), gain=float(fit.x[2]),
                   rms=float(np.sqrt(np.mean(res**2))), r2=_r2(res, y.ravel()))


def _fit_velocity(x: np.ndarray, u: np.ndarray, h: float, g: float):
    """Fit (tau_T, d_x, d_y, d_z) from one-sample-ahead velocity predictions."""
    v = x[..., 3:6]
    e3 = dynamics.thrust_direction(x[:-1, :, 6], x[:-1, :, 7], x[:-1, :, 8])  # (K, n, 3) at sample starts
    e3_next = dynamics.thrust_direction(x[1:, :, 6], x[1:, :, 7], x[1:, :, 8])
    direction = 0.5 * (e3 + e3_next)  # the attitude's mean over the sample (trapezoid)

    def predict(p):
        tau_t, drag = p[0], p[1:4]
        te = lag_response(u[..., 0], u[0, :, 0], h, tau_t, 1.0, 0.0)
        # exact mean of the first-order response over each sample (a trapezoid would smear the steps)
        t_mean = u[..., 0] + (te[:-1] - u[..., 0]) * (tau_t / h) * (1.0 - np.exp(-h / tau_t))
        acc = direction * t_mean[..., None] - np.array([0.0, 0.0, g])
        decay = np.exp(-drag * h)
        gain = np.where(drag > 1e-9, (1.0 - decay) / np.maximum(drag, 1e-9), h)
        return decay * v[:-1] + gain * acc

    def residual(p):
        return (predict(p) - v[1:]).ravel()

    fit = least_squares(residual, x0=[0.05, 0.2, 0.2, 0.2], bounds=([1e-4, 0.0, 0.0, 0.0], [1.0, 5.0, 5.0, 5.0]),
                        x_scale=[0.05, 0.1, 0.1, 0.1], xtol=1e-12, ftol=1e-12, gtol=1e-12)
    res = residual(fit.x)
    dv = (v[1:] - v[:-1]).ravel()  # R^2 of the velocity *change* (the part a model has to explain)
    return fit.x, float(np.sqrt(np.mean(res**2))), _r2(res, dv)


def identify(t: np.ndarray, x: np.ndarray, u: np.ndarray, g: float = 9.81) -> Identification:
    """Fit the model to a record of commanded inputs and the states they produced, by least squares.

    Per attitude axis ``a' = (K r(t - t_d) - a) / tau`` (dead time t_d, lag tau, gain K; output error over the
    whole record), and the thrust lag and the drag from one-sample-ahead velocity predictions.

    Parameters
    ----------
    t : array_like, shape (K+1,)
        Uniformly spaced sample times [s] (a step test or a saved run; a Vicon log has no inputs).
    x : array_like, shape (K+1, n, 9)
        Measured states [p, v, phi, theta, psi] (SI, the model's ZYX convention).
    u : array_like, shape (K, n, 4)
        Commanded inputs [T m/s^2, phi_ref, theta_ref, psi_dot_ref], held over each sample.
    g : float, optional
        Gravity [m/s^2].

    Returns
    -------
    Identification
        The fitted parameters with their fit quality (RMS, R^2); :func:`toml_fragment` writes them as a
        model overlay.
    """
    t, x, u = (np.asarray(a, dtype=float) for a in (t, x, u))
    if x.ndim != 3 or x.shape[-1] != 9 or u.ndim != 3 or u.shape[-1] != 4:
        raise DataFormatError(f"identify: expected x (K+1, n, 9) and u (K, n, 4), got {x.shape} and {u.shape}")
    if x.shape[0] != u.shape[0] + 1 or t.shape != (x.shape[0],) or x.shape[1] != u.shape[1]:
        raise DataFormatError(f"identify: t {t.shape}, x {x.shape} and u {u.shape} do not describe one record")
    if u.shape[0] < 20:
        raise DataFormatError(f"identify: need at least 20 samples of commanded inputs, got {u.shape[0]}")
    dt = np.diff(t)
    h = float(np.mean(dt))
    if not np.all(np.isfinite(x)) or np.max(np.abs(dt - h)) > 1e-6 * max(h, 1.0):
        raise DataFormatError("identify: the record must be finite and uniformly sampled")
    for channel, name in ((1, "phi_ref"), (2, "theta_ref"), (0, "thrust")):
        if np.ptp(u[..., channel]) == 0.0:
            raise DataFormatError(f"identify: the commanded {name} never changes; nothing to identify (run "
                                  f"`repro steptest` for a record that excites every axis)")
    phi = _fit_axis(u[..., 1], x[..., 6], h)
    theta = _fit_axis(u[..., 2], x[..., 7], h)
    p, rms, r2 = _fit_velocity(x, u, h, g)
    return Identification(phi=phi, theta=theta, thrust_tau=float(p[0]), drag=tuple(float(d) for d in p[1:4]),
                          velocity_rms=rms, velocity_r2=r2, samples=int(u.shape[0] * u.shape[1]))


def velocity_prediction_error(t: np.ndarray, x: np.ndarray, u: np.ndarray, params: dynamics.QuadrotorParams,
                              dead_time: float, window: float) -> tuple[float, float]:
    """Worst error of the model's velocity predicted ``window`` [s] ahead over a record: (horizontal, vertical) [m/s].

    From every sample ``t_j`` the prediction model ``params`` (eq. 1) is integrated from the recorded state
    ``x[j]`` with the recorded inputs delayed by ``dead_time`` (the input ``u[k]`` acts on
    ``[t_k + dead_time, t_(k+1) + dead_time)``, as the NMPC assumes), and compared with the recorded velocity at
    ``t_j + window`` (linear between samples). With ``window = nmpc.h + dead_time`` this is what the NMPC cannot
    see: it measures at ``t_k`` and bounds the predicted speed from ``t_k + dead_time + h`` on. On a plant that
    is the model the error is the integrator's only.

    Parameters
    ----------
    t : (K+1,) uniformly spaced sample times [s]; x : (K+1, n, 9) states; u : (K, n, 4) commanded inputs.
    params : QuadrotorParams
        The NMPC's (identified) prediction model.
    dead_time, window : float
        [s], ``0 <= dead_time``, ``0 < window``.

    Returns
    -------
    horizontal, vertical : float
        ``max_j ||v_xy(t_j + window) - v_hat_xy||`` and ``max_j |v_z(t_j + window) - v_hat_z|`` over every
        vehicle of the record and every start whose window lies inside it.
    """
    err = _window_error(t, x, u, params, dead_time, window)[:, 3:6]
    return float(np.linalg.norm(err[:, :2], axis=1).max()), float(np.abs(err[:, 2]).max())


def _window_error(t, x, u, params, dead_time: float, window: float) -> np.ndarray:
    """Recorded minus predicted state ``window`` [s] after every start of the record, (starts x n, 9)."""
    t, x, u = (np.asarray(a, dtype=float) for a in (t, x, u))
    dt = float(t[1] - t[0])
    K = u.shape[0]
    starts = np.flatnonzero(t + window <= t[-1] + 1e-12)
    # the delayed input switches at t_k + dead_time: the same offsets from every start on the grid, so the
    # window is cut there and each piece is integrated with its one input (exact ZOH, no smearing)
    first = dead_time % dt
    cuts = np.unique(np.concatenate([[0.0], np.arange(first, window, dt), [window]]))
    cuts = cuts[(cuts >= 0.0) & (cuts <= window)]
    xs = x[starts].reshape(-1, 9)
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        if b - a <= 1e-12:
            continue
        k = np.clip(np.floor((t[starts] + 0.5 * (a + b) - dead_time) / dt).astype(int), 0, K - 1)
        xs = dynamics.rk4_step(xs, u[k].reshape(-1, 4), b - a, params, substeps=2)
    end = t[starts] + window
    i = np.clip(np.floor((end - t[0]) / dt + 1e-9).astype(int), 0, K - 1)
    w = ((end - t[i]) / dt)[:, None, None]
    x_rec = ((1.0 - w) * x[i] + w * x[i + 1]).reshape(-1, 9)
    return x_rec - xs


def position_prediction_error(t: np.ndarray, x: np.ndarray, u: np.ndarray, params: dynamics.QuadrotorParams,
                              dead_time: float, window: float) -> tuple[float, float]:
    """Worst error of the model's position predicted ``window`` [s] ahead over a record: (horizontal, vertical) [m].

    The same prediction as :func:`velocity_prediction_error` (recorded state, recorded inputs delayed by
    ``dead_time``), compared on the positions. With ``window = 2 h + dead_time`` it is how far the vehicle
    can be from the plan at the first stage the QP constrains (stage 2: stage 1 is fixed by the measured
    state), so it is the radius of the tube the obstacle and pair rows need (:func:`tube_margins`).
    """
    err = _window_error(t, x, u, params, dead_time, window)[:, :3]
    return float(np.linalg.norm(err[:, :2], axis=1).max()), float(np.abs(err[:, 2]).max())


def speed_margin(horizontal: float, vertical: float) -> float:
    """``nmpc.speed_margin`` [m/s] for a vehicle: :data:`APPROXIMATION_SPEED_MARGIN` plus the worst velocity
    prediction error (:func:`velocity_prediction_error`), horizontal + vertical.

    The QP bounds the *predicted* speed; the vehicle's speed differs from it by at most
    ``||v - v_hat|| <= ||v_xy - v_hat_xy|| + |v_z - v_hat_z|`` (the two can peak together in closed loop,
    when a tilt and a thrust step coincide), so the bound tightened by that much keeps the vehicle's speed
    under v_max as far as the record's excitation covers the closed loop's input steps.
    """
    return APPROXIMATION_SPEED_MARGIN + float(horizontal) + float(vertical)


def model_params(fit: Identification, base: dynamics.QuadrotorParams | None = None) -> dynamics.QuadrotorParams:
    """``base`` (default: Table I) with the identified tau, K and drag."""
    return replace(base or dynamics.QuadrotorParams(), tau_phi=fit.phi.tau, tau_theta=fit.theta.tau,
                               k_phi=fit.phi.gain, k_theta=fit.theta.gain, drag=fit.drag)


def tube_margins(position_error: tuple[float, float], obstacle_base: float = 0.03) -> tuple[float, float]:
    """``(nmpc.obstacle_margin, nmpc.pair_margin)`` [m] from the worst position misprediction.

    ``position_error = (horizontal, vertical)`` is :func:`position_prediction_error` over ``2 h + dead time``: a
    position the NMPC planned on its model at the first stage it constrains is within that distance of where the
    vehicle gets with the same inputs (as far as the record's excitation covers the closed loop). The later stages
    are re-planned from a fresh measurement every h and never flown, so they need no more (this is not a robust
    MPC guarantee over the open-loop horizon, and it is not claimed as one). A cylinder row is horizontal, so
    it needs the horizontal part on top of the model-plant margin ``obstacle_base`` (the tangent half-space and
    the samples between stages, needed on the toolkit's own plant too); a pair row involves two vehicles, each
    off its plan by up to the larger part, so the ellipsoid's semi-axes grow by twice that.
    """
    horizontal, vertical = (float(e) for e in position_error)
    return obstacle_base + horizontal, 2.0 * max(horizontal, vertical)


#: the input-rate weight the vehicle configs use where the attitude response rings, or where the vehicle's rotors
#: saturate on the largest attitude step the input box allows (docs/vehicle.md): without it the NMPC's commands
#: excite the resonant pair (3.7 Hz limit cycle on RotorPy's Crazyflie) or, bang-bang, clip the rotors (RotorPy's
#: Hummingbird, lost 10 m above the room)
RATE_WEIGHT = (20.0, 1000.0, 1000.0, 50.0)


def toml_fragment(fit: Identification, source: str, margin: tuple[float, float, float] | None = None, *,
                  plant: dict | None = None, tube: tuple[float, ...] | None = None,
                  resonant: tuple[ResonantFit, ResonantFit] | None = None,
                  saturation: tuple[float, float] | None = None) -> str:
    """A TOML fragment with the identified vehicle for a config's ``include`` (``[model]`` and ``[nmpc]``).

    ``margin = (speed_margin, horizontal, vertical)`` adds ``nmpc.speed_margin`` (:func:`speed_margin`);
    ``plant`` (the record's ``[plant]`` table) adds the vehicle itself; ``tube = (window, horizontal,
    vertical, obstacle_margin, pair_margin[, long_window, long_horizontal, long_vertical])`` adds the margins of
    :func:`tube_margins` (and, as a comment, the misprediction over the whole horizon); ``resonant`` (the phi and
    theta :class:`ResonantFit`) documents the higher-order fit; ``saturation = (angle, clipped)`` is the
    saturation probe (:func:`saturation_probe_inputs`: its amplitude [rad] and the fraction of its samples with a
    clipped rotor command). Where the attitude rings or the probe clipped a rotor, :data:`RATE_WEIGHT` is added.
    Every value is written beside the measurement it comes from.
    """
    dead = 0.5 * (fit.phi.dead_time + fit.theta.dead_time)
    lines = [
        f"# Identified by `repro identify` from {source}",
        f"# fit: phi R^2 = {fit.phi.r2:.4f} (RMS {fit.phi.rms:.2e} rad), theta R^2 = {fit.theta.r2:.4f} "
        f"(RMS {fit.theta.rms:.2e} rad), velocity-change R^2 = {fit.velocity_r2:.4f} (RMS {fit.velocity_rms:.2e} m/s)",
        f"# thrust lag tau_T = {fit.thrust_tau:.4f} s (the model's thrust acts at once; not in [model])",
    ]
    if resonant is not None:
        for name, r in zip(("phi", "theta"), resonant, strict=True):
            lines.append(f"# {name} as a lag and a resonant pair: dead time {r.dead_time:.4f} s, tau {r.tau:.4f} s, "
                         f"omega {r.omega:.2f} rad/s, zeta {r.zeta:.3f} ({r.frequency_hz:.2f} Hz), K {r.gain:.4f}, "
                         f"R^2 = {r.r2:.6f} (RMS {r.rms:.2e} rad)")
    if plant is not None:
        lines += ["", "[plant]"] + [f"{k} = {_toml_value(v)}" for k, v in plant.items() if not isinstance(v, dict)]
        lines += [line for k, v in plant.items() if isinstance(v, dict) and v
                  for line in ["", f"[plant.{k}]", *(f"{kk} = {_toml_value(vv)}" for kk, vv in v.items())]]
    lines += [
        "",
        "[model]",
        f"tau_phi = {fit.phi.tau:.6g}",
        f"tau_theta = {fit.theta.tau:.6g}",
        f"k_phi = {fit.phi.gain:.6g}",
        f"k_theta = {fit.theta.gain:.6g}",
        f"drag = [{fit.drag[0]:.6g}, {fit.drag[1]:.6g}, {fit.drag[2]:.6g}]",
        "",
        "[nmpc]",
        f"input_delay = {dead:.6g}  # s: dead time of the attitude response (phi {fit.phi.dead_time:.4f}, "
        f"theta {fit.theta.dead_time:.4f})",
    ]
    if margin is not None:
        lines.append(f"speed_margin = {margin[0]:.4g}  # m/s: {APPROXIMATION_SPEED_MARGIN} + velocity prediction "
                     f"error over h + dead time (horizontal {margin[1]:.4f} + vertical {margin[2]:.4f})")
    if tube is not None:
        window, horizontal, vertical, obstacle, pair, *long = tube
        lines.append(f"obstacle_margin = {obstacle:.4g}  # m: 0.03 (model-plant) + horizontal position misprediction "
                     f"over 2 h + dead time = {window:.4g} s ({horizontal:.4f}), the first constrained stage")
        if long:
            lines.append(f"# over N h + dead time = {long[0]:.4g} s the misprediction is {long[1]:.4f} m horizontal, "
                         f"{long[2]:.4f} m vertical: later stages are re-planned every h, never flown")
        # over the horizon-long window (0.073 m on the stock Crazyflie) the pair tube put the hardware scenario's start
        # line (0.5 m apart) inside the widened ellipsoid, and every take-off became an avoidance manoeuvre; over the
        # first constrained stage it is a few millimetres and applied (docs/vehicle.md#margins-a-tube)
        lines.append(f"pair_margin = {pair:.4g}  # m: 2 x max(horizontal {horizontal:.4f}, vertical {vertical:.4f}) "
                     "over the same window (two vehicles, each off its plan), on each semi-axis")
    why = []
    if resonant is not None and any(r.rings for r in resonant):
        f_hz = max(r.frequency_hz for r in resonant if r.rings)
        zeta = min(r.zeta for r in resonant if r.rings)
        why.append(f"the attitude response rings (zeta {zeta:.3f} at {f_hz:.2f} Hz, above)")
    if saturation is not None:
        angle, clipped = saturation
        lines.append(f"# saturation probe (+-{angle:g} rad on phi_ref, a {2 * angle:g} rad reversal): a rotor command "
                     f"clipped in {100 * clipped:.1f} % of its samples")
        if clipped > 0:
            why.append(f"a {2 * angle:g} rad attitude step clips the rotors ({100 * clipped:.1f} % of the probe)")
    if why:
        lines.append(f"du_diag = [{', '.join(f'{w:g}' for w in RATE_WEIGHT)}]  # {'; '.join(why)}: penalise the "
                     "command steps")
    return "\n".join(lines + [""])


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return f"{v:.6g}" if isinstance(v, float) else str(v)
