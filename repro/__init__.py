"""mracon-repro: reproduce the MRACon-NMPC leaderless UAV formation paper.

The public API is the names in ``__all__``; everything else is reachable through its module
(``repro.core.dynamics.f``, ``repro.core.error_dynamics.build_xi``, ...). A first simulation::

    import repro
    s = repro.load_scenario("configs/hexagon_short.toml", overrides={"sim.duration": 2.0})
    result = repro.simulate(s)                 # OSQP by default
    print(repro.summarize(s, result)["min_dij"])

The names are imported lazily, on first use, so ``import repro`` loads no numpy, no solver and no
plotting; ``repro.sim.simulate`` then loads the numerical core, and OSQP only when it solves.

Array conventions (used everywhere, checked at the edges):

- states ``x[k, i, :]`` have shape ``(n_steps + 1, n_agents, 9)``: ``[p(3), v(3), phi, theta, psi]``;
- inputs ``u[k, i, :]`` have shape ``(n_steps, n_agents, 4)``: ``[T, phi_ref, theta_ref, psi_rate]``;
- UAV ids are 1-based in configs and edge lists, 0-based as array indices;
- an edge ``(src, dst)`` means "dst receives from src", giving ``a[dst-1, src-1] = 1``;
- everything is SI: metres, seconds, radians, mass-normalised thrust in m/s^2.

The package is layered by kind (README "Layout"): ``repro.core`` (numerics only: no file I/O, no
plotting, no QP solver), ``repro.solvers``, ``repro.sim`` (the closed loop), ``repro.io`` (configs and other
files), ``repro.replays``, ``repro.plotting``, ``repro.experiments``, ``repro.fly``, ``repro.benchmarks`` and
``repro.cli``. ``docs/model.md`` maps each equation of the paper to the function that implements it.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING

__version__ = "0.1.0"

#: public name -> (module, attribute); resolved on first access by :func:`__getattr__`
_EXPORTS: dict[str, tuple[str, str]] = {
    # scenarios
    "load_scenario": ("repro.io.config", "load_scenario"),
    "Scenario": ("repro.core.scenario", "Scenario"),
    # the closed loop
    "simulate": ("repro.sim.simulate", "simulate"),
    "SimResult": ("repro.sim.simulate", "SimResult"),
    "make_plant": ("repro.sim.simulate", "make_plant"),
    "Plant": ("repro.core.plant", "Plant"),
    "ModelPlant": ("repro.core.plant", "ModelPlant"),
    # results
    "summarize": ("repro.core.analysis", "summarize"),
    # vehicle identification (step test or saved run)
    "identify": ("repro.core.identification", "identify"),
    "Identification": ("repro.core.identification", "Identification"),
    # graphs and Theorem 3.1
    "Digraph": ("repro.core.topology", "Digraph"),
    "check_graph": ("repro.core.theory", "check"),
    "SpectralReport": ("repro.core.theory", "SpectralReport"),
    # motion-capture logs
    "read_vicon": ("repro.io.vicon", "read_vicon"),
    "ViconLog": ("repro.io.vicon", "ViconLog"),
    "replay": ("repro.replays.pipeline", "replay"),
    "ReplayResult": ("repro.replays.result", "ReplayResult"),
    # errors
    "ReproError": ("repro.errors", "ReproError"),
    "ConfigError": ("repro.errors", "ConfigError"),
}

__all__ = ["__version__", *_EXPORTS]

if TYPE_CHECKING:  # static type checkers and IDEs see the real objects
    from repro.core.analysis import summarize
    from repro.core.identification import Identification, identify
    from repro.core.plant import ModelPlant, Plant
    from repro.core.scenario import Scenario
    from repro.core.theory import SpectralReport
    from repro.core.theory import check as check_graph
    from repro.core.topology import Digraph
    from repro.errors import ConfigError, ReproError
    from repro.io.config import load_scenario
    from repro.io.vicon import ViconLog, read_vicon
    from repro.replays.pipeline import replay
    from repro.replays.result import ReplayResult
    from repro.sim.simulate import SimResult, make_plant, simulate


def __getattr__(name: str):
    """Import a public name's module on first access (PEP 562) and cache the object here."""
    try:
        module, attr = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'repro' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


class _Package(types.ModuleType):
    """The package module, keeping ``repro.sim.simulate`` and ``repro.replays.pipeline`` the public functions.

    Importing a submodule binds it as an attribute of its package, and two submodules share their
    name with a public function. Without this guard ``repro.sim.simulate`` would be the function or the
    module depending on import order. Code that needs such a module imports from it by name
    (``from repro.sim.simulate import Swarm``) or through ``importlib.import_module("repro.sim.simulate")``.
    """

    def __setattr__(self, name: str, value) -> None:
        if name in _EXPORTS and isinstance(value, types.ModuleType):
            return  # the submodule stays in sys.modules; the public name resolves lazily
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
