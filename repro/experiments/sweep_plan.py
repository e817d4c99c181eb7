"""A sweep's plan: its parameter sets resolved to validated scenarios, one :class:`RunSpec` per distinct run, and
the layout of the sweep directory the runs go to.

Every run is resolved to a validated :class:`~repro.core.scenario.Scenario` *before* anything runs; its key is
:meth:`Scenario.digest`, so parameter sets that give the same scenario are one run.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass

import numpy as np

from repro.core import preflight
from repro.core.scenario import Scenario
from repro.errors import ConfigError, ReproError
from repro.experiments import generators
from repro.io.config import apply_overrides, load_scenario, scenario_from_dict
from repro.io.sweep_config import SweepSpec

__all__ = ["GENERATOR_STREAM", "RUNS_DIR", "RUNNING_DIR", "MANIFEST", "SUMMARY", "FIGURES_DIR", "RunSpec",
           "resolve", "expand"]

GENERATOR_STREAM = 0x6E4E
"""Tag of the generators' random stream, ``default_rng([run_seed, GENERATOR_STREAM])``: independent of the
simulation's ``default_rng(run_seed)`` noise stream."""

RUNS_DIR = "runs"
RUNNING_DIR = ".running"
MANIFEST = "sweep.json"
SUMMARY = "summary.csv"
FIGURES_DIR = "figures"


@dataclass(frozen=True)
class RunSpec:
    """One resolved run of a sweep: its parameters, its validated scenario and its key (the digest)."""

    index: int
    params: dict
    scenario: Scenario
    key: str


def _param_sets(spec: SweepSpec) -> list[dict]:
    names = [a.name for a in spec.axes]
    if spec.mode in ("grid", "oat"):
        # grid: every combination; oat: the baseline (every axis at its first value), then each axis alone at
        # each of its other values. `samples` repeats each one with run seeds seed, seed + 1, ...
        if spec.mode == "grid":
            values = itertools.product(*(a.grid() for a in spec.axes))
            combos = [dict(zip(names, v, strict=True)) for v in values]
        else:
            base = spec.baseline()
            combos = [base] + [dict(base, **{a.name: v}) for a in spec.axes for v in a.grid()[1:]]
        return [dict(c, seed=c.get("seed", spec.seed) + r) for r in range(spec.samples) for c in combos]
    rng = np.random.default_rng(spec.seed)
    out = []
    for _ in range(spec.samples):
        p = {a.name: a.sample(rng) for a in spec.axes}
        if "seed" not in p:
            p["seed"] = int(rng.integers(0, 2**31 - 1))
        out.append(p)
    return out


def resolve(spec: SweepSpec, params: dict, index: int) -> Scenario:
    """The validated scenario of one parameter set (overrides, then the generators, then the run seed)."""
    overrides = dict(spec.fixed)
    gen = json.loads(json.dumps(spec.generate))
    n = gen.pop("n", None)
    for name, value in params.items():
        if name == "seed":
            continue
        if name in ("n", "scenario.n_agents"):
            n = value
        elif name.startswith("generate."):
            gen = apply_overrides(gen, {name.removeprefix("generate."): value})
        else:
            overrides[name] = value
    seed = params["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"{spec.path}: run {index}: seed expected an integer >= 0, got {seed!r}")
    where = f"{spec.path}: run {index} ({', '.join(f'{k}={v}' for k, v in params.items())})"
    try:
        base = load_scenario(spec.base, overrides)
        if gen or n is not None:
            rng = np.random.default_rng([seed, GENERATOR_STREAM])
            data = generators.random_scenario(base, rng, n=n, **gen)
        else:
            data = base.to_dict()
        data["scenario"]["seed"] = seed
        return scenario_from_dict(data, source=f"{spec.path}#{index}")
    except ReproError as exc:
        raise type(exc)(f"{where}: {exc}") from None


def expand(spec: SweepSpec) -> tuple[list[RunSpec], int]:
    """Every run of the sweep, resolved and validated; returns ``(runs, n_duplicates)``.

    Parameter sets that resolve to the same scenario (same digest) are one run: the first is kept.
    """
    runs: list[RunSpec] = []
    seen: set[str] = set()
    dup = 0
    for k, params in enumerate(_param_sets(spec)):
        s = resolve(spec, params, k)
        if not spec.allow_divergent and (why := preflight.divergence_problem(s)):
            raise ConfigError(f"{spec.path}: run {k}: {why}; refused before any run (allow_divergent = true in "
                              f"the sweep file flies it)")
        key = s.digest()
        if key in seen:
            dup += 1
            continue
        seen.add(key)
        runs.append(RunSpec(index=len(runs), params=params, scenario=s, key=key))
    return runs, dup
