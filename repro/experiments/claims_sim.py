"""Claims C6-C16 and C20 (docs/claims.md) and erratum E15, evaluated on saved closed-loop runs.

The runs are read from ``ctx.results_root/<name>`` (written by ``make figures``): ``hexagon``,
``letters``, ``crossing_first`` and ``crossing_all``. A missing run gives ``holds = None`` with a
note saying which run to make; evaluators never simulate.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from repro.core import analysis, ellipsoid, flatness
from repro.core.dynamics import QuadrotorParams, f
from repro.errors import DataFormatError
from repro.experiments.claims import ClaimContext, ClaimResult, _result, claim
from repro.experiments.errata import erratum_demo
from repro.io.config import scenario_from_dict

PAPER_RUNS = ("hexagon", "letters")
VEHICLE_RUNS = PAPER_RUNS + ("hardware",)
"""The vehicle table (``<results>/vehicle``, ``make vehicle``) adds the hardware scenario: the paper's real flight."""


def _runs(ctx: ClaimContext) -> tuple[str, ...]:
    return VEHICLE_RUNS if Path(ctx.results_root).name == "vehicle" else PAPER_RUNS


def _load(ctx: ClaimContext, name: str):
    """(Scenario, SimResult, RunMetrics) of saved run ``name``, cached on the context; None if absent."""
    key = ("run", name)
    if key not in ctx._cache:
        from repro.io.results import load_run

        try:
            res, meta = load_run(Path(ctx.results_root) / name)
        except DataFormatError:
            ctx._cache[key] = None
        else:
            s = scenario_from_dict(meta["config"], source=f"{ctx.results_root}/{name}/meta.json")
            ctx._cache[key] = (s, res, analysis.run_metrics(s, res.t, res.x, res.z, res.z_v, res.phase))
    return ctx._cache[key]


def _missing(ctx: ClaimContext, claim_id: str, names) -> ClaimResult | None:
    absent = [n for n in names if _load(ctx, n) is None]
    if not absent:
        return None
    spec = ctx.spec(claim_id)
    return ClaimResult(spec.id, spec.where, spec.statement, spec.statement,
                       f"not evaluated yet (needs the saved runs {absent} under {ctx.results_root}: "
                       f"run `make {'vehicle' if Path(ctx.results_root).name == 'vehicle' else 'figures'}`)", None)


def _phase_ends(s, t):
    """Indices of the last sample before each phase switch, and of the final sample."""
    ends = [int(np.searchsorted(t, ph.t_start - 1e-9)) - 1 for ph in s.phases[1:]]
    return ends + [len(t) - 1]


@claim("C6")
def _c6(ctx):
    if (miss := _missing(ctx, "C6", _runs(ctx))) is not None:
        return miss
    vals = {n: (float(m.min_dij.min()), float(m.t[np.argmin(m.min_dij)])) for n in _runs(ctx)
            for _, _, m in [_load(ctx, n)]}
    text = "; ".join(f"{n}: min d_ij = {v:.3f} at t = {t:.2f} s" for n, (v, t) in vals.items())
    ablation = _load(ctx, "letters_first")
    if ablation is not None:  # the letters run flown with the paper's own first-collision check
        m = ablation[2]
        text += (f" (letters uses reciprocal_mode = \"all\"; with the paper's \"first\" mode: min d_ij = "
                 f"{m.min_dij.min():.3f} at t = {m.t[np.argmin(m.min_dij)]:.2f} s)")
    return _result(ctx, "C6", "min_ij d_ij(t) > 1 for all t (fig:safe_distance upper)", text,
                   all(v > 1.0 for v, _ in vals.values()), **{n: v for n, (v, _) in vals.items()})


