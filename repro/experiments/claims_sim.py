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


# pragma: no mutate start  (a helper: the evidence, not the verdict; docs/mutation.md)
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
# pragma: no mutate end


# pragma: no mutate start  (a helper: the evidence, not the verdict; docs/mutation.md)
def _missing(ctx: ClaimContext, claim_id: str, names) -> ClaimResult | None:
    absent = [n for n in names if _load(ctx, n) is None]
    if not absent:
        return None
    spec = ctx.spec(claim_id)
    return ClaimResult(spec.id, spec.where, spec.statement, spec.statement,
                       f"not evaluated yet (needs the saved runs {absent} under {ctx.results_root}: "
                       f"run `make {'vehicle' if Path(ctx.results_root).name == 'vehicle' else 'figures'}`)", None)
# pragma: no mutate end


# pragma: no mutate start  (a helper: the evidence, not the verdict; docs/mutation.md)
def _phase_ends(s, t):
    """Indices of the last sample before each phase switch, and of the final sample."""
    ends = [int(np.searchsorted(t, ph.t_start - 1e-9)) - 1 for ph in s.phases[1:]]
    return ends + [len(t) - 1]
# pragma: no mutate end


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


# pragma: no mutate start  (a helper: the evidence, not the verdict; docs/mutation.md)
def _avoid_window(s, m, margin: float = 1.5):
    """Samples where some UAV is within ``margin`` m of an inflated cylinder surface."""
    return m.min_dim < margin
# pragma: no mutate end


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


def _c9(ctx):
    if (miss := _missing(ctx, "C9", _runs(ctx))) is not None:
        return miss
    vals = {n: float(_load(ctx, n)[2].eps_v[-1].max()) for n in _runs(ctx)}
    return _result(ctx, "C9", "eps_v^i converges after avoidance (fig:velocity_tracking_error)",
                   "; ".join(f"{n}: max_i ||v_i - v*|| at end = {v:.4f} m/s" for n, v in vals.items()),
                   all(v < 0.05 for v in vals.values()))


def _c10(ctx):
    if (miss := _missing(ctx, "C10", _runs(ctx))) is not None:
        return miss
    vals = {n: float(_load(ctx, n)[2].max_pair_offset_error[-1]) for n in _runs(ctx)}
    return _result(ctx, "C10", "the UAVs form the formation and reach v* (Thm 3.2)",
                   "; ".join(f"{n}: max_ij ||p_i - p_j - d*_ij|| at end = {v:.4f} m" for n, v in vals.items()),
                   all(v < 0.1 for v in vals.values()))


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


def _c12_row(s, res, m) -> dict:
    """What C12 compares for one mode: constraints, solver work (a count, not a clock), success, safety."""
    solves = int(res.failed.size)
    return dict(mean=float(res.n_reciprocal.mean()), max=int(res.n_reciprocal.max()), n_agents=s.n_agents,
                median_iters=float(np.median(res.iterations)), mean_iters=float(res.iterations.mean()),
                fallbacks=int(res.fallback.sum()), failed=int(res.failed.sum()), solves=solves,
                success=1.0 - int(res.failed.sum()) / max(solves, 1),
                med_ms=float(1e3 * np.median(res.step_time_s)), p95_ms=float(1e3 * np.percentile(res.step_time_s, 95)),
                min_dij=float(m.min_dij.min()), safe=bool(m.min_dij.min() > 1.0))


def _c12(ctx):
    names = ("crossing_first", "crossing_all")
    if (miss := _missing(ctx, "C12", names)) is not None:
        return miss
    rows = {n: _c12_row(*_load(ctx, n)) for n in names}
    fi, al = rows["crossing_first"], rows["crossing_all"]
    fewer = fi["mean"] < al["mean"] and fi["max"] <= fi["n_agents"] - 1
    # collision-free is the safety of the mode; its failed QPs count in the success rate.
    # the computation as a count that does not depend on the clock: the median solver iterations per QP (each
    # iteration of the "first" QP is no dearer, it has no more rows) and the extra QPs of fallback solves.
    # Wall time is one run per mode on a shared machine, reported but not judged.
    cheaper = fi["median_iters"] <= al["median_iters"] and fi["fallbacks"] <= al["fallbacks"]
    as_reliable = fi["success"] >= al["success"]
    holds = fewer and cheaper and as_reliable and fi["safe"]
    parts = [("fewer constraints", fewer), ("no more solver work", cheaper), ("as many QPs solved", as_reliable),
             ("collision-free", fi["safe"])]
    failed_parts = [w for w, ok in parts if not ok]
    text = ("crossing swap (docs/scenarios.md#crossing), first vs all: reciprocal constraints per QP mean "
            f"{fi['mean']:.3f} vs {al['mean']:.3f} (max {fi['max']} vs {al['max']}, n - 1 = {fi['n_agents'] - 1}); "
            f"solver iterations per QP (a count, not a clock) median {fi['median_iters']:g} vs {al['median_iters']:g}"
            f", mean {fi['mean_iters']:.1f} vs {al['mean_iters']:.1f}; fallback solves {fi['fallbacks']} vs "
            f"{al['fallbacks']}; QPs solved {100 * fi['success']:.2f} % vs {100 * al['success']:.2f} % "
            f"({fi['failed']} vs {al['failed']} failed of {fi['solves']}); min d_ij {fi['min_dij']:.3f} vs "
            f"{al['min_dij']:.3f} ({'safe' if fi['safe'] else 'COLLIDES'} vs {'safe' if al['safe'] else 'COLLIDES'})"
            f"; wall time median/p95 {fi['med_ms']:.3f}/{fi['p95_ms']:.3f} vs {al['med_ms']:.3f}/{al['p95_ms']:.3f} "
            "ms per UAV-step (one run each, not judged)"
            + (f" — does not hold as claimed: the first-collision check is not {' and not '.join(failed_parts)}"
               if failed_parts else ""))
    return _result(ctx, "C12", "the collision check reduces the number of constraints and the computation",
                   text, holds, **rows)


