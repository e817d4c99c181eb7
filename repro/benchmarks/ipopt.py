"""CasADi + IPOPT on the *identical* NLP: the baseline researchers would otherwise pick.

Our QP (:mod:`repro.core.qp`) is the linearisation of one nonlinear program; this module writes that
program itself in CasADi and solves it to convergence with IPOPT every control step, so the
closed-loop cost of RTI / SQP can be compared with the converged optimum of the *same* problem.

The NLP, per UAV and control step (eq. 18 with the docs/numerics.md#prototype soft constraints), local frame::

    min   sum_{l=0}^{N} ||x_l - x_r,l||_Q^2 + sum_{l=0}^{N-1} ||u_l - u_r||_Qu^2
          + sum_{l=1}^{N} sum_f w_f (slack_l1 s_l,f / c + slack_l2 s_l,f^2 / c^2)
    s.t.  x_0 = measured state,  x_{l+1} = x_l + h f(x_l, u_l)           (eq. 1-2, Euler)
          u_min <= u_l <= u_max (hard),  s_l >= 0
          p_min <= p_l + s_l,area / c,  p_l - s_l,area / c <= p_max        l = 2..N   (eq. 15)
          ||v_l|| - s_l,speed / c <= v_max - margin                        l = 1..N   (eq. 16)
          ||p_l,xy - c_m|| + s_l,obs / c >= r_o                            l = 2..N, used cylinders (eq. 12)
          ||Θ̃_l^-1 (p_l - p̂_j[l])|| + s_l,rec / c >= 1                      flagged stages (eq. 14)

with ``c = slack_scale`` and one slack per stage and family, exactly as in :class:`repro.core.qp.QPLayout`
(stage 1 positions are fixed by the measured state, so its position rows are free there as in
the QP). The QP's tangent half-spaces are the first-order models of these norms, so a converged
SQP and IPOPT share their KKT points. Norms are smoothed as ``sqrt(|.|^2 + 1e-12)``: at the
distances that occur (> 0.1) this moves them by < 1e-11, and it keeps IPOPT's derivatives finite
at v = 0 (hover start).

IPOPT settings (:data:`IPOPT_OPTIONS`): exact Hessian by CasADi's AD, MUMPS, ``tol = 1e-8``,
``constr_viol_tol = 1e-8``, at most 200 iterations. Warm start each step from the shifted previous
solution: primal (x, u, s) always; with ``warm_duals=True`` also the constraint and bound
multipliers, shifted the same way, with IPOPT's ``warm_start_init_point`` and small pushes
(:data:`WARM_DUAL_OPTIONS`); on *single* this cuts IPOPT from ~12 to ~3 iterations per step.

:class:`IpoptController` has :class:`repro.core.rti.RTIController`'s interface (``step(inp) ->
ControllerOutput``) and reuses its shift and its collision check, so it sees exactly what our
controller sees; :func:`run_single` and :func:`run_hexagon` plug it into the benchmark loops of
:mod:`repro.benchmarks.nmpc` unchanged.

CasADi is an optional benchmark extra (``pip install -e .[bench]``); it is imported lazily.
No file I/O and no printing here.
"""

from __future__ import annotations

import contextlib
import importlib
import time
from unittest import mock

import numpy as np

from repro.core import dynamics
from repro.core.qp import NS, NU, NX, QPData, QPLayout, QPWeights, linearise
from repro.core.rti import ControllerInput, ControllerOutput, RTIController
from repro.core.status import QPStatus
from repro.errors import ConfigError

__all__ = [
    "IPOPT_OPTIONS",
    "WARM_DUAL_OPTIONS",
    "casadi_available",
    "acados_available",
    "euler_step_casadi",
    "ocp_cost",
    "IpoptOCP",
    "IpoptController",
    "run_single",
    "run_hexagon",
]

