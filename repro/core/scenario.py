"""The scenario: what a closed-loop run flies, as frozen dataclasses (pure declarations).

A scenario is eight sections and its formation phases: :class:`ScenarioInfo` (UAVs, start, box, obstacles),
:class:`ModelConfig` (eq. 1), :class:`LawConfig` (eq. 4), :class:`NMPCConfig` (eq. 18), :class:`SolverConfig`,
:class:`SimConfig`, :class:`FaultConfig`, :class:`PlantConfig` and one :class:`Phase` per formation change. Each
field is declared with :func:`repro.core.fields.setting` (type, shape, bounds, a doc with its unit). The dataclasses
hold plain tuples; small helpers convert to numpy for the numerical core. Reading and checking a scenario TOML file
(``extends``, ``--set`` overrides, the cross-field checks) is :mod:`repro.io.config`; this module reads no file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from repro.core.fields import setting as _f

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
    leash: float = _f(0.0, ge=0, le=1e6, doc="anti-windup of the reference model [m]: z_i is kept within this "
                      "distance of UAV i's own measured position, and z_v stops running away from v_i along the "
                      "gap (repro.core.reference.leash); 0 = off, eq. (3) as printed")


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
    pair_margin: float = _f(0.0, ge=0, le=100, doc="added to every semi-axis of the safety ellipsoid in the "
                            "controller only (collision check and reciprocal rows) [m]: a vehicle's tube, two "
                            "vehicles' position mispredictions (`repro identify` derives it); 0 = the paper's")
    speed_margin: float = _f(0.02, ge=0, doc="QP enforces |v| <= v_max - margin [m/s]; 0.02 covers the QP's own "
                             "approximation, a vehicle adds what its model mispredicts (`repro identify` derives it)")
    slack_l1: float = _f(1e4, gt=0, le=1e10, doc="exact-penalty weight per unit of violation [1/m or s/m]")
    slack_l2: float = _f(10.0, ge=0, le=1e10, doc="quadratic weight per unit² of violation")
    slack_scale: float = _f(100.0, ge=1e-6, le=1e6, doc="slack variable = scale x violation: the solver's unit only, "
                            "chosen so that slack costs and multipliers sit beside the tracking cost")
    slack_weights: tuple[float, ...] = _f(
        (1.0, 1.0, 10.0, 1.0), shape=(4,), gt=0, le=1e6,
        doc="relative slack penalty per family (area, speed, obstacle, reciprocal): a static cylinder "
            "outranks a neighbour that avoids too")
    du_diag: tuple[float, ...] = _f((0.0, 0.0, 0.0, 0.0), shape=(4,), ge=0, doc="input-rate weight R_d (diagonal): "
                                    "adds sum_l (u_l - u_(l-1))' R_d (u_l - u_(l-1)) to eq. (18), u_(-1) the input "
                                    "applied last; 0 = the paper's cost")
    input_delay: float = _f(0.0, ge=0, doc="vehicle dead time between a command and its response [s], at most nmpc.h; "
                            "each UAV predicts its own state through it with the input already sent and starts its "
                            "horizon reference as far ahead (0 = none)")


@dataclass(frozen=True)
class SolverConfig:
    """QP backend, OSQP settings and the SQP policy (defaults chosen by measurement, see BENCHMARKS.md)."""

    backend: Literal["osqp", "daqp"] = _f(
        "osqp", doc="sparse QP by OSQP (ADMM), or the input-condensed QP by DAQP (dual active set)")
    eps_abs: float = _f(1e-6, ge=1e-12, le=1.0, doc="OSQP absolute tolerance (1e-5 left 1e-4 m violations on *single*)")
    eps_rel: float = _f(1e-6, ge=1e-12, le=1.0)
    max_iter: int = _f(100, ge=1, le=10**6, doc="OSQP iterations before the fallback takes over (the ADMM tail goes to "
                                     "the exact condensed solve)")
    max_iter_after_fallback: int = _f(40, ge=1, le=10**6, doc="OSQP's budget on the QP after one it left unsolved (a "
                                      "fallback exists; at most max_iter); max_iter again after a solved one (docs/numerics.md)")
    check_dualgap: bool = _f(True, doc="OSQP 1.x: also require a small duality gap to stop")
    polishing: bool = _f(False)
    warm_starting: bool = _f(True)
    check_termination: int = _f(5, ge=1, le=10**6)
    adaptive_rho_interval: int = _f(25, ge=0, le=10**6)
    scaling: int = _f(0, ge=0, le=100, doc="OSQP Ruiz iterations, redone at every matrix update (0: the QP is scaled "
                                          "by construction, docs/numerics.md#solver-settings)")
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
    trace: bool = _f(False, doc="record per step and UAV the controller's obstacle slack and multiplier and its "
                                "linearisation point (run.npz trace_* arrays; no effect on the control)")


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
    airframe: Literal["crazyflie", "crazyflie_brushless", "hummingbird", "px4_sih_quadx"] = _f(
        "crazyflie", doc="rotorpy: which of RotorPy's parameter sets (its Crazyflie 2.x, Crazyflie brushless, "
                         "AscTec Hummingbird, PX4 SIH quadrotor)")
    params: dict[str, float] = _f({}, ge=0, le=1e9, doc="rotorpy: scalar parameters replacing the airframe's, by "
                                  "RotorPy's names (mass [kg], Ixx [kg m^2], tau_m [s], k_eta, rotor_speed_max "
                                  "[rad/s], kp_att, ...); a parameter file is a TOML fragment with a [plant.params] "
                                  "table, included by the config (`include`)")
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

    scenario: ScenarioInfo = _f(doc="the [scenario] table")
    phases: tuple[Phase, ...] = _f(nonempty=True, doc="the [[phases]] tables, in time order")
    model: ModelConfig = _f(ModelConfig())
    law: LawConfig = _f(LawConfig())
    nmpc: NMPCConfig = _f(NMPCConfig())
    solver: SolverConfig = _f(SolverConfig())
    sim: SimConfig = _f(SimConfig())
    faults: FaultConfig = _f(FaultConfig())
    plant: PlantConfig = _f(PlantConfig())
    source: str = _f("", from_file=False, doc="the file it was read from (not part of the configuration)")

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


