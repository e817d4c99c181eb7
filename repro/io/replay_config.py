"""Replay config files (``configs/replay/*.toml``): which scenario a log flew and which subject is which UAV.

A small TOML of its own; the scenario file it names provides the formation. What each ``[replay]`` key does is in
:mod:`repro.replays.pipeline` (steps 2-8 of its docstring).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

from repro.errors import ConfigError
from repro.io.config import Scenario, load_scenario, read_toml


@dataclass(frozen=True)
class ReplayOptions:
    """The ``[replay]`` table (module docstring, steps 2-8, for what each key does).

    ``start`` ("auto" or seconds after the first frame) and ``start_*``: step 5;
    ``savgol_window_s`` [s], ``savgol_order``: step 3; ``max_interpolate_gap_s`` [s]: step 2;
    ``rotation``: how ``RX, RY, RZ`` are read (:func:`repro.io.vicon.read_vicon`);
    ``snapshot_times`` [s after the start]: `fig:formation_scenario` (default: the scenario's);
    ``reference_init`` ("fit", "rest", "logged"), ``reference_fit_s`` [s],
    ``reference_resync_s`` [s, 0 = never]: the controller replay, step 8.
    """

    start: str | float = "auto"
    start_speed_fraction: float = 0.5
    start_rest_fraction: float = 0.1
    start_hold_s: float = 0.5
    snapshot_times: tuple[float, ...] | None = None  # None: the scenario's snapshot_times
    savgol_window_s: float = 0.25
    savgol_order: int = 2
    max_interpolate_gap_s: float = 0.2
    rotation: str = "helical"
    reference_init: str = "fit"
    reference_fit_s: float = 5.0
    reference_resync_s: float = 0.0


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


_TOP_KEYS = {"scenario", "subjects", "replay"}
#: numeric [replay] keys: (lower bound, lower bound allowed, upper bound or None)
_NUMBER_KEYS = {"start_speed_fraction": (0.0, False, 1.0), "start_rest_fraction": (0.0, True, 1.0),
                "start_hold_s": (0.0, True, None), "savgol_window_s": (0.0, False, None),
                "reference_resync_s": (0.0, True, None), "reference_fit_s": (0.0, False, None),
                "max_interpolate_gap_s": (0.0, True, None)}


def _number(value, where: str, expected: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{where}: expected {expected}, got {value!r}")
    return float(value)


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
    data = read_toml(path, "replay config file")
    try:
        return _build_replay_config(path, data)
    except ConfigError as exc:
        msg = str(exc)
        raise ConfigError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None


def _build_replay_config(path: Path, data: dict) -> ReplayConfig:
    if extra := sorted(set(data) - _TOP_KEYS):
        raise ConfigError(f"unknown keys {extra}; allowed: {sorted(_TOP_KEYS)}")
    scen = data.get("scenario")
    if not isinstance(scen, str) or not scen:
        raise ConfigError(f"scenario: expected the path of a scenario TOML file (relative to this file), "
                          f"got {scen!r}")
    scenario_path = (path.parent / scen).resolve() if not Path(scen).is_absolute() else Path(scen)
    if not scenario_path.is_file():
        raise ConfigError(f"scenario: expected an existing scenario file, got {scen!r} "
                          f"(resolved to {scenario_path})")
    s = load_scenario(scenario_path)
    n = s.n_agents

    subj = data.get("subjects")
    if not isinstance(subj, dict) or not subj:
        raise ConfigError(f"subjects: expected a table mapping each Vicon subject name to a UAV id 1..{n}, "
                          f"got {subj!r}")
    by_uav: dict[int, str] = {}
    for name, uid in subj.items():
        if isinstance(uid, bool) or not isinstance(uid, int) or not 1 <= uid <= n:
            raise ConfigError(f"subjects.{name}: expected a UAV id, an integer in 1..{n}, got {uid!r}")
        if uid in by_uav:
            raise ConfigError(f"subjects.{name}: UAV {uid} is already the subject {by_uav[uid]!r}; "
                              "expected each UAV id once")
        by_uav[uid] = name
    if missing := sorted(set(range(1, n + 1)) - set(by_uav)):
        raise ConfigError(f"subjects: expected a subject for every UAV 1..{n} of {s.name}, "
                          f"got none for UAV(s) {missing}")

    table = data.get("replay", {})
    if not isinstance(table, dict):
        raise ConfigError(f"replay: expected a table, got {table!r}")
    allowed = {f.name for f in dataclasses.fields(ReplayOptions)}
    if extra := sorted(set(table) - allowed):
        raise ConfigError(f"replay: unknown keys {extra}; allowed: {sorted(allowed)}")
    kw: dict = {}
    for key, value in table.items():
        where = f"replay.{key}"
        if key == "start":
            if value != "auto":
                kw[key] = _number(value, where, '"auto" or a time in seconds >= 0')
                if kw[key] < 0:
                    raise ConfigError(f"{where}: expected \"auto\" or a time in seconds >= 0, got {value!r}")
            else:
                kw[key] = "auto"
        elif key in _NUMBER_KEYS:
            lo, closed, hi = _NUMBER_KEYS[key]
            x = _number(value, where, "a number")
            if (x < lo if closed else x <= lo) or (hi is not None and x > hi):
                text = ("in " + ("[" if closed else "(") + f"{lo:g}, {hi:g}]") if hi is not None else \
                    (">= " if closed else "> ") + f"{lo:g}"
                raise ConfigError(f"{where}: expected a number {text}, got {value!r}")
            kw[key] = x
        elif key == "savgol_order":
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 5:
                raise ConfigError(f"{where}: expected an integer polynomial order in 1..5, got {value!r}")
            kw[key] = value
        elif key == "snapshot_times":
            if not isinstance(value, list) or not value:
                raise ConfigError(f"{where}: expected a non-empty list of times in seconds, got {value!r}")
            kw[key] = tuple(_number(v, f"{where}[{k}]", "a time in seconds >= 0")
                            for k, v in enumerate(value))
            if any(v < 0 for v in kw[key]):
                raise ConfigError(f"{where}: expected times >= 0 s, got {value!r}")
        elif key == "rotation":
            if value not in ("helical", "euler_xyz"):
                raise ConfigError(f"{where}: expected \"helical\" or \"euler_xyz\", got {value!r}")
            kw[key] = value
        elif key == "reference_init":
            if value not in ("fit", "rest", "logged"):
                raise ConfigError(f"{where}: expected \"fit\", \"rest\" or \"logged\", got {value!r}")
            kw[key] = value
    opts = ReplayOptions(**kw)
    if opts.start_rest_fraction >= opts.start_speed_fraction:
        raise ConfigError(f"replay.start_rest_fraction: expected < start_speed_fraction = "
                          f"{opts.start_speed_fraction:g}, got {opts.start_rest_fraction:g}")
    return ReplayConfig(path, s, scenario_path, tuple(by_uav[k] for k in range(1, n + 1)), opts)
