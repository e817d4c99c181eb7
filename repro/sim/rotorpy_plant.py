"""RotorPy's Crazyflie as the plant: a vehicle this toolkit did not write (``[plant] kind = "rotorpy"``).

Each UAV is a :class:`rotorpy.vehicles.multirotor.Multirotor` with RotorPy's Crazyflie parameters
(rigid body, first-order motors of 0.072 s, rotor drag and induced inflow when ``aero`` is on)
driven through its collective-thrust-plus-attitude abstraction ``cmd_ctatt`` and stepped at its
native ``dt`` (0.01 s: its attitude loop is evaluated once per step). One NMPC input
``u = [T, phi_ref, theta_ref, psi_dot_ref]`` becomes, for every native step of the control period,

- collective thrust ``mass * T`` [N];
- attitude ``quaternion(phi_ref, theta_ref, psi_cmd)`` with ``psi_cmd`` integrated from
  ``psi_dot_ref`` on board (it starts at the vehicle's yaw at reset).

The true state is read back through :func:`repro.core.attitude.model_state` (quaternion -> the model's
ZYX Euler angles, continuous yaw). Wind (:class:`repro.core.wind.Wind`) is RotorPy's own input: its
aerodynamics act on the air-relative velocity. The "1 - cos" gust of :class:`repro.core.faults.Gust`
is an acceleration that RotorPy has no input for; it is added to the velocity after each native
step (first-order splitting: ``v += a dt``, ``p += a dt^2 / 2``).

RotorPy is an optional dependency (``pip install -e '.[vehicle]'``); it is imported when a
plant is built. Its ``rotorpy.wind.dryden_winds`` imports torch, so the toolkit brings its own
turbulence (:mod:`repro.core.wind`) and never imports RotorPy's wind modules.

Numerical core: no files, no prints.
"""

from __future__ import annotations

import copy

import numpy as np

from repro.core import attitude
from repro.core.faults import Gust
from repro.core.plant import freeze_vehicle
from repro.core.wind import Wind
from repro.errors import ConfigError, ReproError

__all__ = ["RotorPyPlant", "crazyflie_params", "airframe_params", "AIRFRAMES"]

#: ``plant.airframe`` -> the module of rotorpy.vehicles whose ``quad_params`` it is
AIRFRAMES = {"crazyflie": "crazyflie_params", "crazyflie_brushless": "crazyfliebrushless_params",
             "hummingbird": "hummingbird_params", "px4_sih_quadx": "px4_sihsim_quadx_params"}
#: parameters that must be > 0 for the vehicle to exist (RotorPy divides by or takes roots of them)
_POSITIVE = ("mass", "Ixx", "Iyy", "Izz", "k_eta", "tau_m", "rotor_speed_max")

_MISSING = ("plant.kind = 'rotorpy' needs RotorPy, which is not installed: pip install -e '.[vehicle]' "
            "(or pip install rotorpy==3.0.0)")


def _rotorpy():
    try:
        from rotorpy.vehicles.crazyflie_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
    except ModuleNotFoundError as exc:
        if exc.name and exc.name.split(".")[0] == "rotorpy":
            raise ConfigError(_MISSING) from None
        raise
    return Multirotor, quad_params


def crazyflie_params() -> dict:
    """A copy of RotorPy's Crazyflie parameter dict (mass 0.03 kg, motor tau 0.072 s, kp_att 310, kd_att 57)."""
    return copy.deepcopy(_rotorpy()[1])


def airframe_params(airframe: str = "crazyflie", overrides: dict | None = None) -> dict:
    """A copy of one of RotorPy's parameter sets (:data:`AIRFRAMES`) with scalar ``overrides`` applied.

    Raises ConfigError (one line, naming ``plant.params.KEY``) for a name that is not one of the airframe's
    scalar parameters, and for a non-positive mass, inertia, thrust coefficient, motor time constant or top
    rotor speed. The values are data: nothing is executed.
    """
    import importlib

    _rotorpy()  # the one "not installed" message
    if airframe not in AIRFRAMES:
        raise ConfigError(f"plant.airframe: expected one of {sorted(AIRFRAMES)}, got {airframe!r}")
    params = copy.deepcopy(importlib.import_module(f"rotorpy.vehicles.{AIRFRAMES[airframe]}").quad_params)
    scalars = sorted(k for k, v in params.items() if isinstance(v, int | float) and not isinstance(v, bool))
    for key, value in (overrides or {}).items():
        if key not in scalars:
            raise ConfigError(f"plant.params.{key}: expected one of the {airframe} airframe's scalar parameters "
                              f"({', '.join(scalars)}), got {key!r}")
        params[key] = float(value)
    for key in _POSITIVE:
        if key in params and not float(params[key]) > 0.0:
            raise ConfigError(f"plant.params.{key}: expected > 0, got {params[key]!r}")
    if float(params.get("rotor_speed_min", 0.0)) >= float(params["rotor_speed_max"]):
        raise ConfigError(f"plant.params.rotor_speed_min: expected < rotor_speed_max = {params['rotor_speed_max']}, "
                          f"got {params['rotor_speed_min']}")
    return params


