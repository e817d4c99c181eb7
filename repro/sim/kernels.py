"""The compiled kernels' first use, paid before any control loop: :func:`prepare`.

The controller's hot loops are numba kernels cached on disk (docs/numerics.md#compiled-kernels). A machine's
first process compiles them (15-30 s), every later process loads them (about 1 s). Left to the first
control step, either would land inside a run's timed steps and its wall time. :func:`prepare` runs a
short closed loop of both QP backends (per UAV and batched, with the plant) before the caller's loop, so
that every kernel is compiled or loaded there; :func:`cold` tells beforehand whether this will compile
(a kernel without an index in numba's cache), so that a CLI can say so, once, with a progress line.

No files are written here beyond numba's own cache; no prints (the caller's ``say`` does that).
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = ["KERNEL_MODULES", "dispatchers", "cold", "warm", "prepare"]

#: the modules holding the compiled kernels
KERNEL_MODULES = ("repro.core.dynamics_kernel", "repro.core.linearise_kernel", "repro.core.condense_kernel",
                  "repro.core.step_kernel", "repro.solvers.daqp_kernels", "repro.solvers.daqp_native")

_WARM = False


def dispatchers() -> list:
    """Every numba dispatcher (an ``@njit`` function) of :data:`KERNEL_MODULES`."""
    from numba.core.registry import CPUDispatcher

    out = []
    for name in KERNEL_MODULES:
        mod = importlib.import_module(name)
        out += [v for v in vars(mod).values() if isinstance(v, CPUDispatcher) and v.__module__ == name]
    return out


def cold() -> bool:
    """True when some kernel has no index in numba's on-disk cache (the next first use compiles it)."""
    for d in dispatchers():
        cache = getattr(d, "_cache", None)
        index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
        if index is None or not Path(index).is_file():
            return True
    return False


def warm() -> None:
    """Compile or load every kernel in this process (once per process): a few closed-loop steps of a small
    synthetic case for each QP backend, one UAV and a batch of three, and the plant's two integrators."""
    global _WARM
    if _WARM:
        return
    from repro.core import dynamics
    from repro.core.plant import ModelPlant
    from repro.core.rti import ControllerInput, RTIController
    from repro.core.scenario import NMPCConfig, SolverConfig
    from repro.solvers import make_backend

    params = dynamics.QuadrotorParams()
    nmpc = NMPCConfig()
    N = nmpc.horizon
    for backend in ("daqp", "osqp"):
        for B in (1, 3):
            solver = SolverConfig(backend=backend) if backend == "osqp" else SolverConfig(backend="daqp")
            ctrl = RTIController(batch=B, params=params, nmpc=nmpc, solver=solver, p_min=[-5.0, -5.0, 0.2],
                                 p_max=[20.0, 5.0, 3.0], v_max=2.0, n_obstacles=1, n_neighbours=1,
                                 backend_factory=make_backend)
            x = np.zeros((B, 9))
            x[:, 0] = np.arange(B) * 3.0
            x[:, 2] = 1.0
            for k in range(3):
                x_ref = np.zeros((B, N + 1, 9))
                x_ref[:, :, 0] = x[:, :1] + (k + np.arange(N + 1)) * nmpc.h
                x_ref[:, :, 2] = 1.0
                inp = ControllerInput(
                    x=x.copy(), x_ref=x_ref, u_ref=np.tile([params.g, 0.0, 0.0, 0.0], (B, 1)),
                    obstacles=np.tile([[2.0, 0.1, 0.5]], (B, 1, 1)), obstacle_used=np.ones((B, 1), bool),
                    others_p=x[:, None, :3] + [1.0, 0.5, 0.0], others_v=np.zeros((B, 1, 3)),
                    others_used=np.ones((B, 1), bool))
                ctrl.step(inp)
    for integrator in ("rk4", "euler"):
        plant = ModelPlant(params, nmpc.h, 2, integrator=integrator)
        plant.reset(np.zeros((2, 9)))
        plant.step(np.tile([params.g, 0.0, 0.0, 0.0], (2, 1)), 0.0)
    _WARM = True


def prepare(say: Callable[[str], None] | None = None) -> float:
    """:func:`warm`, saying once through ``say`` when this compiles (a cold cache); returns the seconds it took."""
    if _WARM:
        return 0.0
    compiling = cold()
    if compiling and say is not None:
        say("compiling the numba kernels (once per machine, 15-45 s; later runs load them in about 1 s) ...")
    t0 = time.perf_counter()
    warm()
    dt = time.perf_counter() - t0
    if compiling and say is not None:
        say(f"compiled the numba kernels in {dt:.1f} s (cached for later runs)")
    return dt
