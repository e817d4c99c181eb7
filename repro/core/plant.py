"""The vehicle in the closed loop: the :class:`Plant` protocol and the toolkit's own model behind it.

A plant is whatever turns the NMPC's inputs into motion: the toolkit's RK4/Euler model
(:class:`ModelPlant`), a third-party simulator, or real vehicles. The closed loop
(:func:`repro.sim.simulate.simulate`) talks to it only through this protocol:

- ``reset(x0)`` places the n vehicles at the model states ``x0`` (n, 9) and returns the true state;
- ``step(u, t)`` holds the inputs ``u`` (n, 4) = [T m/s^2, phi_ref rad, theta_ref rad, psi_dot_ref rad/s]
  over [t, t + h) and returns the true state at t + h, (n, 9) = [p m, v m/s, phi, theta, psi rad] in the
  model's convention (world z up, ZYX Euler angles of eq. (1));
- ``freeze(i, x)`` pins vehicle i at state ``x`` from now on (the dropout fault: a failed UAV that
  sits still and is an obstacle to the others);
- ``close()`` releases whatever the plant holds (a simulator process, a radio link).

The state a plant returns is the *true* state; measurement noise, delay and drops are applied by
the loop on top of it, so every fault works with every plant. A plant whose own state is not
[p, v, Euler] converts it in one explicit function: for a quaternion attitude,
:func:`repro.core.attitude.model_state` (quaternion -> the model's ZYX angles, continuous yaw).

Plants shipped: :class:`ModelPlant` (``[plant] kind = "model"``) and
:class:`repro.sim.rotorpy_plant.RotorPyPlant` (``kind = "rotorpy"``); :func:`repro.sim.simulate.make_plant`
builds the configured one. Your own simulator (or a real vehicle) goes behind the same loop as a
class with these five members, passed as ``simulate(s, backend, plant=MyPlant(...))``::

    class MyPlant:
        def __init__(self, h, n):
            self.h, self.n_agents = h, n            # control period [s], number of vehicles
        def reset(self, x0):                        # (n, 9) model states -> place vehicles, return true state
            ...
        def step(self, u, t):                       # (n, 4) [T m/s^2, phi_ref, theta_ref, psi_dot_ref]
            ...                                     #   held over [t, t + h); return (n, 9) at t + h
        def freeze(self, i, x):                     # dropout fault: vehicle i (0-based) sits still at x
            ...
        def close(self):                            # release the simulator / radio (idempotent)
            ...

Wind (:class:`repro.core.wind.Wind`) and the gust (:class:`repro.core.faults.Gust`) are plant-side: pass them
to the plant you build (``make_plant`` does). Identify the NMPC's model for a new plant with
``repro steptest`` and ``repro identify`` (:mod:`repro.core.identification`).

Numerical core: numpy only, no files, no prints.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from repro.core import dynamics, faults
from repro.core.dynamics import QuadrotorParams
from repro.core.wind import Wind

__all__ = ["Plant", "ModelPlant"]


@runtime_checkable
class Plant(Protocol):
    """n vehicles stepped at the control period ``h`` [s]; states (n, 9) and inputs (n, 4) as above."""

    n_agents: int
    h: float

    def reset(self, x0: np.ndarray) -> np.ndarray:
        """Place the vehicles at model states ``x0`` (n, 9); return the true state (n, 9)."""
        ...

    def step(self, u: np.ndarray, t: float) -> np.ndarray:
        """Hold inputs ``u`` (n, 4) over [t, t + h); return the true state (n, 9) at t + h."""
        ...

    def freeze(self, i: int, x: np.ndarray) -> None:
        """Pin vehicle ``i`` (0-based) at state ``x`` (9,) for the rest of the run."""
        ...

    def close(self) -> None:
        """Release resources (idempotent)."""
        ...


def freeze_vehicle(plant, i: int, x: np.ndarray) -> None:
    """:meth:`Plant.freeze` for a plant that keeps its true state in ``plant._x`` (n, 9) and the pinned
    vehicles in ``plant._frozen`` (index -> (9,) state), which its ``step`` writes back after each step."""
    xi = np.array(x, dtype=float, copy=True)
    xi[3:6] = 0.0  # a static obstacle: at rest where it failed
    plant._frozen[int(i)] = xi
    plant._x[int(i)] = xi


class ModelPlant:
    """The toolkit's own model as the plant: eq. (1) integrated by RK4 with zero-order-hold input
    (``integrator = "rk4"``, ``substeps`` sub-steps per control period) or by one forward-Euler step
    (``"euler"``, the NMPC's own eq. (2)), with an optional additive gust acceleration
    (:class:`repro.core.faults.Gust`) on every vehicle.

    Parameters
    ----------
    params : QuadrotorParams
        The plant's parameters (with any configured model mismatch already applied).
    h : float
        Control period [s].
    n_agents : int
    integrator : {"rk4", "euler"}
    substeps : int
    gust : Gust or None
    wind : Wind or None
        Wind (:class:`repro.core.wind.Wind`): the drag acts on the air-relative velocity, ``-D_a (v - w(t))``.
    """

    def __init__(self, params: QuadrotorParams, h: float, n_agents: int, *, integrator: str = "rk4",
                 substeps: int = 5, gust: faults.Gust | None = None, wind: Wind | None = None):
        self.params = params
        self.h = float(h)
        self.n_agents = int(n_agents)
        self.integrator = integrator
        self.substeps = int(substeps)
        self.gust = gust
        self.wind = wind
        self._air = None if wind is None else _AirAccel(gust, wind, params.drag_array)
        self._x = np.zeros((self.n_agents, 9))
        self._frozen: dict[int, np.ndarray] = {}

    def reset(self, x0: np.ndarray) -> np.ndarray:
        self._x = np.array(x0, dtype=float, copy=True)
        self._frozen.clear()
        return self._x.copy()

    def step(self, u: np.ndarray, t: float) -> np.ndarray:
        x, h = self._x, self.h
        if self._air is not None:
            x = faults.disturbed_step(x, u, h, self.params, t, self._air, self.integrator, self.substeps)
        elif self.gust is not None and self.gust.active(t, t + h):
            x = faults.disturbed_step(x, u, h, self.params, t, self.gust, self.integrator, self.substeps)
        elif self.integrator == "euler":
            x = dynamics.euler_step(x, u, h, self.params)
        else:
            x = dynamics.rk4_step(x, u, h, self.params, self.substeps)
        for i, xi in self._frozen.items():
            x[i] = xi
        self._x = x
        return x.copy()

    freeze = freeze_vehicle

    def close(self) -> None:
        pass


class _AirAccel:
    """The extra acceleration on the model's (1b): the gust plus the wind felt through the drag, ``D_a w(t)``."""

    def __init__(self, gust: faults.Gust | None, wind: Wind, drag: np.ndarray):
        self.gust, self.wind, self.drag = gust, wind, drag

    def accel_at(self, t) -> np.ndarray:
        a = self.wind.drag_accel(self.drag, t)
        return a if self.gust is None else a + self.gust.accel_at(t)
