"""Replay config files (``configs/replay/*.toml``): which scenario a log flew and which subject is which UAV.

A small TOML of its own; the scenario file it names provides the formation. What each ``[replay]`` key does is in
the overview of :mod:`repro.replays.pipeline` and in the modules of its steps (:mod:`repro.replays.states`,
:mod:`repro.replays.start`, :mod:`repro.replays.controller`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from repro.core.fields import setting
from repro.core.scenario import Scenario
from repro.io import schema
from repro.io.config import load_scenario


@dataclass(frozen=True)
class ReplayOptions:
    """The ``[replay]`` table (module docstring, steps 2-8, for what each key does).

    ``start`` ("auto" or seconds after the first frame) and ``start_*``: step 5;
    ``savgol_window_s`` [s], ``savgol_order``: step 3; ``max_interpolate_gap_s`` [s]: step 2;
    ``rotation``: how ``RX, RY, RZ`` are read (:func:`repro.io.vicon.read_vicon`);
    ``snapshot_times`` [s after the start]: `fig:formation_scenario` (default: the scenario's);
    ``reference_init`` ("fit", "rest", "logged"), ``reference_fit_s`` [s],
    ``reference_resync_s`` [s, 0 = never]: the controller replay, step 8;
    ``c19_time_s`` [s after the start]: when claim C19's convergence is read (None: the paper's 28 s).
    """

    start: Literal["auto"] | float = setting("auto", ge=0, doc="start of the flight: detected, or [s] after frame 0")
    start_speed_fraction: float = setting(0.5, gt=0, le=1)
    start_rest_fraction: float = setting(0.1, ge=0, le=1)
    start_hold_s: float = setting(0.5, ge=0)
    snapshot_times: tuple[float, ...] | None = setting(None, ge=0, nonempty=True,
                                                       doc="None: the scenario's snapshot_times")
    savgol_window_s: float = setting(0.25, gt=0)
    savgol_order: int = setting(2, ge=1, le=5)
    max_interpolate_gap_s: float = setting(0.2, ge=0)
    rotation: Literal["helical", "euler_xyz"] = setting("helical")
    reference_init: Literal["fit", "rest", "logged"] = setting("fit")
    reference_fit_s: float = setting(5.0, gt=0)
    reference_resync_s: float = setting(0.0, ge=0)
    c19_time_s: float | None = setting(None, ge=0, doc="when C19's convergence is read [s after the start]; "
                                       "None: 28 s, the paper's (a flight log writes its formation's end)")


@dataclass(frozen=True)
class ReplayFile:
    """A replay config file as written: the scenario it flew, the subject map and the options."""

    scenario: str = setting(nonempty=True, doc="the scenario TOML file the log flew, relative to this file")
    subjects: dict[str, int] = setting(nonempty=True, ge=1, doc="Vicon subject -> UAV id (1-based), every UAV once")
    replay: ReplayOptions = setting(ReplayOptions())


@dataclass(frozen=True)
class ReplayConfig:
    """A validated replay config.

    Attributes
    ----------
    source : Path
        The replay TOML file.
    scenario : Scenario
        Formation, graph, v*, obstacles, Theta, box and h (from ``scenario = "..."``).
    scenario_path : Path
    subjects : tuple of str
        Vicon subject of UAV 1, 2, ..., n (index = UAV id - 1).
    options : ReplayOptions
    """

    source: Path
    scenario: Scenario
    scenario_path: Path
    subjects: tuple[str, ...]
    options: ReplayOptions

    @property
    def snapshot_times(self) -> tuple[float, ...]:
        t = self.options.snapshot_times
        return tuple(t) if t is not None else tuple(self.scenario.scenario.snapshot_times)


def load_replay_config(path: str | Path) -> ReplayConfig:
    """Read and validate a replay config (``configs/replay/*.toml``).

    Layout::

        scenario = "../scenarios/hardware.toml"   # relative to this file
        [subjects]                                # Vicon subject -> UAV id (1-based), every UAV once
        cf1 = 1
        [replay]                                  # all optional (defaults: ReplayOptions)
        start = "auto"                            # or seconds after the first frame
        snapshot_times = [0.0, 28.0]
        savgol_window_s = 0.25
        savgol_order = 2
        max_interpolate_gap_s = 0.2
        reference_init = "fit"                    # controller replay (ReplayOptions)

    Raises
    ------
    ConfigError
        ``"<file>: <key>: expected ..., got ..."`` for a missing file, invalid TOML, unknown keys,
        wrong types or ranges, a subject map that does not name every UAV exactly once, or an
        invalid scenario file.
    """
    path = Path(path)
    spec = schema.load(ReplayFile, path, "replay config file")
    with schema.naming(path):
        return _checked(path, spec)


def _checked(path: Path, spec: ReplayFile) -> ReplayConfig:
    """The cross-key checks: the scenario file exists and loads, every UAV has exactly one subject."""
    scenario_path = (path.parent / spec.scenario).resolve() if not Path(spec.scenario).is_absolute() \
        else Path(spec.scenario)
    if not scenario_path.is_file():
        raise schema.expected("scenario", f"an existing scenario file (resolved to {scenario_path})", spec.scenario)
    s = load_scenario(scenario_path)
    n = s.n_agents
    by_uav: dict[int, str] = {}
    for name, uid in spec.subjects.items():
        if uid > n:
            raise schema.expected(f"subjects.{name}", f"a UAV id in 1..{n}", uid)
        if uid in by_uav:
            raise schema.expected(f"subjects.{name}", f"each UAV id once (UAV {uid} is already {by_uav[uid]!r})",
                                  uid)
        by_uav[uid] = name
    if missing := sorted(set(range(1, n + 1)) - set(by_uav)):
        raise schema.expected("subjects", f"a subject for every UAV 1..{n} of {s.name}",
                              found=f"none for UAV(s) {missing}")
    opts = spec.replay
    if opts.start_rest_fraction >= opts.start_speed_fraction:
        raise schema.expected("replay.start_rest_fraction",
                              f"a number < start_speed_fraction = {opts.start_speed_fraction:g}",
                              opts.start_rest_fraction)
    return ReplayConfig(path, s, scenario_path, tuple(by_uav[k] for k in range(1, n + 1)), opts)