@claim("C7")
def _c7(ctx):
    if (miss := _missing(ctx, "C7", _runs(ctx))) is not None:
        return miss
    parts, ok = [], True
    for n in _runs(ctx):
        s, _, m = _load(ctx, n)
        ok &= bool(m.min_dim.min() > 0.0)
        parts.append(f"{n}: min d_im = {m.min_dim.min():+.4f} m (physical clearance {m.min_clearance.min():.3f} m, "
                     f"r_UAV = {s.scenario.r_uav} m)")
    return _result(ctx, "C7", "min_im d_im(t) > 0 for all t (fig:safe_distance lower)", "; ".join(parts), ok)


def _avoid_window(s, m, margin: float = 1.5):
    """Samples where some UAV is within ``margin`` m of an inflated cylinder surface."""
    return m.min_dim < margin


@claim("C8")
def _c8(ctx):
    if (miss := _missing(ctx, "C8", PAPER_RUNS)) is not None:
        return miss
    s, _, m = _load(ctx, "hexagon")
    win = _avoid_window(s, m)
    max_win = float(m.eps_f[win].max()) if win.any() else float("nan")
    hex_end = float(m.eps_f_per_edge[-1])
    ok_hex = hex_end < 0.05 and m.eps_f[-1] < 0.1 * max_win
    s2, _, m2 = _load(ctx, "letters")
    ends = _phase_ends(s2, m2.t)
    per_phase = [float(m2.eps_f_per_edge[k]) for k in ends]
    ok_let = all(v < 0.15 for v in per_phase[:-1]) and per_phase[-1] < 0.05
    names = [ph.name for ph in s2.phases]
    text = (f"hexagon: eps_f/|E| at end {hex_end:.4f} m, eps_f end/max in avoidance {m.eps_f[-1]:.3f}/{max_win:.3f}; "
            "letters eps_f/|E| before each switch / at end: "
            + ", ".join(f"{nm} {v:.4f}" for nm, v in zip(names, per_phase, strict=True)) + " m")
    return _result(ctx, "C8", "eps_f is disturbed during avoidance and converges afterwards", text,
                   ok_hex and ok_let)


@claim("C9")
def _c9(ctx):
    if (miss := _missing(ctx, "C9", _runs(ctx))) is not None:
        return miss
    vals = {n: float(_load(ctx, n)[2].eps_v[-1].max()) for n in _runs(ctx)}
    return _result(ctx, "C9", "eps_v^i converges after avoidance (fig:velocity_tracking_error)",
                   "; ".join(f"{n}: max_i ||v_i - v*|| at end = {v:.4f} m/s" for n, v in vals.items()),
                   all(v < 0.05 for v in vals.values()))


@claim("C10")
def _c10(ctx):
    if (miss := _missing(ctx, "C10", _runs(ctx))) is not None:
        return miss
    vals = {n: float(_load(ctx, n)[2].max_pair_offset_error[-1]) for n in _runs(ctx)}
    return _result(ctx, "C10", "the UAVs form the formation and reach v* (Thm 3.2)",
                   "; ".join(f"{n}: max_ij ||p_i - p_j - d*_ij|| at end = {v:.4f} m" for n, v in vals.items()),
                   all(v < 0.1 for v in vals.values()))


@claim("C11")
def _c11(ctx):
    if (miss := _missing(ctx, "C11", _runs(ctx))) is not None:
        return miss
    parts, ok = [], True
    for n in _runs(ctx):
        s, res, m = _load(ctx, n)
        p = s.model.params()
        u_out = float(max(np.max(p.u_min - res.u), np.max(res.u - p.u_max), 0.0))
        pos = res.x[..., :3]
        box = float(max(np.max(np.asarray(s.scenario.p_min) - pos), np.max(pos - np.asarray(s.scenario.p_max)), 0.0))
        vmax = float(m.speed.max())
        ok &= u_out == 0.0 and box == 0.0 and vmax <= s.scenario.v_max + 1e-3
        parts.append(f"{n}: inputs outside box by {u_out:g}, positions outside box by {box:.4f} m, "
                     f"max ||v|| = {vmax:.4f} (v_max {s.scenario.v_max})")
    return _result(ctx, "C11", "area, speed and input constraints hold (eqs. 15-17)", "; ".join(parts), ok)