#: IPOPT options of every benchmark solve (stated in BENCHMARKS.md)
IPOPT_OPTIONS = {
    "tol": 1e-8,
    "constr_viol_tol": 1e-8,
    "max_iter": 200,
    "print_level": 0,
    "sb": "yes",
}
WARM_DUAL_OPTIONS = {  # IPOPT's recommended settings when the multipliers are warm-started
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-9,
    "warm_start_bound_frac": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
    "warm_start_slack_bound_frac": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
    "mu_init": 1e-8,  # fastest of 1e-8, 1e-6, 1e-4 on *single*: 2.8, 3.0, 3.8 ms median
}
_EPS2 = 1e-12  # norm smoothing (see the module docstring)
_OK = {"Solve_Succeeded": QPStatus.SOLVED, "Solved_To_Acceptable_Level": QPStatus.INACCURATE,
       "Maximum_Iterations_Exceeded": QPStatus.MAX_ITER, "Infeasible_Problem_Detected": QPStatus.INFEASIBLE}


def _importable(name: str) -> bool:
    try:
        importlib.import_module(name)
    except Exception:  # noqa: BLE001  (a broken optional install counts as absent: the rows are skipped)
        return False
    return True


def casadi_available() -> bool:
    """Whether CasADi (the ``bench`` extra) is importable."""
    return _importable("casadi")


def acados_available() -> bool:
    """Whether acados' Python interface (``acados_template``) is importable (detected, never installed)."""
    return _importable("acados_template")


def _casadi():
    import casadi

    return casadi


def euler_step_casadi(x, u, h: float, params: dynamics.QuadrotorParams):
    """Symbolic Euler step of eq. (1)-(2): ``x + h f(x, u)`` for CasADi column vectors (9,), (4,).

    The same formulas as :func:`repro.core.dynamics.f` (ZYX rotation, body-z thrust, choice A1, docs/errata.md#a1).
    """
    ca = _casadi()
    cf, sf = ca.cos(x[6]), ca.sin(x[6])
    ct, st = ca.cos(x[7]), ca.sin(x[7])
    cp, sp = ca.cos(x[8]), ca.sin(x[8])
    r3 = ca.vertcat(cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf)
    drag = ca.DM(params.drag_array)
    acc = r3 * u[0] - drag * x[3:6] - ca.vertcat(0, 0, params.g)
    xdot = ca.vertcat(x[3:6], acc,
                      (params.k_phi * u[1] - x[6]) / params.tau_phi,
                      (params.k_theta * u[2] - x[7]) / params.tau_theta,
                      u[3])
    return x + h * xdot


def _cost_expression(X, U, S, XR, UR, weights: QPWeights):
    """The objective of eq. (18) plus the slack penalties, for CasADi matrices.

    ``X`` (9, N+1), ``U`` (4, N), ``S`` (4, N) (columns are stages), ``XR`` (9, N+1), ``UR`` (4, 1).
    """
    ca = _casadi()
    q = ca.DM(np.asarray(weights.q_diag, float))
    qu = ca.DM(np.asarray(weights.qu_diag, float))
    lin = ca.DM(weights.slack_linear)
    quad = ca.DM(weights.slack_quadratic)
    N = U.shape[1]
    dx = X - XR
    du = U - ca.repmat(UR, 1, N)
    track = ca.sum2(ca.mtimes(q.T, dx * dx)) + ca.sum2(ca.mtimes(qu.T, du * du))
    slack = ca.sum2(ca.mtimes(lin.T, S) + ca.mtimes(quad.T, S * S))
    return track + slack


