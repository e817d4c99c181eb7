"""Seeded whole scenarios: a base scenario with generated start positions, cylinders and formation.

:func:`random_scenario` turns a base :class:`~repro.core.scenario.Scenario` into config *data* (a plain dict) for
:func:`repro.io.config.scenario_from_dict`, so a generated scenario passes the same single validator as a
hand-written file. The pieces are :mod:`repro.experiments.placement` (start positions, obstacle fields) and
:mod:`repro.experiments.formations` (formation shapes, their graphs, slot assignment). Every generator takes a
:class:`numpy.random.Generator` (never the global RNG), so a seed fixes the result.

Numerical core: numpy and scipy; no files, no prints (errors in the wording of :mod:`repro.io.schema`).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
from scipy.spatial import cKDTree

from repro.core import preflight
from repro.errors import ConfigError
from repro.experiments.formations import assign_slots, formation_graph, formation_shape
from repro.experiments.placement import box_positions, check_count, check_positive, line_positions, obstacle_field
from repro.io import schema
from repro.io.bench_rates import seconds_per_uav_step

__all__ = ["random_scenario"]


def _settings(value, default_kind: str | None, where: str) -> dict | None:
    if value is None or value is False:
        return None
    if isinstance(value, str):
        return {"kind": value}
    if isinstance(value, dict):
        out = dict(value)
        if default_kind is not None:
            out.setdefault("kind", default_kind)
        return out
    raise ConfigError(f"{where}: expected a kind name or a table of settings, got {value!r}")


def _call(fn, rng, settings: dict, where: str, **fixed):
    try:
        return fn(rng, **fixed, **settings)
    except TypeError as exc:  # an unknown or missing setting in the generator table
        raise ConfigError(f"{where}: {exc}") from None


def _min_scaled_distance(p: np.ndarray, theta: np.ndarray) -> float:
    """min_ij ||Theta^-1 (p_i - p_j)|| by a KD-tree (pdist's n^2 / 2 distances would not fit for large n)."""
    if p.shape[0] < 2:
        return math.inf
    q = p / theta
    return float(cKDTree(q).query(q, k=2)[0][:, 1].min())


def random_scenario(base, rng: np.random.Generator, *, n: int | None = None, positions=None, obstacles=None,
                    formation=None, fit_box: bool = True) -> dict:
    """Config data (a plain dict) of a randomised variant of ``base``; feed it to ``scenario_from_dict``.

    Parameters
    ----------
    base : repro.core.scenario.Scenario
        What is not generated comes from here (model, law, NMPC, solver, faults, v*, bounds).
    rng : numpy.random.Generator
    n : int, optional
        Number of UAVs (default ``base.n_agents``); a different n needs generated positions and a
        formation (defaults ``"line"`` and ``"ring"``).
    positions : str or dict, optional
        ``"line"`` / ``{kind = "line", min_spacing, length, x, z, y_center, jitter}`` (defaults:
        1.5 m, ``1.25 (n - 1) min_spacing``, and the base line's mean x, z), ``{kind = "jitter", jitter}``
        (the base start, each UAV moved by a uniform horizontal jitter of at most that [m]), ``{kind = "box",
        lo, hi, min_spacing}``, or ``{kind = "formed", x, y, z, jitter}`` (the formation's slots
        with the root at (x, y, z), each moved by a uniform horizontal jitter); None keeps the
        base start positions.
    obstacles : dict or False, optional
        ``{density, x_range, y_range, radius_range, gap}`` for :func:`obstacle_field` (y_range
        defaults to the position box, the inflation to ``scenario.r_uav``); False removes every
        cylinder; None keeps the base's.
    formation : str or dict, optional
        ``"ring"`` or ``{kind, spacing, topology}``: one phase with :func:`formation_shape`,
        :func:`formation_graph` (gamma, h from ``base``) and :func:`assign_slots`; None keeps the
        base phases.
    fit_box : bool
        Grow (never shrink) the position box to hold the start, the formation and the distance
        flown: ``p_max.x >= x_start + |v*| T_end + 6`` (the docs/scenarios.md#timeline rule).

    Raises
    ------
    ConfigError
        When a generator cannot meet its request, or the generated start or formation is already
        in collision (``||Theta^-1 (p_i - p_j)|| <= 1``, or a start inside an inflated cylinder).
    GraphError
        When the generated graph fails Theorem 3.1.
    """
    where = "random_scenario"
    data = json.loads(json.dumps(base.to_dict()))  # a deep copy of plain data
    info = data["scenario"]
    n_new = base.n_agents if n is None else check_count(n, f"{where}: n")
    # refuse an impossible size before generating n positions and a graph (n = 1e6 would hang here)
    preflight.require_feasible_size(dataclasses.replace(base, scenario=dataclasses.replace(base.scenario,
                                                                                            n_agents=n_new)),
                                    seconds_per_uav_step(base.solver.backend))
    theta = np.asarray(base.nmpc.theta, dtype=float)
    pos = _settings(positions, "line", f"{where}: positions")
    form = _settings(formation, None, f"{where}: formation")
    if n_new != base.n_agents:
        pos = pos or {"kind": "line"}
        form = form or {"kind": "ring"}
    notes = []

    formed = None
    if pos is not None and pos.get("kind") == "formed":
        if form is None:
            raise ConfigError(f"{where}: positions.kind = 'formed' starts the UAVs in their formation slots, "
                              "so it needs a formation (formation = {kind = ...})")
        formed, pos = dict(pos), None
        formed.pop("kind")
    if pos is not None:
        pos = dict(pos)
        kind = pos.pop("kind")
        if kind == "line":
            p_base = np.asarray(base.scenario.initial_positions, dtype=float)
            pos.setdefault("min_spacing", 1.5)
            pos.setdefault("length", 1.25 * (n_new - 1) * float(pos["min_spacing"]))
            pos.setdefault("x", float(p_base[:, 0].mean()))
            pos.setdefault("z", float(p_base[:, 2].mean()))
            p0 = _call(line_positions, rng, pos, f"{where}: positions (line)", n=n_new)
        elif kind == "box":
            p0 = _call(box_positions, rng, pos, f"{where}: positions (box)", n=n_new)
        elif kind == "jitter":  # the base start, each UAV moved by a uniform horizontal jitter (a room's take-off)
            if n_new != base.n_agents:
                raise ConfigError(f"{where}: positions.kind = 'jitter' moves the base start, so n must stay "
                                  f"{base.n_agents}, got {n_new}")
            jitter = check_positive(pos.pop("jitter", 0.1), "jitter", f"{where}: positions (jitter)", allow_zero=True)
            if pos:
                raise schema.unknown(f"{where}: positions (jitter)", pos, ("kind", "jitter"))
            p0 = np.asarray(base.scenario.initial_positions, dtype=float).copy()
            p0[:, :2] += rng.uniform(-jitter, jitter, (n_new, 2))  # (checked for collision below)
        else:
            raise ConfigError(f"{where}: positions.kind expected 'line', 'box' or 'jitter', got {kind!r}")
        info["initial_positions"] = p0.tolist()
        info["n_agents"] = n_new
        notes.append(f"{kind} start")

    if form is not None:
        form = dict(form)
        kind = form.pop("kind", "ring")
        topology = form.pop("topology", "broadcast_chain")
        spacing = form.pop("spacing", None)
        if form:
            raise schema.unknown(f"{where}: formation", form, ("kind", "spacing", "topology"))
        f = formation_shape(kind, n_new, spacing)
        edges = formation_graph(kind, n_new, gamma=base.law.gamma, h=base.nmpc.h, topology=topology)
        d_form = _min_scaled_distance(f.offsets, theta)
        if d_form <= 1.0:
            raise ConfigError(f"{where}: the {kind} formation is in collision when formed: min ||Theta^-1 "
                              f"delta*_ij|| = {d_form:.3g} <= 1 with nmpc.theta = {theta.tolist()}; raise "
                              f"spacing")
        if formed is not None:
            jitter = check_positive(formed.pop("jitter", 0.0), "jitter", f"{where}: positions (formed)",
                                    allow_zero=True)
            anchor = np.array([float(formed.pop(k, d)) for k, d in (("x", 0.0), ("y", 0.0), ("z", 1.5))])
            if formed:
                raise schema.unknown(f"{where}: positions (formed)", formed, ("x", "y", "z", "jitter"))
            p_formed = anchor + f.offsets - f.offsets[f.root]
            p_formed[:, :2] += rng.uniform(-jitter, jitter, (n_new, 2))
            info["initial_positions"] = p_formed.tolist()
            info["n_agents"] = n_new
            notes.append("formed start")
    p0 = np.asarray(info["initial_positions"], dtype=float)
    if _min_scaled_distance(p0, theta) <= 1.0:
        raise ConfigError(f"{where}: the start positions are already in collision: min ||Theta^-1 (p_i - "
                          f"p_j)|| = {_min_scaled_distance(p0, theta):.3g} <= 1; raise min_spacing (or lower "
                          f"the jitter)")
    if p0.shape[0] != n_new:
        raise ConfigError(f"{where}: {p0.shape[0]} start positions for n = {n_new} UAVs; generate positions "
                          f"too")

    if form is not None:
        # a formed start is already in slot order; otherwise assign the slots from the start positions
        slot = np.arange(n_new) if formed is not None else assign_slots(p0, f)
        uav_of_slot = np.argsort(slot)
        offsets = f.offsets[slot] - f.offsets[f.root]
        data["phases"] = [{
            "name": kind,
            "t_start": 0.0,
            "offsets": offsets.tolist(),
            "edges": [[int(uav_of_slot[a - 1]) + 1, int(uav_of_slot[b - 1]) + 1] for a, b in edges],
            "polylines": [[int(uav_of_slot[k]) + 1 for k in line] for line in f.polylines],
        }]
        info["snapshot_times"] = [t for t in info["snapshot_times"] if t <= base.sim.duration]
        notes.append(f"{kind} formation ({topology})")

    if fit_box:
        lo, hi = np.asarray(info["p_min"], dtype=float), np.asarray(info["p_max"], dtype=float)
        extent = np.max([np.abs(np.asarray(ph["offsets"], dtype=float)).max(axis=0) for ph in data["phases"]],
                        axis=0)
        root_like = p0.mean(axis=0)
        v = np.asarray(info["v_star"], dtype=float)
        travel = v * base.sim.duration
        need_lo = np.minimum(p0.min(axis=0), root_like + np.minimum(travel, 0) - extent) - 1.0
        need_hi = np.maximum(p0.max(axis=0), root_like + np.maximum(travel, 0) + extent) + 1.0
        need_hi[0] = max(need_hi[0], root_like[0] + abs(v[0]) * base.sim.duration + 6.0)
        lo[:2], hi[:2] = np.minimum(lo[:2], need_lo[:2]), np.maximum(hi[:2], need_hi[:2])
        info["p_min"], info["p_max"] = lo.tolist(), hi.tolist()

    obs_settings = obstacles
    if obs_settings is False:
        info["obstacles"] = []
        notes.append("no obstacles")
    elif obs_settings is not None:
        if not isinstance(obs_settings, dict):
            raise ConfigError(f"{where}: obstacles expected a table of obstacle_field settings or false, got "
                              f"{obs_settings!r}")
        o = dict(obs_settings)
        o.setdefault("y_range", [info["p_min"][1], info["p_max"][1]])
        o.setdefault("inflation", float(base.scenario.r_uav))
        field = _call(obstacle_field, rng, o, f"{where}: obstacles")
        info["obstacles"] = field.tolist()
        notes.append(f"{field.shape[0]} random cylinders")
    obs = np.asarray(info["obstacles"], dtype=float).reshape(-1, 3)
    if obs.size:
        d = (np.linalg.norm(p0[:, None, :2] - obs[None, :, :2], axis=-1) - obs[None, :, 2]
             - float(info["r_uav"]))
        if d.min() <= 0:
            i, m = np.unravel_index(int(np.argmin(d)), d.shape)
            raise ConfigError(f"{where}: UAV {i + 1} starts inside inflated cylinder {m + 1} "
                              f"({obs[m].tolist()}); start the obstacle field further ahead")
    if notes:
        info["description"] = (info.get("description", "") + " [generated: " + ", ".join(notes) + "]").strip()
    return data