@claim("C12")
def _c12(ctx):
    names = ("crossing_first", "crossing_all")
    if (miss := _missing(ctx, "C12", names)) is not None:
        return miss
    rows = {}
    for n in names:
        s, res, m = _load(ctx, n)
        rows[n] = dict(mean=float(res.n_reciprocal.mean()), max=int(res.n_reciprocal.max()),
                       med_ms=float(1e3 * np.median(res.step_time_s)),
                       p95_ms=float(1e3 * np.percentile(res.step_time_s, 95)),
                       min_dij=float(m.min_dij.min()), failed=int(res.failed.sum()),
                       iters=float(res.iterations.mean()), fallbacks=int(res.fallback.sum()))
    fi, al = rows["crossing_first"], rows["crossing_all"]
    fewer = fi["mean"] < al["mean"]
    # compute is judged by solver work (mean OSQP iterations per QP and fallback solves): deterministic,
    # unlike wall time, which is reported but would let machine noise flip the verdict
    cheaper = fi["iters"] <= al["iters"] and fi["fallbacks"] <= al["fallbacks"]
    text = ("crossing swap (docs/scenarios.md#crossing), first vs all: reciprocal constraints per QP mean "
            f"{fi['mean']:.3f} vs {al['mean']:.3f} (max {fi['max']} vs {al['max']}); OSQP iterations per QP "
            f"{fi['iters']:.1f} vs {al['iters']:.1f}, fallback solves {fi['fallbacks']} vs {al['fallbacks']}; "
            "median/p95 step "
            f"{fi['med_ms']:.3f}/{fi['p95_ms']:.3f} vs {al['med_ms']:.3f}/{al['p95_ms']:.3f} ms per UAV; "
            f"min d_ij {fi['min_dij']:.3f} vs {al['min_dij']:.3f}"
            + (" — the paper's mode COLLIDES here" if fi["min_dij"] <= 1.0 else "")
            + f"; failed QPs {fi['failed']} vs {al['failed']}")
    return _result(ctx, "C12", "the collision check reduces the number of constraints and the computation",
                   text, fewer and cheaper, **rows)


@claim("C13")
def _c13(ctx):
    import dataclasses

    from repro.core.agent import Observation
    from repro.core.rti import ControllerInput

    fields = {f.name for f in dataclasses.fields(ControllerInput)}
    others = sorted(x for x in fields if x.startswith("others"))
    obs = {f.name for f in dataclasses.fields(Observation)}
    ok = set(others) == {"others_p", "others_v", "others_used"} and not any("traj" in x or "plan" in x for x in obs)
    return _result(ctx, "C13", "the prediction uses only p_j[k], v_j[k] (no trajectory communication)",
                   f"ControllerInput carries about other UAVs only {others}; Observation fields {sorted(obs)}; "
                   "predictions are p_j + l h v_j (repro.core.rti.RTIController.step)", ok)


