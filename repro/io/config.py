"""Scenario files: TOML -> the frozen, validated :class:`~repro.core.scenario.Scenario`.

A scenario file may start with ``extends = "other.toml"`` (relative to the file); tables are merged key by key, the
extending file winning. ``include = ["fragment.toml", ...]`` (relative to the file) merges fragments between the
file's parent and its own keys: a vehicle's identified fragment (``repro identify --toml``) is shared this way by
every config that flies that vehicle (configs/vehicle/). A fragment has neither ``extends`` nor ``include``. ``--set`` overrides (:func:`apply_overrides`) come last. The merged tables are checked
against the dataclasses of :mod:`repro.core.scenario` by the one schema mechanism (:func:`repro.io.schema.build`:
unknown keys, types, shapes, ranges), then :func:`validate` makes the cross-field checks in one pass (sizes, ids,
ordering, physical consistency). Every error is one line naming the file and the key path, in the wording of
:mod:`repro.io.schema`.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from repro.core.scenario import Scenario
from repro.errors import ConfigError
from repro.io import schema
from repro.io.paths import input_file
from repro.io.tomlfile import read_toml

#: longest ``extends`` chain followed (a real one is 2-3 files long)
MAX_EXTENDS = 32


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def _resolve(path: Path) -> dict:
    """Read ``path`` and the files its ``extends`` chain names (iteratively), merged base first."""
    chain: list[tuple[Path, dict]] = []
    seen: list[Path] = []
    path = input_file(path, "config file").resolve()
    while True:
        if path in seen:
            raise ConfigError(f"{path}: circular 'extends' chain: {' -> '.join(map(str, seen + [path]))}")
        if len(seen) >= MAX_EXTENDS:
            raise ConfigError(f"{seen[0]}: expected an 'extends' chain of at most {MAX_EXTENDS} files, got a "
                              f"longer one (file {len(seen) + 1} is {path})")
        seen.append(path)
        data = read_toml(path)
        parent = data.pop("extends", None)
        chain.append((path, data, _fragments(path, data.pop("include", []))))
        if parent is None:
            break
        if not isinstance(parent, str):
            raise ConfigError(f"{path}: {schema.expected('extends', 'a file name (string)', parent)}")
        target = path.parent / parent
        if "\0" in parent or not target.is_file():
            raise ConfigError(f"{path}: extends: expected an existing file, got {parent!r} ({target} not found)")
        path = target.resolve()
    merged: dict = {}
    for _, data, fragments in reversed(chain):
        for fragment in fragments:
            merged = _merge(merged, fragment)
        merged = _merge(merged, data)
    return merged


def _fragments(path: Path, include, where: str | None = None) -> list[dict]:
    """The tables of the fragments ``include`` names (a list of file names relative to ``path``'s folder), in order;
    errors name ``where`` (default ``"<path>: include"``)."""
    where = where or f"{path}: include"
    if not isinstance(include, list) or not all(isinstance(f, str) for f in include):
        raise ConfigError(f"{path}: {schema.expected('include', 'a list of file names (strings)', include)}")
    out = []
    for name in include:
        target = path.parent / name
        if "\0" in name or not target.is_file():
            raise ConfigError(f"{where}: expected an existing file, got {name!r} ({target} not found)")
        data = read_toml(target.resolve())
        if nested := [k for k in ("extends", "include") if k in data]:
            raise ConfigError(f"{target}: {nested[0]}: expected a fragment without '{nested[0]}' (it is included "
                              f"by {where})")
        out.append(data)
    return out


def parse_override(item: str) -> tuple[list[str], Any]:
    """Parse ``a.b.c=VALUE`` with VALUE read as a TOML value (never evaluated as code)."""
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. nmpc.horizon=20")
    key, raw = item.split("=", 1)
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word is taken as a string: reciprocal_mode=all
    return key.strip().split("."), value


def apply_overrides(data: dict, overrides: list[str] | dict[str, Any] | None) -> dict:
    """Return ``data`` with dotted-key overrides applied (``{"nmpc.horizon": 20}`` or ``["nmpc.horizon=20"]``)."""
    if not overrides:
        return data
    items = (
        [parse_override(o) for o in overrides]
        if isinstance(overrides, list)
        else [(k.split("."), v) for k, v in overrides.items()]
    )
    data = json.loads(json.dumps(data))  # deep copy of plain data
    for keys, value in items:
        node = data
        for k in keys[:-1]:
            node = node.setdefault(k, {})
            if not isinstance(node, dict):
                raise schema.expected(f"--set {'.'.join(keys)}", f"{k} to be a table", found=f"{k} is not a table")
        node[keys[-1]] = value
    return data


def scenario_from_dict(data: dict, source: str = "<dict>") -> Scenario:
    """Build and validate a :class:`Scenario` from plain data (the merged TOML tables)."""
    try:
        return _scenario_from_dict(data, source)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def _scenario_from_dict(data: dict, source: str) -> Scenario:
    keys = set(schema.file_keys(Scenario))
    if extra := set(data) - keys:
        raise schema.unknown("", extra, keys | {"extends", "include"})
    scenario = schema.build(Scenario, data)
    scenario = dataclasses.replace(scenario, source=source)
    validate(scenario)
    return scenario


def validate(s: Scenario) -> None:
    """Cross-field checks, all in one pass (sizes, ids, ordering, physical consistency)."""
    n = s.n_agents
    info = s.scenario
    if len(info.initial_positions) != n:
        raise ConfigError(
            f"scenario.initial_positions: expected {n} positions (scenario.n_agents), got {len(info.initial_positions)}"
        )
    if not all(lo < hi for lo, hi in zip(info.p_min, info.p_max, strict=True)):
        raise ConfigError(f"scenario.p_min/p_max: expected p_min < p_max on every axis, "
                          f"got {info.p_min} / {info.p_max}")
    p0 = np.asarray(info.initial_positions)
    if np.any(p0 < np.asarray(info.p_min)) or np.any(p0 > np.asarray(info.p_max)):
        k = int(np.argmax(np.any((p0 < info.p_min) | (p0 > info.p_max), axis=1)))
        raise ConfigError(f"scenario.initial_positions[{k}]: impossible start: UAV {k + 1} at "
                          f"{info.initial_positions[k]} lies outside the position box {info.p_min} .. {info.p_max}")
    if info.v_max <= float(np.linalg.norm(info.v_star)):
        raise ConfigError(f"scenario.v_max: expected > |v_star| = {np.linalg.norm(info.v_star):.3g}, got {info.v_max}")
    if s.nmpc.speed_margin >= info.v_max:
        raise ConfigError(f"nmpc.speed_margin: expected < scenario.v_max = {info.v_max}, got {s.nmpc.speed_margin}")
    if s.nmpc.input_delay > s.nmpc.h:  # only the last input sent is pending (faults.predict_through_dead_time)
        raise ConfigError(f"nmpc.input_delay: expected at most one control period nmpc.h = {s.nmpc.h} s (the state is "
                          f"predicted through the one input still pending), got {s.nmpc.input_delay}")
    m = s.model
    if not m.thrust_min < m.g < m.thrust_max:
        raise schema.expected("model.g", f"a hover thrust inside (thrust_min, thrust_max) = ({m.thrust_min:g}, "
                              f"{m.thrust_max:g})", m.g)
    if s.nmpc.h >= 2 * min(m.tau_phi, m.tau_theta):
        raise schema.expected("nmpc.h", f"h < 2 tau = {2 * min(m.tau_phi, m.tau_theta):.4g} s (forward Euler of "
                              "the attitude loop)", s.nmpc.h)
    if s.sim.duration < s.nmpc.h:
        raise ConfigError(f"sim.duration: expected at least one control period ({s.nmpc.h} s), got {s.sim.duration}")
    _stable_drag(s)
    from repro.core import preflight
    from repro.io.bench_rates import seconds_per_uav_step

    preflight.require_feasible_size(s, seconds_per_uav_step(s.solver.backend))
    if s.phases[0].t_start != 0.0:
        raise schema.expected("phases[0].t_start", "0 (the first phase must start at 0)", s.phases[0].t_start)
    for k, ph in enumerate(s.phases):
        where = f"phases[{k}]"
        if k and ph.t_start <= s.phases[k - 1].t_start:
            raise schema.expected(f"{where}.t_start", f"> {s.phases[k - 1].t_start} (phases start in increasing "
                                  "time order)", ph.t_start)
        if len(ph.offsets) != n:
            raise ConfigError(f"{where}.offsets: expected {n} offsets (scenario.n_agents), got {len(ph.offsets)}")
        for e, (src, dst) in enumerate(ph.edges):
            for role, uid in (("src", src), ("dst", dst)):
                if not 1 <= uid <= n:
                    raise schema.expected(f"{where}.edges[{e}]", f"UAV ids in 1..{n}",
                                          found=f"{role} UAV {uid}")
        for line in ph.polylines:
            bad = [u for u in line if not 1 <= u <= n]
            if bad:
                raise schema.expected(f"{where}.polylines", f"UAV ids in 1..{n}", found=f"UAV {bad[0]}")
        # A graph without a spanning tree is valid data (repro check reports it); flying it is refused by
        # repro.core.preflight.divergence_problem unless allow_divergent is given.
    obs = s.obstacles_array()
    if obs.size and np.any(obs[:, 2] <= 0):
        k = int(np.argmax(obs[:, 2] <= 0))
        raise schema.expected(f"scenario.obstacles[{k}][2]", "a cylinder radius > 0", info.obstacles[k][2])
    if problem := preflight.start_problem(p0, s.nmpc.theta, obs, info.r_uav):
        raise ConfigError(f"scenario.initial_positions: impossible start: {problem}")
    f = s.faults
    if f.stop_uav and f.stop_time > s.sim.duration:
        raise schema.expected("faults.stop_time", f"a time <= sim.duration = {s.sim.duration} s", f.stop_time)
    from repro.core import faults

    faults.StopFault.from_scenario(s)  # bad id, or a dropout that leaves no spanning tree
    faults.Gust.from_scenario(s)
    steps = s.nmpc.h / s.plant.dt
    if s.plant.kind == "rotorpy" and abs(steps - round(steps)) > 1e-9:
        raise ConfigError(f"plant.dt: expected a divisor of nmpc.h = {s.nmpc.h} s, got {s.plant.dt}")
    for t in info.snapshot_times:
        if t > s.sim.duration:
            raise schema.expected("scenario.snapshot_times", f"times <= sim.duration = {s.sim.duration} s", t)


def _stable_drag(s: Scenario) -> None:
    """Linear drag -d v must be stable under the integrators: d h < 2 for the NMPC's Euler prediction (and
    the Euler plant), d h / substeps < 2.78 for RK4 (its real-axis stability limit is 2.785)."""
    m, f, h = s.model, s.faults, s.nmpc.h
    d_model = max(m.drag)
    d_plant = d_model * (1 + f.mismatch_drag)
    if d_model * h >= 2.0:
        raise ConfigError(f"model.drag: the NMPC's Euler prediction needs drag x h < 2, got {d_model:g} x {h:g} = "
                          f"{d_model * h:.4g}; use drag < {2.0 / h:.4g} 1/s")
    limit, dt = (2.0, h) if s.sim.plant == "euler" else (2.78, h / s.sim.substeps)
    if d_plant * dt >= limit:
        raise ConfigError(f"model.drag x (1 + faults.mismatch_drag) = {d_plant:g} 1/s: the {s.sim.plant} plant "
                          f"step {dt:g} s needs drag x step < {limit}; lower the drag or raise sim.substeps")


def load_scenario(path: str | Path, overrides: list[str] | dict[str, Any] | None = None,
                  include: list[str | Path] | None = None) -> Scenario:
    """Load, merge (``extends``), override and validate a scenario TOML file.

    Parameters
    ----------
    path : str or Path
        The scenario file.
    overrides : list of ``"a.b=VALUE"`` strings or dict of dotted keys, optional
        Values replacing those of the file (``--set`` on the command line); VALUE is parsed as TOML.
    include : list of paths, optional
        Fragments merged over the file, before ``overrides`` (``--include`` on the command line: a vehicle's
        identified fragment flies any scenario without a new config file).

    Returns
    -------
    Scenario
        The frozen, validated scenario.

    Raises
    ------
    ConfigError
        A missing file, bad TOML, an unknown key or an invalid value, in one line naming the file and key.
    """
    path = Path(path)
    try:
        data = _resolve(path)
        for fragment in _fragments(Path.cwd() / "x", [str(f) for f in include or []], where="--include"):
            data = _merge(data, fragment)
        data = apply_overrides(data, overrides)
    except ConfigError as exc:
        msg = str(exc)
        named = msg.startswith((str(path), str(path.absolute()), repr(str(path)))) or (
            "\0" not in str(path) and msg.startswith(str(path.resolve())))  # resolve() refuses a NUL byte
        raise ConfigError(msg if named else f"{path}: {msg}") from None
    return scenario_from_dict(data, source=str(path))


def scenario_paths(root: str | Path = "configs") -> list[Path]:
    """The paper scenario files, ``configs/scenarios/*.toml``, sorted."""
    return sorted(Path(root, "scenarios").glob("*.toml"))
