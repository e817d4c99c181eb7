"""mracon-repro: reproduce the MRACon-NMPC leaderless UAV formation paper.

The public API is the names in ``__all__``; everything else is reachable through its module
(``repro.dynamics.f``, ``repro.theory.build_xi``, ...). A first simulation::

    import repro
    s = repro.load_scenario("configs/hexagon_short.toml", overrides={"sim.duration": 2.0})
    result = repro.simulate(s)                 # OSQP by default
    print(repro.summarize(s, result)["min_dij"])

The names are imported lazily, on first use, so ``import repro`` loads no numpy, no solver and no
plotting; ``repro.simulate`` then loads the numerical core, and OSQP only when it solves.

Array conventions (used everywhere, checked at the edges):

- states ``x[k, i, :]`` have shape ``(n_steps + 1, n_agents, 9)``: ``[p(3), v(3), phi, theta, psi]``;
- inputs ``u[k, i, :]`` have shape ``(n_steps, n_agents, 4)``: ``[T, phi_ref, theta_ref, psi_rate]``;
- UAV ids are 1-based in configs and edge lists, 0-based as array indices;
- an edge ``(src, dst)`` means "dst receives from src", giving ``a[dst-1, src-1] = 1``;
- everything is SI: metres, seconds, radians, mass-normalised thrust in m/s^2.

The numerical core (dynamics, flatness, ellipsoid, topology, reference, theory, qp, rti, agent,
faults, plant, simulate, metrics, analysis) does no file I/O and never imports matplotlib, pandas or
a QP solver at import time; the edges do: config (TOML), results and atomic (run directories), vicon
and replay (motion-capture logs), sweep, plotting, solvers (the only modules that import osqp,
daqp or clarabel), claims, bench, and cli with commands/. ``docs/model.md`` maps each equation of the paper
to the function that implements it.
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
    "load_scenario": ("repro.config", "load_scenario"),
    "Scenario": ("repro.config", "Scenario"),
    # the closed loop
    "simulate": ("repro.simulate", "simulate"),
    "SimResult": ("repro.simulate", "SimResult"),
    "make_plant": ("repro.simulate", "make_plant"),
    "Plant": ("repro.plant", "Plant"),
    "ModelPlant": ("repro.plant", "ModelPlant"),
    # results
    "summarize": ("repro.analysis", "summarize"),
    # vehicle identification (step test or saved run)
    "identify": ("repro.identification", "identify"),
    "Identification": ("repro.identification", "Identification"),
    # graphs and Theorem 3.1
    "Digraph": ("repro.topology", "Digraph"),
    "check_graph": ("repro.theory", "check"),
    "SpectralReport": ("repro.theory", "SpectralReport"),
    # motion-capture logs
    "read_vicon": ("repro.vicon", "read_vicon"),
    "ViconLog": ("repro.vicon", "ViconLog"),
    "replay": ("repro.replay", "replay"),
    "ReplayResult": ("repro.replay", "ReplayResult"),
    # errors
    "ReproError": ("repro.errors", "ReproError"),
    "ConfigError": ("repro.errors", "ConfigError"),
}

__all__ = ["__version__", *_EXPORTS]

if TYPE_CHECKING:  # static type checkers and IDEs see the real objects
    from repro.analysis import summarize
    from repro.config import Scenario, load_scenario
    from repro.errors import ConfigError, ReproError
    from repro.identification import Identification, identify
    from repro.plant import ModelPlant, Plant
    from repro.replay import ReplayResult, replay
    from repro.simulate import SimResult, make_plant, simulate
    from repro.theory import SpectralReport
    from repro.theory import check as check_graph
    from repro.topology import Digraph
    from repro.vicon import ViconLog, read_vicon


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
    """The package module, keeping ``repro.simulate`` and ``repro.replay`` the public functions.

    Importing a submodule binds it as an attribute of its package, and two submodules share their
    name with a public function. Without this guard ``repro.simulate`` would be the function or the
    module depending on import order. Code that needs such a module imports from it by name
    (``from repro.simulate import Swarm``) or through ``importlib.import_module("repro.simulate")``.
    """

    def __setattr__(self, name: str, value) -> None:
        if name in _EXPORTS and isinstance(value, types.ModuleType):
            return  # the submodule stays in sys.modules; the public name resolves lazily
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