def ocp_cost(x_traj, u_traj, x_ref, u_ref, weights: QPWeights, slacks=None, via: str = "casadi") -> float:
    """The OCP objective of one trajectory, by CasADi's NLP expression or by our QP's (P, q).

    Parameters
    ----------
    x_traj : (N+1, 9)
    u_traj : (N, 4)
    x_ref : (N+1, 9)
    u_ref : (4,)
    weights : QPWeights
    slacks : (N, 4), optional
        Scaled slacks ``s_l`` of stages 1..N (zero if omitted).
    via : {"casadi", "qp"}
        ``"casadi"`` evaluates the expression :class:`IpoptOCP` hands to IPOPT; ``"qp"`` evaluates
        ``½ wᵀPw + qᵀw + const`` with ``P`` from :class:`repro.core.qp.QPLayout` and ``q`` from
        :func:`repro.core.qp.linearise` (our code), so equal values mean both solvers minimise the same cost.
    """
    x = np.asarray(x_traj, float)
    u = np.asarray(u_traj, float)
    xr = np.asarray(x_ref, float)
    ur = np.asarray(u_ref, float)
    N = u.shape[0]
    s = np.zeros((N, NS)) if slacks is None else np.asarray(slacks, float)
    if via == "casadi":
        ca = _casadi()
        return float(_cost_expression(ca.DM(x.T), ca.DM(u.T), ca.DM(s.T), ca.DM(xr.T), ca.DM(ur), weights))
    if via != "qp":
        raise ConfigError(f"bench_ipopt.ocp_cost: via expected 'casadi' or 'qp', got {via!r}")
    layout = QPLayout(N, 0, 0, weights)
    data = QPData(x0=x[None, 0], x_ref=xr[None], u_ref=ur[None], p_min=np.full((1, 3), -1e3),
                  p_max=np.full((1, 3), 1e3), v_limit=1e3, obstacles=np.zeros((1, 0, 3)),
                  obstacle_used=np.zeros((1, 0), bool), neighbours=np.zeros((1, 0, N + 1, 3)),
                  rec_active=np.zeros((1, 0, N + 1), bool), theta_tilde=np.ones((N + 1, 3)))
    _, q, _, _ = linearise(layout, data, x[None], u[None], dynamics.QuadrotorParams(), 0.05)
    w = layout.join(x, u, s)
    const = float(np.sum(xr * xr * weights.q_diag) + N * np.sum(ur * ur * weights.qu_diag))
    return float(0.5 * w @ (layout.P @ w) + q[0] @ w + const)