class RotorPyPlant:
    """n RotorPy Crazyflies behind the :class:`repro.core.plant.Plant` protocol.

    Parameters
    ----------
    h : float
        Control period [s]; a multiple of ``dt``.
    n_agents : int
    dt : float
        RotorPy's integration step [s] (native 0.01 s).
    aero : bool
        Rotor drag and induced inflow on.
    wind : Wind or None
    gust : Gust or None
    params : dict, optional
        RotorPy parameter dict (default: its Crazyflie; :func:`airframe_params` for the others).
    """

    def __init__(self, h: float, n_agents: int, *, dt: float = 0.01, aero: bool = True, wind: Wind | None = None,
                 gust: Gust | None = None, params: dict | None = None):
        multirotor, _ = _rotorpy()
        self.h, self.n_agents, self.dt = float(h), int(n_agents), float(dt)
        self.substeps = int(round(self.h / self.dt))
        if self.substeps < 1 or abs(self.substeps * self.dt - self.h) > 1e-9:
            raise ConfigError(f"plant.dt: expected a divisor of the control period {self.h} s, got {self.dt}")
        self.params = crazyflie_params() if params is None else params
        self.mass = float(self.params["mass"])
        self.hover_rotor_speed = float(np.sqrt(self.mass * 9.81 / (4.0 * self.params["k_eta"])))
        self.wind, self.gust = wind, gust
        self._vehicles = [multirotor(self.params, control_abstraction="cmd_ctatt", aero=aero)
                          for _ in range(self.n_agents)]
        self.k_eta = float(self.params["k_eta"])
        self.rotor_speed_range = (float(self.params["rotor_speed_min"]), float(self.params["rotor_speed_max"]))
        self._last = {}
        self._states: list[dict] = []
        self._x = np.zeros((self.n_agents, 9))
        self._psi_cmd = np.zeros(self.n_agents)
        self._frozen: dict[int, np.ndarray] = {}

    def reset(self, x0: np.ndarray) -> np.ndarray:
        x0 = np.array(x0, dtype=float, copy=True)
        q = attitude.quaternion_from_euler_zyx(x0[:, 6], x0[:, 7], x0[:, 8])
        self._states = [{"x": x0[i, :3].copy(), "v": x0[i, 3:6].copy(), "q": q[i].copy(), "w": np.zeros(3),
                         "wind": np.zeros(3), "rotor_speeds": np.full(4, self.hover_rotor_speed)}
                        for i in range(self.n_agents)]
        self._psi_cmd = x0[:, 8].copy()
        self._frozen.clear()
        self._x = x0
        return self._x.copy()

    def step(self, u: np.ndarray, t: float) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        dt = self.dt
        lo, hi = self.rotor_speed_range
        clipped, thrust = np.zeros(self.n_agents), np.zeros(self.n_agents)
        for j in range(self.substeps):
            tj = t + j * dt
            self._psi_cmd = self._psi_cmd + u[:, 3] * dt
            q_cmd = attitude.quaternion_from_euler_zyx(u[:, 1], u[:, 2], self._psi_cmd)
            air = np.zeros(3) if self.wind is None else self.wind.velocity_at(tj)
            kick = None if self.gust is None or not self.gust.active(tj, tj + dt) else self.gust.accel_at(tj + dt / 2)
            for i, (vehicle, state) in enumerate(zip(self._vehicles, self._states, strict=True)):
                if i in self._frozen:
                    continue
                state["wind"] = air
                control = {"cmd_thrust": self.mass * u[i, 0], "cmd_q": q_cmd[i]}
                # RotorPy's own allocation (the same call its step makes): the rotor speeds its attitude
                # loop asks for before they are clipped to [rotor_speed_min, rotor_speed_max]
                asked = vehicle.get_cmd_motor_speeds(state, control)
                clipped[i] += bool(np.any(asked > hi) or np.any(asked < lo))
                state = vehicle.step(state, control, dt)
                thrust[i] += self.k_eta * float(np.sum(state["rotor_speeds"] ** 2)) / self.mass
                if kick is not None:
                    state["v"] = state["v"] + kick * dt
                    state["x"] = state["x"] + 0.5 * kick * dt * dt
                self._states[i] = state
        x = np.empty((self.n_agents, 9))
        for i, state in enumerate(self._states):
            x[i] = self._frozen[i] if i in self._frozen else attitude.model_state(
                state["x"], state["v"], state["q"], self._x[i, 8])
        if not np.all(np.isfinite(x)):
            bad = int(np.argmax(~np.all(np.isfinite(x), axis=1)))
            raise ReproError(f"RotorPy plant: UAV {bad + 1} left the finite state space at t = {t:.2f} s")
        self._x = x
        self._last = {
            "rotor_speed": np.array([st["rotor_speeds"] for st in self._states]),
            "rotor_clipped": clipped / self.substeps,
            "thrust_delivered": thrust / self.substeps,
        }
        return x.copy()

    def telemetry(self) -> dict[str, np.ndarray]:
        """What the vehicle knew over the last :meth:`step` and the model does not (arrays, leading axis n):

        ``rotor_speed`` (n, 4) rotor speeds at the end of the period [rad/s]; ``rotor_clipped`` (n,) the
        fraction of native steps in which RotorPy's attitude loop asked for a rotor speed outside
        ``[rotor_speed_min, rotor_speed_max]`` (so the moment or the collective thrust it asked for was
        not delivered); ``thrust_delivered`` (n,) the rotors' thrust ``k_eta sum(omega^2) / mass``
        averaged over the native steps [m/s^2], to set against the commanded ``T``.
        """
        return {k: v.copy() for k, v in self._last.items()}

    freeze = freeze_vehicle

    def close(self) -> None:
        pass