@claim("C14")
def _c14(ctx):
    theta = np.array([0.6, 0.6, 0.72])
    rng = ctx.rng(14)
    d = rng.normal(size=(20000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    margins = {}
    for r in (0.01875, 0.075):
        outer = ellipsoid.outer_semi_axes(theta, r)
        margins[r] = float(ellipsoid.support_margin(outer, theta, r, d).min())
    t0 = ellipsoid.outer_semi_axes(theta, 0.0)
    t1 = ellipsoid.outer_semi_axes(theta, 0.075)
    ok = all(v >= -1e-12 for v in margins.values()) and np.array_equal(t0, theta) and t1[0] == t1[1] < t1[2]
    return _result(ctx, "C14", "Theta~ contains C (+) B and theta~_a = theta~_b < theta~_c (eq. 13)",
                   f"min support margin {margins[0.01875]:.2e} (r=0.01875), {margins[0.075]:.2e} (r=0.075) over "
                   f"{len(d)} directions; Theta~(0) = Theta: {np.array_equal(t0, theta)}; Theta~(0.075) = "
                   f"{np.round(t1, 4).tolist()} (trace-optimal form, erratum E15)", ok)


@claim("C15")
def _c15(ctx):
    if (miss := _missing(ctx, "C15", _runs(ctx))) is not None:
        return miss
    parts, ok = [], True
    for n in _runs(ctx):
        _, _, m = _load(ctx, n)
        tp, tv = float(m.track_p[-1].max()), float(m.track_v[-1].max())
        ok &= tp < 0.05 and tv < 0.05
        parts.append(f"{n}: max ||p - z|| = {tp:.4f} m, max ||v - z_v|| = {tv:.4f} m/s at end")
    return _result(ctx, "C15", "tracking errors e, e_v -> 0 (Lemma 3.4)", "; ".join(parts), ok)


@claim("C16")
def _c16(ctx):
    if (miss := _missing(ctx, "C16", PAPER_RUNS)) is not None:
        return miss
    parts, ok = [], True
    for n in PAPER_RUNS:
        _, res, _ = _load(ctx, n)
        ok &= int(res.failed.sum()) == 0
        parts.append(f"{n}: {int(res.failed.sum())} failed of {res.failed.size} QPs "
                     f"({int(res.fallback.sum())} solved by the fallback solver, "
                     f"{int((res.max_slack > 1e-3).sum())} with a slack > 1 mm)")
    return _result(ctx, "C16", "the NMPC is recursively feasible in practice", "; ".join(parts), ok)


@claim("C20")
def _c20(ctx):
    p = QuadrotorParams()
    att, u = flatness.reference_attitude(np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.0, p, thrust_ref="flat")
    expected = float(np.arctan(p.drag[0] * 1.0 / p.g))
    rng = ctx.rng(20)
    a = rng.uniform(-2, 2, size=(2000, 3))
    v = rng.uniform(-2, 2, size=(2000, 3))
    psi = rng.uniform(-np.pi, np.pi, size=2000)
    fl = flatness.flat_attitude(a, v, psi, p)
    x = np.zeros((2000, 9))
    x[:, 3:6], x[:, 6], x[:, 7], x[:, 8] = v, fl.phi, fl.theta, psi
    uu = np.stack([fl.thrust, fl.phi / p.k_phi, fl.theta / p.k_theta, np.zeros(2000)], axis=1)
    resid = float(np.abs(f(x, uu, p)[:, 3:6] - a).max())
    ok = abs(att[1] - expected) < 1e-12 and abs(att[0]) < 1e-15 and resid < 1e-12
    return _result(ctx, "C20", "the flatness references are consistent with (1b)",
                   f"cruise v* = 1: theta_r = {att[1]:.6f} rad (atan(d_x v*/g) = {expected:.6f}), "
                   f"phi_r = {att[0]:.1e}, T_r = {u[0]:.5f}; max residual of (1b) over 2000 random (a, v, psi) "
                   f"= {resid:.1e}", ok)


@erratum_demo("E15")
def _e15(ctx) -> str:
    theta = np.array([0.6, 0.6, 0.72])
    r = 0.075
    parts = []
    for name in ("hexagon", "M", "A", "S"):
        c = ctx.case(name)
        d = c.offsets[:, None] - c.offsets[None]
        iu = np.triu_indices(len(c.offsets), 1)
        d = d[iu]
        printed = float(np.min(np.linalg.norm(d / ellipsoid.printed_semi_axes(theta, r), axis=-1)))
        optimal = float(np.min(np.linalg.norm(d / ellipsoid.outer_semi_axes(theta, r), axis=-1)))
        parts.append(f"{name} {printed:.2f} vs {optimal:.2f}")
    return ("min_ij ||Theta~^-1 d*_ij|| at r = 0.075 with the printed vs trace-optimal formula: "
            + ", ".join(parts) + " (< 1: the formation itself would violate the avoidance constraint)")