#: control steps of the crossing swap flown before C13's check: by then the UAVs head at each other and the
#: collision check constrains some QP (the state the prediction of eq. 14 is about)
C13_STEPS = 30


# pragma: no mutate start  (a helper: the evidence, not the verdict; docs/mutation.md)
def locality_check(s, steps: int = C13_STEPS) -> dict:
    """C13 by behaviour: what UAV i's control depends on, among everything the swarm knows about UAV j.

    Flies ``steps`` steps of scenario ``s`` (the crossing swap), then, at the last state, picks a UAV i whose QP
    holds a reciprocal constraint and compares i's control from fresh per-UAV controllers (``batched=False``)
    when, for each other UAV j,

    - everything about j *except* p_j[k], v_j[k] changes: its attitude, its reference state z_j, z_v^j and its
      controller's own previous plan (warm started elsewhere) -> i's control must be bit-identical;
    - p_j[k] moves by 1 cm, or v_j[k] by 0.1 m/s -> i's control must change for some j (the prediction
      p_j + l h v_j of eq. 14 uses both).

    Returns the counts (``identical`` of ``checked`` j, ``p_matters``, ``v_matters``), ``uav`` (1-based i) and
    ``changed_j`` (j's own control changed: the perturbation reached j's controller).
    """
    from repro.sim.simulate import Swarm, simulate
    from repro.solvers import make_backend

    res = simulate(s, make_backend, steps=steps, batched=False)
    k = len(res.t) - 1
    x, z, z_v, ph = res.x[k].copy(), res.z[k].copy(), res.z_v[k].copy(), int(res.phase[k])
    with_rec = np.flatnonzero(res.n_reciprocal[-1] > 0)
    i = int(with_rec[0]) if with_rec.size else 0

    def u_after(x_m, z_m, z_v_m, warm_j=None):
        sw = Swarm(s, make_backend, batched=False)
        if warm_j is not None:  # j's controller carries a different previous plan (its "trajectory")
            other = Swarm(s, make_backend, batched=False)
            other.step(k, ph, x_m + 0.05, z_m, z_v_m)
            sw.controllers[warm_j] = other.controllers[warm_j]
        return sw.step(k, ph, x_m, z_m, z_v_m)[0]

    base = u_after(x, z, z_v)
    identical = p_matters = v_matters = changed_j = 0
    others = [j for j in range(s.n_agents) if j != i]
    for j in others:
        xa, za, zva = x.copy(), z.copy(), z_v.copy()
        xa[j, 6:9] += (0.05, -0.05, 0.3)
        za[j] += 0.5
        zva[j] -= 0.3
        u = u_after(xa, za, zva, warm_j=j)
        identical += bool(np.array_equal(u[i], base[i]))
        changed_j += bool(not np.array_equal(u[j], base[j]))
        xp = x.copy()
        xp[j, :3] += (0.01, -0.01, 0.0)
        p_matters += bool(not np.array_equal(u_after(xp, z, z_v)[i], base[i]))
        xv = x.copy()
        xv[j, 3:6] += (0.1, -0.1, 0.0)
        v_matters += bool(not np.array_equal(u_after(xv, z, z_v)[i], base[i]))
    return {"uav": i + 1, "at_s": float(res.t[k]), "reciprocal_in_qp": int(res.n_reciprocal[-1][i]),
            "checked": len(others), "identical": identical, "changed_j": changed_j,
            "p_matters": p_matters, "v_matters": v_matters}
# pragma: no mutate end


