"""Wind on the vehicles: a constant mean wind plus Dryden-type turbulence (``faults.wind_*``, off by default).

The wind is a uniform field ``w(t)`` (3,) [m/s] in the world frame: every UAV feels the same air
(a room or a small swarm is short compared with the turbulence length scale). Each world axis
carries independent first-order Dryden-type turbulence, the Gauss-Markov process

    dg/dt = -g / T_c + sigma sqrt(2 / T_c) xi(t),        T_c = L / V,

whose stationary standard deviation is ``sigma`` and whose autocorrelation is
``sigma^2 exp(-|tau| / T_c)`` (the Dryden longitudinal spectrum). It is sampled exactly on a fixed
grid of step ``dt``, ``g[k+1] = a g[k] + sigma sqrt(1 - a^2) n[k]``, ``a = exp(-dt / T_c)``, starting
in its stationary distribution, and interpolated linearly between samples. The whole realisation is
drawn once from its own seeded stream, so the wind does not depend on the plant, the controller or
the step the plant integrates with.

How a plant feels it: RotorPy's aerodynamics act on the air-relative velocity ``v - w``; the
toolkit's model gets the same through its drag, ``-D_a (v - w)``, i.e. an added acceleration
``D_a w(t)`` (:meth:`Wind.drag_accel`).

Numerical core: numpy only, no files, no prints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from repro.errors import ConfigError

__all__ = ["WIND_STREAM", "WIND_GRID_S", "Wind"]

WIND_STREAM = 0x5749
"""Tag of the wind's random stream, ``default_rng([seed, WIND_STREAM])``: separate from the noise and
drop streams, so switching wind on leaves their realisations unchanged."""

WIND_GRID_S = 0.01
"""Sample step of the turbulence [s]: 100 Hz, far above the vehicles' attitude bandwidth (~ 1 / 0.12 s)."""


@dataclass(frozen=True)
class Wind:
    """One realisation of the wind over [0, duration]: ``mean`` (3,) [m/s] plus turbulence samples
    ``gusts`` (K+1, 3) [m/s] at times ``k dt``."""

    mean: np.ndarray
    gusts: np.ndarray
    dt: float

    @classmethod
    def sample(cls, mean, std, corr_time: float, duration: float, seed, dt: float = WIND_GRID_S) -> Wind:
        """Draw the turbulence of standard deviation ``std`` (3,) [m/s] and correlation time ``corr_time`` [s]
        over ``duration`` [s] from ``numpy.random.default_rng(seed)``."""
        mean = np.asarray(mean, dtype=float).reshape(3)
        std = np.asarray(std, dtype=float).reshape(3)
        if not (corr_time > 0 and math.isfinite(corr_time)):
            raise ConfigError(f"faults.wind_gust_time: expected a correlation time > 0 [s], got {corr_time!r}")
        k = int(math.ceil(duration / dt)) + 2
        rng = np.random.default_rng(seed)
        a = math.exp(-dt / corr_time)
        noise = rng.standard_normal((k, 3))
        g = np.empty((k, 3))
        g[0] = std * noise[0]  # stationary start: no spin-up transient
        b = std * math.sqrt(1.0 - a * a)
        for j in range(1, k):  # a short first-order recursion; k ~ 100 per simulated second
            g[j] = a * g[j - 1] + b * noise[j]
        return cls(mean=mean, gusts=g, dt=float(dt))

    @classmethod
    def from_scenario(cls, s) -> Wind | None:
        """The wind of scenario ``s`` (None when mean and turbulence are both zero)."""
        f = s.faults
        mean, std = getattr(f, "wind_velocity", (0.0,) * 3), getattr(f, "wind_gust_std", (0.0,) * 3)
        if not any(mean) and not any(std):
            return None
        return cls.sample(mean, std, float(getattr(f, "wind_gust_time", 1.0)), s.sim.duration + s.nmpc.h,
                          [s.scenario.seed, WIND_STREAM])

    def velocity_at(self, t) -> np.ndarray:
        """Wind velocity (..., 3) [m/s] at times ``t`` (...) [s] (held at the last sample beyond the end)."""
        t = np.asarray(t, dtype=float)
        x = np.clip(t / self.dt, 0.0, self.gusts.shape[0] - 1.0)
        j = np.minimum(np.floor(x).astype(int), self.gusts.shape[0] - 2)
        w = (x - j)[..., None]
        return self.mean + (1.0 - w) * self.gusts[j] + w * self.gusts[j + 1]

    def drag_accel(self, drag, t) -> np.ndarray:
        """The acceleration ``D_a w(t)`` (..., 3) [m/s^2] that linear drag ``drag`` (3,) [1/s] adds when it acts
        on the air-relative velocity ``v - w`` instead of ``v``."""
        return np.asarray(drag, dtype=float) * self.velocity_at(t)