class IpoptOCP:
    """One UAV's NLP (module docstring) built once for a layout (N, M obstacle and J neighbour slots).

    The decision vector is ordered as :class:`repro.core.qp.QPLayout`'s ``w`` (x_0..x_N, u_0..u_{N-1},
    s_1..s_N), so ``layout.split`` / ``layout.join`` apply to IPOPT's solutions as well. Constraints
    are ordered stage by stage (``g_l`` = dynamics x_l - F(x_{l-1}, u_{l-1}) (9), area (6), speed (1),
    obstacles (M), reciprocal (J) for l = 1..N) so their multipliers shift by whole stages.

    Parameters
    ----------
    layout : QPLayout
    params : QuadrotorParams
    h : float
        Control period [s].
    warm_duals : bool
        Also warm-start the multipliers (``warm_start_init_point``).
    options : dict, optional
        IPOPT options replacing :data:`IPOPT_OPTIONS` entries.
    """

    def __init__(self, layout: QPLayout, params: dynamics.QuadrotorParams, h: float, warm_duals: bool = True,
                 options: dict | None = None):
        ca = _casadi()
        N, M, J = layout.N, layout.M, layout.J
        self.layout, self.params, self.h = layout, params, h
        self.warm_duals = warm_duals
        self.n_g_stage = NX + 6 + 1 + M + J
        inv = 1.0 / layout.weights.slack_scale
        w = ca.SX.sym("w", layout.n_var)
        X = ca.reshape(w[: layout.n_x], NX, N + 1)
        U = ca.reshape(w[layout.n_x : layout.s0], NU, N)
        S = ca.reshape(w[layout.s0 :], NS, N)
        XR = ca.SX.sym("xr", NX, N + 1)
        UR = ca.SX.sym("ur", NU, 1)
        OB = ca.SX.sym("ob", 2, M)  # cylinder centres (local frame)
        PJ = ca.SX.sym("pj", 3, J * N)  # neighbour predictions, stage-major: column (l-1) J + j
        TH = ca.SX.sym("th", 3, N)  # outer-ellipsoid semi-axes of stages 1..N
        g = []
        for l in range(1, N + 1):
            x, s = X[:, l], S[:, l - 1]
            p, v = x[:3], x[3:6]
            g.append(x - euler_step_casadi(X[:, l - 1], U[:, l - 1], h, params))
            for a in range(3):
                g += [p[a] + s[0] * inv, p[a] - s[0] * inv]
            g.append(ca.sqrt(ca.sumsqr(v) + _EPS2) - s[1] * inv)
            for m in range(M):
                g.append(ca.sqrt(ca.sumsqr(p[:2] - OB[:, m]) + _EPS2) + s[2] * inv)
            for j in range(J):
                y = (p - PJ[:, (l - 1) * J + j]) / TH[:, l - 1]
                g.append(ca.sqrt(ca.sumsqr(y) + _EPS2) + s[3] * inv)
        par = ca.vertcat(ca.vec(XR), UR, ca.vec(OB), ca.vec(PJ), ca.vec(TH))
        f = _cost_expression(X, U, S, XR, UR, layout.weights)
        opts = dict(IPOPT_OPTIONS) | (WARM_DUAL_OPTIONS if warm_duals else {}) | (options or {})
        self.solver = ca.nlpsol("ocp", "ipopt", {"x": w, "p": par, "f": f, "g": ca.vertcat(*g)},
                                {"ipopt": opts, "print_time": False, "record_time": True})
        self.cost_function = ca.Function("ocp_cost", [w, par], [f])
        self.constraint_function = ca.Function("ocp_g", [w, par], [ca.vertcat(*g)])
        self.n_g = N * self.n_g_stage

    # ------------------------------------------------------------------------------------------
    def problem_data(self, data: QPData, b: int):
        """(parameter vector, lbx, ubx, lbg, ubg) of batch member ``b`` of the QP data ``data``."""
        lay, N, M, J = self.layout, self.layout.N, self.layout.M, self.layout.J
        p = self.params
        th = data.theta_tilde[1:]
        pj = np.moveaxis(data.neighbours[b, :, 1:], 0, 1).reshape(N * J, 3)  # stage-major
        par = np.concatenate([data.x_ref[b].ravel(), data.u_ref[b], data.obstacles[b, :, :2].ravel(),
                              pj.ravel(), th.ravel()])
        lbx = np.full(lay.n_var, -np.inf)
        ubx = np.full(lay.n_var, np.inf)
        lbx[:NX], ubx[:NX] = data.x0[b], data.x0[b]
        lbx[lay.n_x : lay.s0] = np.tile(p.u_min, N)
        ubx[lay.n_x : lay.s0] = np.tile(p.u_max, N)
        lbx[lay.s0 :] = 0.0
        lbg = np.full((N, self.n_g_stage), -np.inf)
        ubg = np.full((N, self.n_g_stage), np.inf)
        lbg[:, :NX] = ubg[:, :NX] = 0.0
        lbg[1:, NX : NX + 6 : 2] = data.p_min[b]  # stage 1 left free, as in the QP
        ubg[1:, NX + 1 : NX + 6 : 2] = data.p_max[b]
        ubg[:, NX + 6] = data.v_limit
        o0 = NX + 7
        if M:
            r_o = np.where(data.obstacle_used[b], data.obstacles[b, :, 2], -np.inf)
            lbg[1:, o0 : o0 + M] = r_o
        if J:
            act = data.rec_active[b, :, 1:].T.copy()  # (N, J)
            act[0] = False
            lbg[:, o0 + M :] = np.where(act, 1.0, -np.inf)
        return par, lbx, ubx, lbg.ravel(), ubg.ravel()

    def solve(self, data: QPData, b: int, w0: np.ndarray, lam_g0=None, lam_x0=None) -> dict:
        """Solve batch member ``b``'s NLP from the initial guess ``w0`` (n_var,) and optional multipliers.

        Returns a dict: ``w`` (n_var,), ``lam_g``, ``lam_x``, ``status`` (QPStatus), ``return_status``,
        ``iterations``, ``t_ipopt_s`` (IPOPT's own wall time) and ``t_eval_s`` (CasADi function evaluations).
        """
        par, lbx, ubx, lbg, ubg = self.problem_data(data, b)
        w0 = np.clip(w0, lbx, ubx)
        args = {"x0": w0, "p": par, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        if self.warm_duals and lam_g0 is not None:
            args["lam_g0"], args["lam_x0"] = lam_g0, lam_x0
        sol = self.solver(**args)
        st = self.solver.stats()
        t_eval = sum(float(st.get(k, 0.0)) for k in st if k.startswith("t_wall_nlp_"))
        rs = str(st.get("return_status", "unknown"))
        return {"w": np.array(sol["x"]).ravel(), "lam_g": np.array(sol["lam_g"]).ravel(),
                "lam_x": np.array(sol["lam_x"]).ravel(), "status": _OK.get(rs, QPStatus.FAILED),
                "return_status": rs, "iterations": int(st.get("iter_count", 0)),
                "t_ipopt_s": float(st.get("t_wall_total", 0.0)), "t_eval_s": t_eval}

    def shift_multipliers(self, lam_g: np.ndarray, lam_x: np.ndarray):
        """Multipliers of the next step's NLP: drop stage 1, repeat the last stage (as the primal shift)."""
        lg = lam_g.reshape(self.layout.N, self.n_g_stage)
        lg = np.concatenate([lg[1:], lg[-1:]]).ravel()
        x, u, s = self.layout.split(lam_x)
        x = np.concatenate([np.zeros((1, NX)), x[2:], x[-1:]])  # x_0 is fixed: no bound multiplier to keep
        return lg, self.layout.join(x, np.concatenate([u[1:], u[-1:]]), np.concatenate([s[1:], s[-1:]]))


class IpoptController(RTIController):
    """:class:`repro.core.rti.RTIController`'s interface with every QP replaced by IPOPT on the full NLP.

    Same constructor; ``backend_factory`` is ignored (no QP backend is built). The shift of the
    previous plan, the first-collision check (``nmpc.reciprocal_mode``) and the local frame are
    :class:`RTIController`'s own, so both controllers build their problem from the same data.
    The per-UAV NLPs share one CasADi solver; each UAV keeps its own warm start.

    Attributes
    ----------
    log : list of dict
        Per step and UAV: ``iterations``, ``return_status``, ``t_ipopt_s``, ``t_eval_s``, ``t_call_s``.
    """

    def __init__(self, *, batch, params, nmpc, solver, p_min, p_max, v_max, n_obstacles, n_neighbours,
                 backend_factory=None, warm_duals: bool = True, ipopt_options: dict | None = None,
                 trace: bool = False):
        super().__init__(batch=batch, params=params, nmpc=nmpc, solver=solver, p_min=p_min, p_max=p_max,
                         v_max=v_max, n_obstacles=n_obstacles, n_neighbours=n_neighbours,
                         backend_factory=lambda P, A, settings: None, trace=trace)
        self.ocp = IpoptOCP(self.layout, params, self.h, warm_duals=warm_duals, options=ipopt_options)
        self._lam: list[tuple[np.ndarray, np.ndarray] | None] = [None] * batch
        self._s_plan: np.ndarray | None = None
        self.log: list[dict] = []

    def step(self, inp: ControllerInput) -> ControllerOutput:
        """Solve every UAV's NLP to convergence; apply the first input (hold the shifted plan on failure)."""
        B, N, lay = self.B, self.N, self.layout
        origin, data, x_lin, u_bar, rec_active = self.prepare(inp)
        if self._s_plan is None:
            s_bar = np.zeros((B, N, NS))
        else:
            s_bar = np.concatenate([self._s_plan[:, 1:], self._s_plan[:, -1:]], axis=1)
        w0 = lay.join(x_lin, u_bar, s_bar)

        w_sol = w0.copy()
        status, iters, times = [QPStatus.SOLVED] * B, np.zeros(B, np.int64), np.zeros(B)
        for b in range(B):
            lam = self._lam[b]
            t0 = time.perf_counter()
            r = self.ocp.solve(data, b, w0[b], *(lam if lam is not None else (None, None)))
            t_call = time.perf_counter() - t0
            status[b], iters[b], times[b] = r["status"], r["iterations"], r["t_ipopt_s"]
            self.log.append({"iterations": r["iterations"], "return_status": r["return_status"],
                             "t_ipopt_s": r["t_ipopt_s"], "t_eval_s": r["t_eval_s"], "t_call_s": t_call})
            if r["status"].usable:
                w_sol[b] = r["w"]
                self._lam[b] = self.ocp.shift_multipliers(r["lam_g"], r["lam_x"])
            else:
                self._lam[b] = None
        out = self.finish(origin, w_sol, (x_lin, u_bar), status, rec_active, iterations=iters,
                          sqp_iterations=iters, solve_time_s=times, fallback=np.zeros(B, bool))
        failed = out.stats.failed
        s_sol = lay.split(w_sol)[2].copy()
        s_sol[failed] = 0.0  # failed members keep the shifted plan, as RTIController's hold_last
        self._s_plan = s_sol
        return out


@contextlib.contextmanager
def _ipopt_in(module, created: list, **kw):
    """Let ``module`` build :class:`IpoptController` where it builds ``RTIController`` (benchmark loops only).

    :func:`repro.benchmarks.nmpc.run_single` and :func:`repro.sim.simulate.simulate` construct their controller
    themselves; swapping the class for the duration of one call keeps their closed loop byte-for-byte
    the one our controller runs in, instead of a copy that could drift.
    """

    def make(*args, **kwargs):
        c = IpoptController(*args, **kwargs, **kw)
        created.append(c)
        return c

    with mock.patch.object(module, "RTIController", make):
        yield


def _ipopt_summary(log: list[dict], skip: int) -> dict:
    """IPOPT's own numbers over the measured steps (``skip`` = warm-up entries)."""
    log = log[skip:]
    it = np.array([e["iterations"] for e in log])
    t_ip = 1e3 * np.array([e["t_ipopt_s"] for e in log])
    t_ev = 1e3 * np.array([e["t_eval_s"] for e in log])
    t_call = 1e3 * np.array([e["t_call_s"] for e in log])
    statuses: dict[str, int] = {}
    for e in log:
        statuses[e["return_status"]] = statuses.get(e["return_status"], 0) + 1
    return {"ipopt_median_iterations": float(np.median(it)),
            "ipopt_p95_iterations": float(np.percentile(it, 95)),
            "ipopt_max_iterations": int(it.max()), "ipopt_median_ms": float(np.median(t_ip)),
            "ipopt_eval_fraction": float(t_ev.sum() / max(t_ip.sum(), 1e-12)),
            "casadi_call_overhead_ms": float(np.median(t_call - t_ip)), "ipopt_return_status": statuses}


def run_single(nmpc=None, warm_duals: bool = True, ipopt_options: dict | None = None, params=None) -> dict:
    """The *single* case of :func:`repro.benchmarks.nmpc.run_single` with IPOPT to convergence every step.

    Same reference, plant, warm-up (30) and measured (200) steps; the same keys (``median_ms`` etc.
    time the whole controller step; ``*_iterations`` are IPOPT iterations) plus IPOPT's own numbers.
    """
    from repro.benchmarks import nmpc as bench
    from repro.core.scenario import SolverConfig

    nmpc = nmpc or bench.single_nmpc()
    created: list[IpoptController] = []
    with _ipopt_in(bench, created, warm_duals=warm_duals, ipopt_options=ipopt_options):
        out = bench.run_single(solver=SolverConfig(), nmpc=nmpc, backend_factory=lambda *a: None,
                               params=params)
    return out | _ipopt_summary(created[0].log, bench.SINGLE["warmup"])


def run_hexagon(config: str = "configs/scenarios/hexagon.toml", steps: int = 200, overrides=None,
                warm_duals: bool = True) -> dict:
    """:func:`repro.benchmarks.nmpc.run_hexagon` with IPOPT per UAV (same perception, same ControllerInput)."""
    from repro.benchmarks import nmpc as bench

    simulate = importlib.import_module("repro.sim.simulate")  # the module (repro.sim.simulate is the function)

    created: list[IpoptController] = []
    with _ipopt_in(simulate, created, warm_duals=warm_duals):
        out = bench.run_hexagon(True, config=config, steps=steps, overrides=overrides)
    return out | _ipopt_summary(created[0].log, 0)
