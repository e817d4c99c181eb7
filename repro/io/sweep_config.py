"""Sweep files (``configs/sweeps/*.toml``): a base scenario, fixed overrides and the swept axes.

Layout and semantics are documented in :mod:`repro.experiments.sweep`, which expands a parsed
:class:`SweepSpec` into runs and executes them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from repro.errors import ConfigError
from repro.io.config import read_toml

MODES = ("grid", "random", "oat")
"""Sweep modes: every combination, random samples, or one axis at a time around the baseline."""

_TOP_KEYS = {"name", "description", "base", "mode", "samples", "seed", "set", "axes", "generate", "allow_divergent"}
_GENERATE_KEYS = {"n", "positions", "obstacles", "formation", "fit_box"}
_AXIS_KEYS = {"low", "high", "log", "num", "choices"}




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
    if isinstance(raw, list):
        if not raw:
            raise ConfigError(f"{where}: expected at least one value, got an empty list")
        return Axis(name, values=tuple(plain(raw)))
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expected a list of values, {{ low, high }} or {{ choices }}, "
                          f"got {raw!r}")
    if extra := sorted(set(raw) - _AXIS_KEYS):
        raise ConfigError(f"{where}: unknown keys {extra}; allowed: {sorted(_AXIS_KEYS)}")
    if "choices" in raw:
        if set(raw) != {"choices"} or not isinstance(raw["choices"], list) or not raw["choices"]:
            raise ConfigError(f"{where}: {{ choices = [...] }} takes a non-empty list and nothing else, got "
                              f"{raw!r}")
        return Axis(name, values=tuple(plain(raw["choices"])))
    if "low" not in raw or "high" not in raw:
        raise ConfigError(f"{where}: a range needs both low and high, got {raw!r}")
    lo, hi = raw["low"], raw["high"]
    for k, v in (("low", lo), ("high", hi)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ConfigError(f"{where}.{k}: expected a finite number, got {v!r}")
    if lo > hi:
        raise ConfigError(f"{where}: expected low <= high, got low = {lo}, high = {hi}")
    log = raw.get("log", False)
    if not isinstance(log, bool) or (log and lo <= 0):
        raise ConfigError(f"{where}.log: expected true/false, and low > 0 for a log range; got log = "
                          f"{log!r}, low = {lo}")
    num = raw.get("num")
    if num is not None and (isinstance(num, bool) or not isinstance(num, int) or num < 1):
        raise ConfigError(f"{where}.num: expected an integer >= 1, got {num!r}")
    integer = isinstance(lo, int) and isinstance(hi, int)
    return Axis(name, low=lo, high=hi, log=log, num=num, integer=integer)


def load_sweep(path: str | Path) -> SweepSpec:
    """Parse and check a sweep file (the runs are resolved by :func:`expand`).

    Raises
    ------
    ConfigError
        On unknown keys, a missing base, a bad mode or axis, naming the file and the key.
    """
    path = Path(path)
    raw = read_toml(path, "sweep file")  # one line for missing, directory, not UTF-8, nesting
    where = str(path)
    if extra := sorted(set(raw) - _TOP_KEYS):
        raise ConfigError(f"{where}: unknown keys {extra}; allowed: {sorted(_TOP_KEYS)}")
    if not isinstance(raw.get("base"), str):
        raise ConfigError(f"{where}: base: expected the base scenario file (a string, relative to the sweep "
                          f"file)")
    base = (path.parent / raw["base"]).resolve()
    if not base.is_file():
        raise ConfigError(f"{where}: base: scenario file {base} not found")
    mode = raw.get("mode", "grid")
    if mode not in MODES:
        raise ConfigError(f"{where}: mode: expected one of {', '.join(repr(m) for m in MODES)}, got {mode!r}")
    samples = raw.get("samples", None if mode == "random" else 1)
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ConfigError(f"{where}: samples: expected an integer >= 1 (required in random mode), got "
                          f"{samples!r}")
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"{where}: seed: expected an integer >= 0, got {seed!r}")
    allow_divergent = raw.get("allow_divergent", False)
    if not isinstance(allow_divergent, bool):
        raise ConfigError(f"{where}: allow_divergent: expected true or false, got {allow_divergent!r}")
    for key in ("set", "axes", "generate"):
        if not isinstance(raw.get(key, {}), dict):
            raise ConfigError(f"{where}: [{key}] expected a table, got {raw[key]!r}")
    axes = tuple(_parse_axis(k, v, f"{where}: axes.{k}") for k, v in raw.get("axes", {}).items())
    gen = raw.get("generate", {})
    if extra := sorted(set(gen) - _GENERATE_KEYS):
        raise ConfigError(f"{where}: generate: unknown keys {extra}; allowed: {sorted(_GENERATE_KEYS)}")
    for a in axes:
        if a.name.startswith("generate.") and a.name.split(".")[1] not in _GENERATE_KEYS:
            raise ConfigError(f"{where}: axes.{a.name}: unknown generator setting; allowed: generate.<"
                              f"{'|'.join(sorted(_GENERATE_KEYS))}>...")
    return SweepSpec(path=path.resolve(), name=str(raw.get("name", path.stem)), base=base, mode=mode,
                     samples=samples, seed=seed, axes=axes, fixed=plain(raw.get("set", {})),
                     generate=plain(gen), description=str(raw.get("description", "")),
                     allow_divergent=allow_divergent)
