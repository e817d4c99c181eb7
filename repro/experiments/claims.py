"""The paper's checkable claims (docs/claims.md): the registry, the context evaluators read, and evaluation.

Claims are data in ``paper_check/claims.toml`` (id, where, statement, tolerance, needs). An
evaluator is a function ``(ctx: ClaimContext) -> ClaimResult`` registered with ``@claim("C<k>")``;
claims without an evaluator are still reported, as "not evaluated yet (needs ...)". The evaluators
live in the modules of :data:`EXTENSION_MODULES`, which :func:`evaluate` imports first:

- :mod:`repro.experiments.claims_theory`: C1-C5, C17, C18 (graphs, spectra, the reference model);
- :mod:`repro.experiments.claims_sim`: C6-C16 from saved runs;
- :mod:`repro.experiments.claims_replay`: C19 from the replayed log.

The errata are :mod:`repro.experiments.errata`; the Markdown report is :mod:`repro.experiments.claims_report`.
Topologies, offsets, gains and initial positions come from the scenario configs (hexagon; letters M, A, S)
through :mod:`repro.io.config`.

Pure: reads claims.toml and configs, writes nothing, prints nothing.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from repro.core.topology import Digraph
from repro.errors import ConfigError
from repro.io.claims_config import ClaimSpec, load_claims

__all__ = [
    "ClaimSpec",
    "ClaimResult",
    "FormationCase",
    "ClaimContext",
    "EXTENSION_MODULES",
    "claim",
    "registered_claims",
    "load_claims",
    "evaluate",
    "PAPER_FORMATIONS",
    "SETTLE_TIME_S",
]

EXTENSION_MODULES: tuple[str, ...] = ("repro.experiments.claims_theory", "repro.experiments.claims_sim",
                                       "repro.experiments.claims_replay")
"""Modules that register further evaluators with :func:`claim`; imported by :func:`evaluate`."""

#: (scenario name, phase name) of each formation the claims use (docs/scenarios.md#topologies)
CASE_SOURCES = {
    "hexagon": ("hexagon", "hexagon"),
    "M": ("letters", "M"),
    "A": ("letters", "A"),
    "S": ("letters", "S"),
}
PAPER_FORMATIONS = ("hexagon", "M", "A", "S")

SETTLE_TIME_S = 60.0
"""Ideal-reference horizon of C4, C5, C17 and E5 (docs/claims.md: 60 s)."""


# --------------------------------------------------------------------------------------------------
# Data


@dataclass(frozen=True)
class ClaimResult:
    """What the paper says, what the code gives, and whether the paper's claim holds.

    ``holds`` is None when the claim was not evaluated. For claims where the paper is wrong
    (C17, erratum E5) ``holds`` is False and ``details`` carry the code's demonstration.
    """

    id: str
    where: str
    statement: str
    paper_says: str
    code_gives: str
    holds: bool | None
    details: Mapping[str, object] = field(default_factory=dict)


@dataclass(frozen=True)
class FormationCase:
    """A formation to check: graph, offsets and gains, plus initial state for the reference model."""

    name: str
    graph: Digraph
    offsets: np.ndarray
    """(n, 3) offsets delta_i [m]."""
    gamma: float
    h: float
    p0: np.ndarray
    """(n, 3) initial positions [m] (z[0] = p0, A2)."""
    v_star: np.ndarray
    """(3,) group velocity [m/s]."""
    source: str = ""


@dataclass(frozen=True)
class ClaimContext:
    """Where evaluators find their inputs.

    Parameters
    ----------
    config_root : path
        Directory holding ``scenarios/*.toml``.
    claims_path : path
        The claims table.
    results_root : path
        Saved runs (for later evaluators).
    seed : int
        Seed of the random graphs of C3 and C18 (each claim derives its own stream).
    cases : mapping of name -> FormationCase, optional
        Formations to use instead of reading the configs (tests).
    runs : mapping of name -> (Scenario, SimResult, RunMetrics, meta), optional
        Saved runs already read, with their metrics (the figure pipeline reads every run for its figures): the
        claims use them instead of reading ``results_root/<name>`` and computing the metrics again (measured:
        0.7 s of the report's 9 s for the six runs of ``make figures``).
    """

    config_root: Path | str = "configs"
    claims_path: Path | str = "paper_check/claims.toml"
    results_root: Path | str = "results"
    seed: int = 20240
    cases: Mapping[str, FormationCase] | None = None
    runs: Mapping[str, tuple] | None = None
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self):
        for name, (s, res, metrics, _meta) in (self.runs or {}).items():
            self._cache[("run", name)] = (s, res, metrics)  # the key and value the run loader caches a run under

    def rng(self, stream: int) -> np.random.Generator:
        """An independent generator for one claim (``stream`` = claim number)."""
        return np.random.default_rng([self.seed, stream])

    def specs(self) -> list[ClaimSpec]:
        if "specs" not in self._cache:
            self._cache["specs"] = load_claims(self.claims_path)
        return self._cache["specs"]

    def spec(self, claim_id: str) -> ClaimSpec:
        for s in self.specs():
            if s.id == claim_id:
                return s
        raise ConfigError(f"{self.claims_path}: no claim with id {claim_id!r}")

    def case(self, name: str) -> FormationCase:
        """The formation ``name`` (hexagon, M, A, S) from the scenario configs (docs/scenarios.md#topologies)."""
        if self.cases is not None:
            if name not in self.cases:
                raise ConfigError(f"claims: formation {name!r} not given; have {sorted(self.cases)}")
            return self.cases[name]
        key = ("case", name)
        if key not in self._cache:
            self._cache[key] = _case_from_configs(Path(self.config_root), name)
        return self._cache[key]


def _case_from_configs(root: Path, name: str) -> FormationCase:
    from repro.io.config import load_scenario, scenario_paths

    if name not in CASE_SOURCES:
        raise ConfigError(f"claims: unknown formation {name!r}; known: {sorted(CASE_SOURCES)}")
    want_scenario, want_phase = CASE_SOURCES[name]
    found = []
    for path in scenario_paths(root):
        sc = load_scenario(path)
        for ph in sc.phases:
            found.append(f"{sc.name}/{ph.name}")
            if sc.name == want_scenario and ph.name == want_phase:
                info = sc.scenario
                return FormationCase(
                    name=name,
                    graph=Digraph.from_edges(sc.n_agents, ph.edges),
                    offsets=np.asarray(ph.offsets, dtype=float),
                    gamma=sc.law.gamma,
                    h=sc.nmpc.h,
                    p0=np.asarray(info.initial_positions, dtype=float),
                    v_star=np.asarray(info.v_star, dtype=float),
                    source=f"{path} [phase {ph.name}]",
                )
    raise ConfigError(
        f"claims: formation {name!r} needs phase {want_phase!r} of scenario {want_scenario!r} in "
        f"{root / 'scenarios'}/*.toml; found {found or 'no scenario files'}"
    )


# --------------------------------------------------------------------------------------------------
# Registry


_REGISTRY: dict[str, Callable[[ClaimContext], ClaimResult]] = {}


def claim(claim_id: str):
    """Register an evaluator ``(ctx) -> ClaimResult`` for ``claim_id`` (one per id)."""

    def deco(fn):
        old = _REGISTRY.get(claim_id)
        if old is not None and (old.__module__, old.__qualname__) != (fn.__module__, fn.__qualname__):
            raise ValueError(
                f"claim {claim_id} already has an evaluator: {old.__module__}.{old.__qualname__}"
            )
        _REGISTRY[claim_id] = fn
        return fn

    return deco


def registered_claims() -> list[str]:
    """Ids that have an evaluator."""
    return sorted(_REGISTRY, key=_id_key)


def _id_key(claim_id: str):
    return (claim_id[:1], int(claim_id[1:]) if claim_id[1:].isdigit() else math.inf, claim_id)


def evaluate(ids: Iterable[str] | None = None, ctx: ClaimContext | None = None) -> list[ClaimResult]:
    """Evaluate claims (all of ``claims.toml`` by default), in table order.

    Claims without a registered evaluator give ``holds=None`` and "not evaluated yet (needs ...)".

    Raises
    ------
    ConfigError
        On an id not in the claims table, or missing configs an evaluator needs.
    """
    ctx = ClaimContext() if ctx is None else ctx
    for module in EXTENSION_MODULES:
        importlib.import_module(module)
    specs = ctx.specs()
    if ids is not None:
        ids = list(ids)
        known = {s.id for s in specs}
        if unknown := [i for i in ids if i not in known]:
            raise ConfigError(f"claims: unknown ids {unknown}; known: {sorted(known, key=_id_key)}")
        specs = [s for s in specs if s.id in ids]
    results = []
    for spec in specs:
        fn = _REGISTRY.get(spec.id)
        if fn is None:
            results.append(ClaimResult(spec.id, spec.where, spec.statement, spec.statement,
                                       f"not evaluated yet (needs {spec.needs or 'an evaluator'})", None))
        else:
            results.append(fn(ctx))
    return results


def _result(
    ctx: ClaimContext, claim_id: str, paper_says: str, code_gives: str, holds: bool, **details
) -> ClaimResult:
    spec = ctx.spec(claim_id)
    return ClaimResult(spec.id, spec.where, spec.statement, paper_says, code_gives, bool(holds), details)


def _tol(ctx: ClaimContext, claim_id: str) -> float:
    tol = ctx.spec(claim_id).tolerance
    if not isinstance(tol, float):
        raise ConfigError(f"{ctx.claims_path}: claim {claim_id}.tolerance: expected a number, got {tol!r}")
    return tol
