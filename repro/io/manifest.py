"""The figure manifest (``configs/figures.toml``): which runs ``repro figures`` simulates and which figures it draws.

``[[runs]]`` name a scenario config (plus overrides) and become ``<results>/<name>``; ``[[figures]]`` name a stem, a
kind and the runs, config or log they use. Names and stems are checked never to leave the folders they land in.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from repro.core.fields import setting
from repro.errors import ConfigError
from repro.io import schema
from repro.io.paths import contained

DEFAULT_MANIFEST = "configs/figures.toml"

FIGURE_KINDS = ("topology", "trajectories", "safe_distance", "formation_error", "velocity_error", "error_real",
                "traj_real", "formation_scenario", "reciprocal_ablation", "animation", "hardware_replay")
"""The ``kind`` values a ``[[figures]]`` entry may name; each has a drawing routine in :mod:`repro.plotting.kinds`."""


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


@dataclass(frozen=True)
class RunEntry:
    """A ``[[runs]]`` table as written."""

    name: str = setting(nonempty=True, doc="the run's folder under the results folder")
    config: str = setting(nonempty=True, doc="scenario file, relative to the manifest")
    set: tuple[str, ...] = setting((), doc='overrides, "key=VALUE" strings')


@dataclass(frozen=True)
class FigureEntry:
    """A ``[[figures]]`` table as written."""

    stem: str = setting(nonempty=True, doc="file name of the figure, without extension")
    kind: str = setting(nonempty=True, choices=FIGURE_KINDS, doc="the drawing routine")
    label: str = setting("-", doc="the paper's figure label")
    runs: tuple[str, ...] | None = setting(None, doc="the [[runs]] names it draws (none for uses = 'log')")
    uses: Literal["results", "config", "log"] = setting("results")
    about: str = setting("")
    log: str | None = setting(None, nonempty=True, doc="uses = 'log': the flight log, relative to the manifest")
    replay_config: str | None = setting(None, nonempty=True, doc="uses = 'log': its replay config")


@dataclass(frozen=True)
class ManifestFile:
    """The manifest as written."""

    figures: tuple[FigureEntry, ...] = setting(nonempty=True)
    runs: tuple[RunEntry, ...] = setting(())


def load_manifest(path: str | Path) -> Manifest:
    """Read and validate the figures manifest (see the comments at the top of ``configs/figures.toml``)."""
    path = Path(path)
    spec = schema.load(ManifestFile, path, "figures manifest (pass --manifest)")
    with schema.naming(path):
        return _checked(path, spec)


def _checked(path: Path, spec: ManifestFile) -> Manifest:
    """Names that stay inside their folders, each once; figures naming defined runs, logs with their config."""
    schema.require_unique([r.name for r in spec.runs], lambda k: f"runs[{k}].name", "run name")
    schema.require_unique([f.stem for f in spec.figures], lambda k: f"figures[{k}].stem", "figure stem")
    runs: dict[str, RunSpec] = {}
    for k, r in enumerate(spec.runs):
        contained(".", r.name, f"runs[{k}].name")  # it becomes <results>/<name>: never a path out of it
        runs[r.name] = RunSpec(r.name, path.parent / r.config, r.set)
    figures = []
    for k, f in enumerate(spec.figures):
        where = f"figures[{k}]"
        contained(".", f.stem, f"{where}.stem")  # it becomes <out>/<stem>.<ext>
        names = f.runs if f.runs is not None else ()
        if f.uses != "log" and not names:
            raise schema.expected(f"{where}.runs", "a non-empty list of run names", f.runs)
        if missing := [r for r in names if r not in runs]:
            raise schema.expected(f"{where}.runs", f"names defined in [[runs]] ({', '.join(sorted(runs))})", missing)
        log = replay_config = None
        # a recorded flight replayed (docs/scenarios.md#hardware-like): a log file and its replay config
        if f.uses == "log":
            for key in ("log", "replay_config"):
                if getattr(f, key) is None:
                    raise schema.missing(where, key, "a non-empty string: uses = 'log' replays a flight log")
            log, replay_config = path.parent / f.log, path.parent / f.replay_config
        figures.append(FigureSpec(f.stem, f.label, f.kind, names, f.uses, f.about, log, replay_config))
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
