"""Sweep files (``configs/sweeps/*.toml``): a base scenario, fixed overrides and the swept axes.

Layout and semantics are documented in :mod:`repro.experiments.sweep`, which expands a parsed
:class:`SweepSpec` into runs and executes them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from repro.core.fields import setting
from repro.errors import ConfigError
from repro.io import schema
from repro.io.tomlfile import read_toml

MODES = ("grid", "random", "oat")
"""Sweep modes: every combination, random samples, or one axis at a time around the baseline."""


@dataclass(frozen=True)
class AxisRange:
    """An axis written as a table: a range ``{ low, high, log, num }`` or ``{ choices = [...] }``."""

    low: int | float | None = setting(None, doc="lower end of the range (integers: an integer range)")
    high: int | float | None = setting(None, doc="upper end of the range")
    log: bool = setting(False, doc="log-uniform samples / geometric grid (low > 0)")
    num: int | None = setting(None, ge=1, doc="number of grid values")
    choices: tuple[Any, ...] | None = setting(None, nonempty=True, doc="values to choose from")


@dataclass(frozen=True)
class GenerateSettings:
    """The ``[generate]`` table: what :func:`repro.experiments.generators.random_scenario` makes of each run."""

    n: int | None = setting(None, ge=1, doc="number of UAVs")
    positions: Any = setting(None, doc='"line", or a table of start-position settings')
    obstacles: Any = setting(None, doc="a table of obstacle-field settings, or false (no cylinders)")
    formation: Any = setting(None, doc='"ring", or a table {kind, spacing, topology}')
    fit_box: bool = setting(True, doc="grow the position box to hold the start, formation and flight")


@dataclass(frozen=True)
class SweepFile:
    """A sweep file as written (the layout of :mod:`repro.experiments.sweep`)."""

    base: str = setting(nonempty=True, doc="the base scenario file, relative to the sweep file")
    name: str | None = setting(None, doc="default: the file's stem")
    description: str = setting("")
    mode: Literal["grid", "random", "oat"] = setting("grid")
    samples: int | None = setting(None, ge=1, doc="repeats (grid, oat) or random samples; required in random mode")
    seed: int = setting(0, ge=0)
    set: dict[str, Any] = setting({}, doc="fixed overrides, dotted key -> value")
    axes: dict[str, Any] = setting({}, doc="swept key -> a list of values or a table (AxisRange)")
    generate: GenerateSettings = setting(GenerateSettings())
    allow_divergent: bool = setting(False, doc="fly runs whose reference model does not converge")


@dataclass(frozen=True)
class Axis:
    """One swept parameter: a list of values, or a range ``[low, high]`` (uniform, or log-uniform)."""

    name: str
    values: tuple | None = None
    low: float | None = None
    high: float | None = None
    log: bool = False
    num: int | None = None
    integer: bool = False

    def grid(self) -> list:
        """The values of a grid sweep."""
        if self.values is not None:
            return list(self.values)
        if self.integer and self.num is None:
            return list(range(int(self.low), int(self.high) + 1))
        if self.num is None:
            raise ConfigError(f"axes.{self.name}: a range in a grid sweep needs num = (number of values)")
        pts = (np.geomspace if self.log else np.linspace)(self.low, self.high, self.num)
        return [int(round(v)) if self.integer else float(v) for v in pts]

    def sample(self, rng: np.random.Generator):
        """One random value (a uniform choice, or uniform / log-uniform on the range)."""
        if self.values is not None:
            return self.values[int(rng.integers(len(self.values)))]
        if self.integer:
            return int(rng.integers(int(self.low), int(self.high) + 1))
        if self.log:
            return float(math.exp(rng.uniform(math.log(self.low), math.log(self.high))))
        return float(rng.uniform(self.low, self.high))


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file (see the module docstring)."""

    path: Path
    name: str
    base: Path
    mode: str
    samples: int
    seed: int
    axes: tuple[Axis, ...]
    fixed: dict = field(default_factory=dict)
    generate: dict = field(default_factory=dict)
    description: str = ""
    allow_divergent: bool = False
    """``allow_divergent = true`` in the sweep file: fly runs whose reference model does not converge."""

    @property
    def axis_names(self) -> tuple[str, ...]:
        names = tuple(a.name for a in self.axes)
        return names if "seed" in names else names + ("seed",)

    def baseline(self) -> dict:
        """Every axis at its first grid value (the reference run of a one-at-a-time sweep)."""
        return {a.name: a.grid()[0] for a in self.axes}


def plain(value):
    """TOML / numpy values as plain Python (JSON-able, stable in digests)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    return value


def _parse_axis(name: str, raw, where: str) -> Axis:
    value = schema.check(tuple[Any, ...] | AxisRange, raw, where, {"nonempty": True})
    if isinstance(value, tuple):
        return Axis(name, values=tuple(plain(list(value))))
    if value.choices is not None:
        if value.low is not None or value.high is not None or value.num is not None or value.log:
            raise schema.expected(where, "{ choices = [...] } and nothing else", raw)
        return Axis(name, values=tuple(plain(list(value.choices))))
    if value.low is None or value.high is None:
        raise schema.expected(where, "a range with both low and high", raw)
    lo, hi = value.low, value.high
    if lo > hi:
        raise schema.expected(where, "low <= high", found=f"low = {lo}, high = {hi}")
    if value.log and lo <= 0:
        raise schema.expected(f"{where}.log", "low > 0 for a log range", found=f"low = {lo}")
    integer = isinstance(lo, int) and isinstance(hi, int)
    return Axis(name, low=lo, high=hi, log=value.log, num=value.num, integer=integer)


def load_sweep(path: str | Path) -> SweepSpec:
    """Parse and check a sweep file (the runs are resolved by :func:`expand`).

    Raises
    ------
    ConfigError
        On unknown keys, a missing base, a bad mode or axis, naming the file and the key.
    """
    path = Path(path)
    raw = read_toml(path, "sweep file")  # one line for missing, directory, not UTF-8, nesting
    with schema.naming(path):
        spec = schema.build(SweepFile, raw)
        base = (path.parent / spec.base).resolve()
        if not base.is_file():
            raise schema.expected("base", f"an existing scenario file (resolved to {base})", spec.base)
        if spec.mode == "random" and spec.samples is None:
            raise schema.missing("", "samples", "an integer >= 1: mode = 'random' draws that many runs")
        axes = tuple(_parse_axis(k, v, f"axes.{k}") for k, v in spec.axes.items())
        generate_keys = schema.file_keys(GenerateSettings)
        for a in axes:
            if a.name.startswith("generate.") and a.name.split(".")[1] not in generate_keys:
                raise schema.unknown("axes", [a.name], [f"generate.{k}" for k in generate_keys])
    given = {k: getattr(spec.generate, k) for k in raw.get("generate", {})}  # random_scenario runs if any
    return SweepSpec(path=path.resolve(), name=spec.name if spec.name is not None else path.stem, base=base,
                     mode=spec.mode, samples=spec.samples if spec.samples is not None else 1, seed=spec.seed,
                     axes=axes, fixed=plain(spec.set), generate=plain(given),
                     description=spec.description, allow_divergent=spec.allow_divergent)
