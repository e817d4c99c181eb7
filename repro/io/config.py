"""Scenario configuration: TOML files -> frozen, validated dataclasses.

This is the only place where configuration is validated. A scenario file may start with
``extends = "other.toml"`` (relative to the file); tables are merged key by key, the extending
file winning. Unknown keys, wrong types, out-of-range values and inconsistent sizes raise
:class:`~repro.errors.ConfigError` naming the file, the key path and what was expected.

The dataclasses hold plain tuples; :meth:`Scenario.arrays` style helpers convert to numpy for the
numerical core, which never sees TOML.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from repro.errors import ConfigError
from repro.io.paths import input_file


def _f(default=dataclasses.MISSING, *, shape=None, gt=None, ge=None, lt=None, le=None, doc=""):
    """A dataclass field with validation metadata (shape of nested lists, bounds on every entry)."""
    meta = {"shape": shape, "gt": gt, "ge": ge, "lt": lt, "le": le, "doc": doc}
    if default is dataclasses.MISSING:
        return field(metadata=meta)
    if isinstance(default, list | tuple):
        return field(default=_freeze(default), metadata=meta)
    return field(default=default, metadata=meta)


def _freeze(value):
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    return value


MAX_COORD_M = 1e6
"""Largest magnitude of a position, offset, box corner, cylinder or sensing radius [m]: 1000 km, far beyond any
flight, small enough that squared distances stay finite."""

# --------------------------------------------------------------------------------------------------
# Sections


@dataclass(frozen=True)
class ModelConfig:
    """Quadrotor model, Table I of the paper (eq. 1)."""

    tau_phi: float = _f(0.116, ge=1e-3, le=100, doc="roll time constant [s]")
    tau_theta: float = _f(0.116, ge=1e-3, le=100, doc="pitch time constant [s]")
    k_phi: float = _f(1.0, ge=0.01, le=100, doc="roll gain [-]")
    k_theta: float = _f(1.0, ge=0.01, le=100, doc="pitch gain [-]")
    drag: tuple[float, ...] = _f((0.1, 0.1, 0.2), shape=(3,), ge=0, doc="linear drag d_x, d_y, d_z [1/s]")
    g: float = _f(9.81, gt=0, doc="gravity [m/s^2]")
    thrust_min: float = _f(5.0, ge=0, doc="min mass-normalised thrust [m/s^2]")
    thrust_max: float = _f(15.0, gt=0, doc="max mass-normalised thrust [m/s^2]")
    angle_max: float = _f(0.4, gt=0, lt=math.pi / 2, doc="|phi_ref|, |theta_ref| bound [rad]")
    yaw_rate_max: float = _f(0.1, gt=0, doc="|psi_rate| bound [rad/s]")

    def params(self):
        """The :class:`repro.core.dynamics.QuadrotorParams` of this model."""
        from repro.core.dynamics import QuadrotorParams

        return QuadrotorParams(**dataclasses.asdict(self))


@dataclass(frozen=True)
class LawConfig:
    """Consensus formation law driving the reference model (eq. 4, docs/model.md#law)."""

    gamma: float = _f(2.0, gt=0, le=1e6, doc="velocity damping gain gamma [1/s]")
    law: Literal["corrected", "printed"] = _f("corrected", doc="E5: corrected sign (default) or as printed")
    source: Literal["measured", "reference"] = _f(
        "measured", doc="A3: u_f from measured p, v (paper) or from the reference states z, z_v (ablation)"
    )


@dataclass(frozen=True)
class NMPCConfig:
    """The tracking NMPC of each UAV (eq. 18)."""

    h: float = _f(0.05, gt=0, doc="control period [s]")
    horizon: int = _f(10, ge=1, le=200, doc="prediction horizon N [steps]; at most 200 (13 N QP variables per UAV)")
    m_r: int = _f(2, ge=0, doc="error-ball saturation step M_r")
    q_diag: tuple[float, ...] = _f(
        (100, 100, 300, 100, 100, 100, 10, 10, 10), shape=(9,), ge=0, le=1e8, doc="state weight Q (diagonal)"
    )
    qu_diag: tuple[float, ...] = _f((1, 1, 1, 1), shape=(4,), ge=1e-6, le=1e8, doc="input weight Q_u (diagonal)")
    theta: tuple[float, ...] = _f((0.6, 0.6, 0.72), shape=(3,), ge=0.01, le=100, doc="safety ellipsoid semi-axes [m]")
    thrust_ref: Literal["g", "flat"] = _f("g", doc="A4: thrust reference g (paper) or flat T_r")
    reciprocal_mode: Literal["first", "all", "horizon"] = _f(
        "first", doc="A6: first flagged step (paper), all flagged steps, or every step of the horizon")
    check_margin: float = _f(0.0, ge=0, lt=1, doc="flag a step when c_l < 1 + margin (collision check only)")
    sensing_radius: float = _f(6.0, gt=0, le=MAX_COORD_M, doc="other UAVs within this range are avoided [m]")
    obstacle_sensing_radius: float = _f(6.0, gt=0, le=MAX_COORD_M, doc="cylinders within this horizontal range [m]")
    obstacle_margin: float = _f(0.03, ge=0, le=100, doc="extra radius in the obstacle constraint only [m]")
    speed_margin: float = _f(0.02, ge=0, doc="QP enforces |v| <= v_max - margin [m/s]")
    slack_l1: float = _f(1e4, gt=0, le=1e10, doc="exact-penalty weight per unit of violation [1/m or s/m]")
    slack_l2: float = _f(10.0, ge=0, le=1e10, doc="quadratic weight per unit² of violation")
    slack_scale: float = _f(100.0, ge=1e-6, le=1e6, doc="slack variable = scale x violation: the solver's unit only, "
                            "chosen so that slack costs and multipliers sit beside the tracking cost")
    slack_weights: tuple[float, ...] = _f(
        (1.0, 1.0, 10.0, 1.0), shape=(4,), gt=0, le=1e6,
        doc="relative slack penalty per family (area, speed, obstacle, reciprocal): a static cylinder "
            "outranks a neighbour that avoids too")
    du_diag: tuple[float, ...] = _f((0.0, 0.0, 0.0, 0.0), shape=(4,), ge=0, doc="input-rate weight R_d (diagonal): adds "
                                    "sum_l (u_l - u_(l-1))' R_d (u_l - u_(l-1)) to eq. (18), u_(-1) the input applied "
                                    "last; 0 = the paper's cost")
    input_delay: float = _f(0.0, ge=0, doc="vehicle dead time between a command and its response [s]; each UAV "
                            "predicts its own state through it with the inputs already sent (0 = none)")


@dataclass(frozen=True)
class SolverConfig:
    """QP backend, OSQP settings and the SQP policy (defaults chosen by measurement, see BENCHMARKS.md)."""

    backend: Literal["osqp", "daqp"] = _f(
        "osqp", doc="sparse QP by OSQP (ADMM), or the input-condensed QP by DAQP (dual active set)")
    eps_abs: float = _f(1e-6, ge=1e-12, le=1.0, doc="OSQP absolute tolerance (1e-5 left 1e-4 m violations on *single*)")
    eps_rel: float = _f(1e-6, ge=1e-12, le=1.0)
    max_iter: int = _f(100, ge=1, le=10**6, doc="OSQP iterations before the fallback takes over (the ADMM tail goes to "
                                     "the exact condensed solve)")
    check_dualgap: bool = _f(True, doc="OSQP 1.x: also require a small duality gap to stop")
    polishing: bool = _f(False)
    warm_starting: bool = _f(True)
    check_termination: int = _f(5, ge=1, le=10**6)
    adaptive_rho_interval: int = _f(25, ge=0, le=10**6)
    scaling: int = _f(2, ge=0, le=100)
    rho: float = _f(0.1, ge=1e-6, le=1e6)
    sigma: float = _f(1e-6, ge=1e-12, le=1.0)
    mode: Literal["rti", "sqp"] = _f("rti", doc="one QP per step (rti) or iterate to convergence (sqp)")
    sqp_max_iter: int = _f(30, ge=1, le=1000)
    sqp_tol: float = _f(1e-6, ge=1e-14, le=1.0, doc="SQP stops when max |step| < tol")
    on_failure: Literal["hold_last", "raise"] = _f("hold_last", doc="policy for a failed QP")
    fallback: Literal["daqp", "clarabel", "none"] = _f(
        "daqp", doc="solver of a QP that OSQP leaves unsolved after max_iter: the condensed QP by DAQP, "
                    "or the sparse QP by Clarabel (interior point)")


@dataclass(frozen=True)
class SimConfig:
    """Closed-loop simulation settings."""

    duration: float = _f(40.0, gt=0, doc="simulated time [s]")
    plant: Literal["rk4", "euler"] = _f("rk4", doc="RK4 with ZOH (default) or the paper's Euler model")
    substeps: int = _f(5, ge=1, le=1000, doc="RK4 sub-steps per control period")
    batched: bool = _f(True, doc="vectorised linearisation of all UAVs (same controls as per-UAV)")


@dataclass(frozen=True)
class FaultConfig:
    """Fault and realism hooks; all off in the paper scenarios."""

    position_noise_std: float = _f(0.0, ge=0, le=100, doc="measurement noise on p [m]")
    velocity_noise_std: float = _f(0.0, ge=0, le=100, doc="measurement noise on v [m/s]")
    delay_steps: int = _f(0, ge=0, le=10**4, doc="measurement delay [control steps]")
    drop_probability: float = _f(0.0, ge=0, le=1, doc="probability a neighbour measurement is lost (the UAV "
                                 "keeps its last estimate and ages it by constant-velocity prediction)")
    delay_compensation: bool = _f(False, doc="predict delayed measurements forward: own state by the model with "
                                  "the inputs applied since, others by constant velocity")
    mismatch_tau: float = _f(0.0, gt=-1, le=100, doc="plant tau = model tau x (1 + mismatch)")
    mismatch_k: float = _f(0.0, gt=-1, le=100, doc="plant K = model K x (1 + mismatch)")
    mismatch_drag: float = _f(0.0, gt=-1, le=100, doc="plant drag = model drag x (1 + mismatch)")
    stop_uav: int = _f(0, ge=0, doc="UAV (1-based id) that fails at stop_time; 0 = none")
    stop_time: float = _f(0.0, ge=0, doc="time the UAV fails [s]")
    stop_mode: Literal["hover", "dropout"] = _f(
        "hover", doc="hover: hover-hold where it failed, still heard by its graph neighbours; dropout: frozen in "
                     "place and removed from the formation graph; both stay visible to the others' sensing")
    gust_start: float = _f(0.0, ge=0, doc="start of the 1 - cos wind gust [s]")
    gust_duration: float = _f(0.0, ge=0, doc="gust duration [s]; 0 = no gust")
    gust_accel: tuple[float, ...] = _f((0.0, 0.0, 0.0), shape=(3,), ge=-1e7, le=1e7,
                                       doc="peak additive acceleration on every UAV [m/s^2]")
    wind_velocity: tuple[float, ...] = _f((0.0, 0.0, 0.0), shape=(3,), doc="mean wind in the world frame [m/s]; the "
                                          "plant's drag acts on the air-relative velocity")
    wind_gust_std: tuple[float, ...] = _f((0.0, 0.0, 0.0), shape=(3,), ge=0, doc="standard deviation of the "
                                          "Dryden-type turbulence per world axis [m/s]; 0 = none")
    wind_gust_time: float = _f(1.0, gt=0, doc="correlation time L/V of the turbulence [s]")


@dataclass(frozen=True)
class PlantConfig:
    """The vehicles the closed loop flies (:func:`repro.sim.simulate.make_plant`)."""

    kind: Literal["model", "rotorpy"] = _f(
        "model", doc="model: the toolkit's eq. (1) (sim.plant, faults.mismatch_*); rotorpy: RotorPy's Crazyflie "
                     "(motor dynamics, aerodynamics, its attitude loop; needs the [vehicle] extra)")
    aero: bool = _f(True, doc="rotorpy: rotor drag and induced inflow on")
    dt: float = _f(0.01, gt=0, doc="rotorpy: native integration step [s]; must divide nmpc.h")


@dataclass(frozen=True)
class Phase:
    """One formation phase: offsets and graph, active from ``t_start`` (docs/scenarios.md#topologies)."""

    name: str = _f()
    offsets: tuple[tuple[float, ...], ...] = _f(shape=(-1, 3), ge=-MAX_COORD_M, le=MAX_COORD_M,
                                                doc="delta_i relative to the root [m]")
    edges: tuple[tuple[int, ...], ...] = _f(shape=(-1, 2), ge=1, doc="(src, dst): dst receives from src")
    t_start: float = _f(0.0, ge=0, doc="start time [s]")
    polylines: tuple[tuple[int, ...], ...] = _f((), doc="UAV ids along the drawn letter strokes")

    def adjacency(self, n: int) -> np.ndarray:
        """(n, n) adjacency with a[dst-1, src-1] = 1."""
        from repro.core.topology import Digraph

        return Digraph.from_edges(n, self.edges).adjacency

    def offsets_array(self) -> np.ndarray:
        return np.asarray(self.offsets, dtype=float)


@dataclass(frozen=True)
class ScenarioInfo:
    """What is being flown: UAVs, start, bounds, obstacles."""

    name: str = _f()
    n_agents: int = _f(ge=1)
    initial_positions: tuple[tuple[float, ...], ...] = _f(shape=(-1, 3), ge=-MAX_COORD_M, le=MAX_COORD_M,
                                                          doc="p_i(0) [m]")
    v_star: tuple[float, ...] = _f(shape=(3,), ge=-100, le=100, doc="desired group velocity [m/s]")
    v_max: float = _f(gt=0, le=100, doc="speed limit [m/s]")
    p_min: tuple[float, ...] = _f(shape=(3,), ge=-MAX_COORD_M, le=MAX_COORD_M, doc="position box lower corner [m]")
    p_max: tuple[float, ...] = _f(shape=(3,), ge=-MAX_COORD_M, le=MAX_COORD_M, doc="position box upper corner [m]")
    description: str = _f("")
    seed: int = _f(0, ge=0)
    r_uav: float = _f(0.30, ge=0, le=100, doc="UAV radius added to cylinder radii (A7) [m]")
    obstacles: tuple[tuple[float, ...], ...] = _f((), shape=(-1, 3), ge=-MAX_COORD_M, le=MAX_COORD_M,
                                                  doc="cylinders (x, y, R_cyl) [m]")
    snapshot_times: tuple[float, ...] = _f((), ge=0, doc="times to draw formation snapshots [s]")


@dataclass(frozen=True)
class Scenario:
    """A fully resolved, validated scenario."""

    scenario: ScenarioInfo
    phases: tuple[Phase, ...]
    model: ModelConfig = ModelConfig()
    law: LawConfig = LawConfig()
    nmpc: NMPCConfig = NMPCConfig()
    solver: SolverConfig = SolverConfig()
    sim: SimConfig = SimConfig()
    faults: FaultConfig = FaultConfig()
    plant: PlantConfig = PlantConfig()
    source: str = ""

    # convenience accessors used throughout
    @property
    def name(self) -> str:
        return self.scenario.name

    @property
    def n_agents(self) -> int:
        return self.scenario.n_agents

    def phase_at(self, t: float) -> int:
        """Index of the phase active at time ``t`` [s]."""
        starts = [p.t_start for p in self.phases]
        return int(np.searchsorted(starts, t + 1e-9, side="right") - 1)

    def obstacles_array(self) -> np.ndarray:
        """(m, 3) rows (x, y, R_cyl)."""
        return np.asarray(self.scenario.obstacles, dtype=float).reshape(-1, 3)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (lists, numbers, strings): what a run directory records."""
        d = dataclasses.asdict(self)
        d.pop("source")
        return _thaw(d)

    def digest(self) -> str:
        """Stable hash of the resolved configuration (the key of a run's results)."""
        blob = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _thaw(value):
    if isinstance(value, dict):
        return {k: _thaw(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_thaw(v) for v in value]
    return value


_SECTIONS = {
    "scenario": ScenarioInfo,
    "model": ModelConfig,
    "law": LawConfig,
    "nmpc": NMPCConfig,
    "solver": SolverConfig,
    "sim": SimConfig,
    "faults": FaultConfig,
    "plant": PlantConfig,
}

# --------------------------------------------------------------------------------------------------
# Generic typed building


def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    return getattr(tp, "__name__", str(tp))


def _scalar(value, tp, where: str):
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if typing.get_origin(tp) is Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(f"{where}: expected {_type_name(tp)}, got {value!r}")
        return value
    raise TypeError(f"unsupported config type {tp}")  # a programming error, not user input


def _leaf_type(tp):
    while typing.get_origin(tp) is tuple:
        tp = typing.get_args(tp)[0]
    return tp


def _nested(value, tp, shape, where: str):
    """Validate a (nested) list against ``shape`` (-1 = any length); entries of type ``tp``."""
    if not shape:
        return _scalar(value, tp, where)
    if not isinstance(value, list | tuple):
        raise ConfigError(f"{where}: expected a list, got {value!r}")
    n = shape[0]
    if n != -1 and len(value) != n:
        raise ConfigError(f"{where}: expected {n} entries, got {len(value)}")
    return tuple(_nested(v, tp, shape[1:], f"{where}[{k}]") for k, v in enumerate(value))


def _bounds(value, meta, where: str):
    if not any(meta.get(k) is not None for k in ("gt", "ge", "lt", "le")):
        return
    flat = list(_flatten(value))  # the values as written (ints stay ints in the message)
    for key, ok, text in (
        ("gt", lambda x, b: x > b, ">"),
        ("ge", lambda x, b: x >= b, ">="),
        ("lt", lambda x, b: x < b, "<"),
        ("le", lambda x, b: x <= b, "<="),
    ):
        bound = meta.get(key)
        if bound is not None:
            bad = [x for x in flat if not ok(x, bound)]
            if bad:
                raise ConfigError(f"{where}: expected every value {text} {bound}, got {bad[0]!r}")


def _flatten(value):
    if isinstance(value, tuple):
        for v in value:
            yield from _flatten(v)
    else:
        yield value


def _build(cls, table: dict, where: str):
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table, got {table!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    if extra := sorted(set(table) - set(fields)):
        raise ConfigError(f"{where}: unknown keys {extra}; allowed: {sorted(fields)}")
    kwargs = {}
    for name, f in fields.items():
        key = f"{where}.{name}" if where else name
        if name not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{key}: required key is missing")
            continue
        tp = hints[name]
        shape = f.metadata.get("shape")
        if typing.get_origin(tp) is tuple:
            if shape is None:  # ragged nested tuple (polylines)
                shape = (-1,) * _depth(tp)
                value = _ragged(table[name], _leaf_type(tp), len(shape), key)
            else:
                value = _nested(table[name], _leaf_type(tp), shape, key)
        else:
            value = _scalar(table[name], tp, key)
        _bounds(value, f.metadata, key)
        kwargs[name] = value
    return cls(**kwargs)


def _depth(tp) -> int:
    d = 0
    while typing.get_origin(tp) is tuple:
        tp = typing.get_args(tp)[0]
        d += 1
    return d


def _ragged(value, tp, depth: int, where: str):
    if depth == 0:
        return _scalar(value, tp, where)
    if not isinstance(value, list | tuple):
        raise ConfigError(f"{where}: expected a list, got {value!r}")
    return tuple(_ragged(v, tp, depth - 1, f"{where}[{k}]") for k, v in enumerate(value))


# --------------------------------------------------------------------------------------------------
# Loading


#: a scenario file is a few kB; this refuses a wrong file (a log, an image) before reading it
MAX_CONFIG_BYTES = 10_000_000
#: tables and arrays nest a few levels in any real config; deeper is corrupt or hostile input
MAX_CONFIG_DEPTH = 32
#: longest ``extends`` chain followed (a real one is 2-3 files long)
MAX_EXTENDS = 32


def _depth_exceeds(value, limit: int) -> bool:
    """Whether tables/arrays nest deeper than ``limit`` (iterative: no recursion on hostile input)."""
    stack = [(value, 0)]
    while stack:
        v, d = stack.pop()
        if d > limit:
            return True
        if isinstance(v, dict):
            stack.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            stack.extend((x, d + 1) for x in v)
    return False


def read_toml(path: str | Path, what: str = "config file") -> dict:
    """Parse a TOML file (data only: never executed); ConfigError naming the file if missing or invalid.

    One line for every way a file can be wrong: missing, a directory or device, too large, not
    UTF-8, not TOML, or nested deeper than :data:`MAX_CONFIG_DEPTH` levels.
    """
    path = input_file(path, what, max_bytes=MAX_CONFIG_BYTES)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(f"{path}:{line}: expected UTF-8 text, got the byte {raw[exc.start]:#04x}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        data = None
    if data is None or _depth_exceeds(data, MAX_CONFIG_DEPTH):
        raise ConfigError(f"{path}: expected tables and arrays nested at most {MAX_CONFIG_DEPTH} levels deep, "
                          "got deeper nesting")
    return data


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
        chain.append((path, data))
        if parent is None:
            break
        if not isinstance(parent, str):
            raise ConfigError(f"{path}: extends: expected a file name (string), got {parent!r}")
        target = path.parent / parent
        if "\0" in parent or not target.is_file():
            raise ConfigError(f"{path}: extends = {parent!r}: {target} not found")
        path = target.resolve()
    merged: dict = {}
    for _, data in reversed(chain):
        merged = _merge(merged, data)
    return merged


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
                raise ConfigError(f"override {'.'.join(keys)}: {k} is not a table")
        node[keys[-1]] = value
    return data


def scenario_from_dict(data: dict, source: str = "<dict>") -> Scenario:
    """Build and validate a :class:`Scenario` from plain data (the merged TOML tables)."""
    try:
        return _scenario_from_dict(data, source)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def _scenario_from_dict(data: dict, source: str) -> Scenario:
    data = dict(data)
    allowed = set(_SECTIONS) | {"phases"}
    if extra := sorted(set(data) - allowed):
        raise ConfigError(f"unknown top-level keys {extra}; allowed: {sorted(allowed | {'extends'})}")
    sections = {name: _build(cls, data.get(name, {}), name) for name, cls in _SECTIONS.items() if name != "scenario"}
    if "scenario" not in data:
        raise ConfigError("scenario: required table is missing")
    info = _build(ScenarioInfo, data["scenario"], "scenario")
    raw_phases = data.get("phases")
    if not isinstance(raw_phases, list) or not raw_phases:
        raise ConfigError("phases: expected at least one [[phases]] table")
    phases = tuple(_build(Phase, p, f"phases[{k}]") for k, p in enumerate(raw_phases))
    scenario = Scenario(scenario=info, phases=phases, source=source, **sections)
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
    m = s.model
    if not m.thrust_min < m.g < m.thrust_max:
        raise ConfigError(f"model: hover thrust g = {m.g} must lie inside [thrust_min, thrust_max] = "
                          f"[{m.thrust_min}, {m.thrust_max}]")
    if s.nmpc.h >= 2 * min(m.tau_phi, m.tau_theta):
        raise ConfigError(f"nmpc.h: forward Euler of the attitude loop needs h < 2 tau = "
                          f"{2 * min(m.tau_phi, m.tau_theta):.4g} s, got {s.nmpc.h}")
    if s.sim.duration < s.nmpc.h:
        raise ConfigError(f"sim.duration: expected at least one control period ({s.nmpc.h} s), got {s.sim.duration}")
    _stable_drag(s)
    from repro.core import preflight

    preflight.require_feasible_size(s)
    if s.phases[0].t_start != 0.0:
        raise ConfigError(f"phases[0].t_start: the first phase must start at 0, got {s.phases[0].t_start}")
    for k, ph in enumerate(s.phases):
        where = f"phases[{k}]"
        if k and ph.t_start <= s.phases[k - 1].t_start:
            raise ConfigError(f"{where}.t_start: phases must start in increasing time order, got {ph.t_start} "
                              f"after {s.phases[k - 1].t_start}")
        if len(ph.offsets) != n:
            raise ConfigError(f"{where}.offsets: expected {n} offsets (scenario.n_agents), got {len(ph.offsets)}")
        for e, (src, dst) in enumerate(ph.edges):
            for role, uid in (("src", src), ("dst", dst)):
                if not 1 <= uid <= n:
                    raise ConfigError(f"{where}.edges[{e}]: {role} UAV {uid} does not exist; ids are 1..{n}")
        for line in ph.polylines:
            bad = [u for u in line if not 1 <= u <= n]
            if bad:
                raise ConfigError(f"{where}.polylines: UAV {bad[0]} does not exist; ids are 1..{n}")
        # A graph without a spanning tree is valid data (repro check reports it); flying it is refused by
        # repro.core.preflight.divergence_problem unless allow_divergent is given.
    obs = s.obstacles_array()
    if obs.size and np.any(obs[:, 2] <= 0):
        raise ConfigError("scenario.obstacles: expected every cylinder radius > 0")
    if problem := preflight.start_problem(p0, s.nmpc.theta, obs, info.r_uav):
        raise ConfigError(f"scenario.initial_positions: impossible start: {problem}")
    f = s.faults
    if f.stop_uav and f.stop_time > s.sim.duration:
        raise ConfigError(f"faults.stop_time: {f.stop_time} s is after the end of the run ({s.sim.duration} s)")
    from repro.core import faults

    faults.StopFault.from_scenario(s)  # bad id, or a dropout that leaves no spanning tree
    faults.Gust.from_scenario(s)
    steps = s.nmpc.h / s.plant.dt
    if s.plant.kind == "rotorpy" and abs(steps - round(steps)) > 1e-9:
        raise ConfigError(f"plant.dt: expected a divisor of nmpc.h = {s.nmpc.h} s, got {s.plant.dt}")
    for t in info.snapshot_times:
        if t > s.sim.duration:
            raise ConfigError(f"scenario.snapshot_times: {t} s is after the end of the run ({s.sim.duration} s)")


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


def load_scenario(path: str | Path, overrides: list[str] | dict[str, Any] | None = None) -> Scenario:
    """Load, merge (``extends``), override and validate a scenario TOML file.

    Parameters
    ----------
    path : str or Path
        The scenario file.
    overrides : list of ``"a.b=VALUE"`` strings or dict of dotted keys, optional
        Values replacing those of the file (``--set`` on the command line); VALUE is parsed as TOML.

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
        data = apply_overrides(_resolve(path), overrides)
    except ConfigError as exc:
        msg = str(exc)
        named = msg.startswith((str(path), str(path.absolute()), repr(str(path)))) or (
            "\0" not in str(path) and msg.startswith(str(path.resolve())))  # resolve() refuses a NUL byte
        raise ConfigError(msg if named else f"{path}: {msg}") from None
    return scenario_from_dict(data, source=str(path))


def scenario_paths(root: str | Path = "configs") -> list[Path]:
    """The paper scenario files, ``configs/scenarios/*.toml``, sorted."""
    return sorted(Path(root, "scenarios").glob("*.toml"))