def _c13(ctx):
    from repro.io.config import load_scenario

    s = load_scenario(Path(ctx.config_root) / "scenarios" / "crossing.toml")
    r = locality_check(s)
    ok = (r["identical"] == r["checked"] and r["changed_j"] == r["checked"] and r["p_matters"] > 0
          and r["v_matters"] > 0 and r["reciprocal_in_qp"] > 0)
    return _result(
        ctx, "C13", "the prediction uses only p_j[k], v_j[k] (no trajectory communication)",
        f"by behaviour on the crossing swap at t = {r['at_s']:g} s, UAV {r['uav']} ({r['reciprocal_in_qp']} "
        f"reciprocal constraints in its QP): changing everything about UAV j but p_j[k], v_j[k] (attitude, z_j, "
        f"z_v^j, j's previous plan) left its control bit-identical for {r['identical']}/{r['checked']} j (and "
        f"changed j's own control for {r['changed_j']}/{r['checked']}); moving p_j[k] by 1 cm changed it for "
        f"{r['p_matters']}/{r['checked']} j, changing v_j[k] by 0.1 m/s for {r['v_matters']}/{r['checked']} j",
        ok, **r)


# pragma: no mutate start  (a helper: the evidence, not the verdict; docs/mutation.md)
def ellipsoid_inputs(ctx: ClaimContext) -> tuple[np.ndarray, np.ndarray]:
    """``(Theta, r_hats)`` of the paper scenario's config (hexagon): the collision ellipsoid ``nmpc.theta`` [m] and
    the distinct nonzero radii of the prediction-error ball over the horizon, ``r_hat[l]`` for l = 0..N
    (:func:`repro.core.ellipsoid.error_ball_radius` with the model's ``thrust_max``, ``nmpc.h`` and ``nmpc.m_r``)."""
    key = ("ellipsoid_inputs",)
    if key not in ctx._cache:
        from repro.io.config import load_scenario

        s = load_scenario(Path(ctx.config_root) / "scenarios" / "hexagon.toml")
        r = ellipsoid.error_ball_radius(np.arange(s.nmpc.horizon + 1), s.nmpc.h, s.model.params().thrust_max,
                                        s.nmpc.m_r)
        ctx._cache[key] = (np.asarray(s.nmpc.theta, float), np.unique(r[r > 0]))
    return ctx._cache[key]
# pragma: no mutate end


def _c14(ctx):
    theta, radii = ellipsoid_inputs(ctx)
    rng = ctx.rng(14)
    d = rng.normal(size=(20000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    margins = {float(r): float(ellipsoid.support_margin(ellipsoid.outer_semi_axes(theta, r), theta, r, d).min())
               for r in radii}
    t0 = ellipsoid.outer_semi_axes(theta, 0.0)
    axes = {r: ellipsoid.outer_semi_axes(theta, r) for r in margins}
    # theta~_a = theta~_b < theta~_c: the paper's Theta has theta_a = theta_b < theta_c, the inflation keeps that order
    ordered = all(t[0] == t[1] < t[2] for t in axes.values())
    ok = all(v >= -1e-12 for v in margins.values()) and np.array_equal(t0, theta) and ordered
    r_max = max(margins)
    return _result(ctx, "C14", "Theta~ contains C (+) B and theta~_a = theta~_b < theta~_c (eq. 13)",
                   f"Theta = {theta.tolist()} and r_hat in {[round(r, 6) for r in margins]} m from the hexagon config: "
                   "min support margin " + ", ".join(f"{v:.2e} (r={r:g})" for r, v in margins.items())
                   + f" over {len(d)} directions; Theta~(0) = Theta: {np.array_equal(t0, theta)}; Theta~({r_max:g}) = "
                   f"{np.round(axes[r_max], 4).tolist()} (trace-optimal form, erratum E15)", ok,
                   margins=margins, ordered=ordered)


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
    theta, radii = ellipsoid_inputs(ctx)
    r = float(radii.max())
    parts = []
    for name in ("hexagon", "M", "A", "S"):
        c = ctx.case(name)
        d = c.offsets[:, None] - c.offsets[None]
        iu = np.triu_indices(len(c.offsets), 1)
        d = d[iu]
        printed = float(np.min(np.linalg.norm(d / ellipsoid.printed_semi_axes(theta, r), axis=-1)))
        optimal = float(np.min(np.linalg.norm(d / ellipsoid.outer_semi_axes(theta, r), axis=-1)))
        parts.append(f"{name} {printed:.2f} vs {optimal:.2f}")
    return (f"min_ij ||Theta~^-1 d*_ij|| at r = {r:g} (the largest r_hat of the config) with the printed vs "
            "trace-optimal formula: " + ", ".join(parts)
            + " (< 1: the formation itself would violate the avoidance constraint)")


# Registered here, not by decorator: mutation testing (`make mutation`, docs/mutation.md) mutates undecorated
# functions only, and the registry must hold the functions it mutates.
for _claim_id, _evaluator in (("C6", _c6), ("C7", _c7), ("C8", _c8), ("C9", _c9), ("C10", _c10), ("C11", _c11),
                              ("C12", _c12), ("C13", _c13), ("C14", _c14), ("C15", _c15), ("C16", _c16),
                              ("C20", _c20)):
    claim(_claim_id)(_evaluator)
