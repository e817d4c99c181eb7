"""The figure manifest (``configs/figures.toml``): which runs ``repro figures`` simulates and which figures it draws.

``[[runs]]`` name a scenario config (plus overrides) and become ``<results>/<name>``; ``[[figures]]`` name a stem, a
kind and the runs, config or log they use. Names and stems are checked never to leave the folders they land in.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from repro.errors import ConfigError
from repro.io.config import read_toml
from repro.io.paths import contained

DEFAULT_MANIFEST = "configs/figures.toml"

FIGURE_KINDS = ("topology", "trajectories", "safe_distance", "formation_error", "velocity_error", "error_real",
                "traj_real", "formation_scenario", "reciprocal_ablation", "animation", "hardware_replay")
"""The ``kind`` values a ``[[figures]]`` entry may name; each has a drawing routine in :mod:`repro.cli.figures`."""


@dataclass(frozen=True)
class RunSpec:
    """One ``[[runs]]`` entry: a scenario config plus overrides, saved under ``<results>/<name>``."""

    name: str
    config: Path
    overrides: tuple[str, ...] = ()


@dataclass(frozen=True)
class FigureSpec:
    """One ``[[figures]]`` entry."""

    stem: str
    label: str
    kind: str
    runs: tuple[str, ...]
    uses: str = "results"
    about: str = ""
    log: Path | None = None
    replay_config: Path | None = None


@dataclass(frozen=True)
class Manifest:
    path: Path
    runs: dict[str, RunSpec]
    figures: list[FigureSpec]


_RUN_KEYS = {"name", "config", "set"}
_FIGURE_KEYS = {"stem", "label", "kind", "runs", "uses", "about", "log", "replay_config"}
_USES = ("results", "config", "log")


def _text(item: dict, key: str, where: str, required: bool = True, default: str = "") -> str:
    value = item.get(key, None if required else default)
    if not isinstance(value, str) or (required and not value.strip()):
        raise ConfigError(f"{where}.{key}: expected a non-empty string, got {value!r}")
    return value


def load_manifest(path: str | Path) -> Manifest:
    """Read and validate the figures manifest (see the comments at the top of ``configs/figures.toml``)."""
    path = Path(path)
    data = read_toml(path, "figures manifest (pass --manifest)")
    if extra := sorted(set(data) - {"runs", "figures"}):
        raise ConfigError(f"{path}: unknown top-level keys {extra}; allowed: ['figures', 'runs']")
    runs: dict[str, RunSpec] = {}
    for k, item in enumerate(data.get("runs", [])):
        where = f"{path}: runs[{k}]"
        if extra := sorted(set(item) - _RUN_KEYS):
            raise ConfigError(f"{where}: unknown keys {extra}; allowed: {sorted(_RUN_KEYS)}")
        name = _text(item, "name", where)
        contained(".", name, f"{where}.name")  # it becomes <results>/<name>: never a path out of it
        if name in runs:
            raise ConfigError(f"{where}.name: duplicate run name {name!r}")
        overrides = item.get("set", [])
        if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
            raise ConfigError(f"{where}.set: expected a list of \"key=VALUE\" strings, got {overrides!r}")
        runs[name] = RunSpec(name, path.parent / _text(item, "config", where), tuple(overrides))
    figures, stems = [], set()
    for k, item in enumerate(data.get("figures", [])):
        where = f"{path}: figures[{k}]"
        if extra := sorted(set(item) - _FIGURE_KEYS):
            raise ConfigError(f"{where}: unknown keys {extra}; allowed: {sorted(_FIGURE_KEYS)}")
        stem, kind = _text(item, "stem", where), _text(item, "kind", where)
        contained(".", stem, f"{where}.stem")  # it becomes <out>/<stem>.<ext>
        if stem in stems:
            raise ConfigError(f"{where}.stem: duplicate figure stem {stem!r}")
        stems.add(stem)
        if kind not in FIGURE_KINDS:
            raise ConfigError(f"{where}.kind: unknown kind {kind!r}; known: {sorted(FIGURE_KINDS)}")
        uses = _text(item, "uses", where, required=False, default="results")
        if uses not in _USES:
            raise ConfigError(f"{where}.uses: expected one of {list(_USES)}, got {uses!r}")
        names = item.get("runs", [] if uses == "log" else None)
        bad = not isinstance(names, list) or not all(isinstance(r, str) for r in names)
        if bad or (uses != "log" and not names):
            raise ConfigError(f"{where}.runs: expected a non-empty list of run names, got {names!r}")
        if missing := [r for r in names if r not in runs]:
            raise ConfigError(f"{where}.runs: {missing} not defined in [[runs]]; defined: {sorted(runs)}")
        log = replay_config = None
        # a recorded flight replayed (docs/scenarios.md#hardware-like): a log file and its replay config
        if uses == "log":
            log = path.parent / _text(item, "log", where)
            replay_config = path.parent / _text(item, "replay_config", where)
        figures.append(FigureSpec(stem, _text(item, "label", where, required=False, default="-"), kind,
                                  tuple(names), uses, _text(item, "about", where, required=False), log,
                                  replay_config))
    if not figures:
        raise ConfigError(f"{path}: expected at least one [[figures]] entry")
    return Manifest(path, runs, figures)


def select(manifest: Manifest, only: list[str] | None) -> tuple[list[FigureSpec], set[str]]:
    """Figures to draw and runs to load for ``--only`` (figure stems or labels, and/or run names).

    A named figure brings its runs; a named run brings every figure that draws only named runs.
    """
    if not only:
        return list(manifest.figures), set(manifest.runs)
    known_figs = {f.stem for f in manifest.figures} | {f.label for f in manifest.figures if f.label != "-"}
    if unknown := [n for n in only if n not in known_figs and n not in manifest.runs]:
        raise ConfigError(f"--only: unknown names {unknown}; figures: {[f.stem for f in manifest.figures]}, "
                          f"runs: {sorted(manifest.runs)}")
    named_runs = {n for n in only if n in manifest.runs}
    figs = [f for f in manifest.figures
            if f.stem in only or f.label in only or (named_runs and f.runs and set(f.runs) <= named_runs)]
    return figs, named_runs | {r for f in figs for r in f.runs}


# --------------------------------------------------------------------------------------------------
# Loading saved runs
