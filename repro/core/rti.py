"""Real-time-iteration NMPC (eq. 18): one sparse QP per control step, per UAV.

Each step, for every UAV of the batch: shift the previous optimal plan, run the paper's
first-collision check on it (docs/model.md#collision-check), linearise dynamics and constraints around it
(:func:`repro.core.qp.linearise`, vectorised over all UAVs and stages), update that UAV's own QP in
place, warm-start and solve. ``mode = "sqp"`` iterates the same QP to convergence (full SQP) so
RTI's suboptimality can be measured with the same code; while its steps are long (max |d| > 1e-2)
they are scaled by the backtracking line search of :mod:`repro.core.sqp`.

The backend is passed in (``backend_factory(P, A, settings)``); this module never imports a
solver. What a controller may use is exactly :class:`ControllerInput`: its own measured state,
its reference, the obstacles it perceives and the *current* position and velocity of the UAVs in
its sensing range (no trajectory communication, claim C13).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from repro.core import dynamics, dynamics_kernel, ellipsoid, sqp, step_kernel
from repro.core.condense import CondensedLayout, condense, expand, finite_rows, screen
from repro.core.dynamics import QuadrotorParams
from repro.core.qp import NS, NU, NX, QPData, QPLayout, QPWeights, _f, linearise_coo
from repro.core.status import QPSolution, QPStatus
from repro.errors import ShapeError, SolverFailure

#: rows farther than this from their bounds at the linearisation point are left out of the active-set
#: solve (and checked at its solution) [m, m/s or 1, the rows' own units]
SCREEN_MARGIN = 0.5
#: members condensed and solved together: the dense arrays of a chunk (~0.25 MB per member with 230
#: rows) stay in cache, where those of a whole 100-UAV swarm (~25 MB) are written to and read back
#: from memory (measured at n = 100: NMPC 11.8 ms per step unchunked, 10.3 with 32, 10.7 with 16)
CONDENSE_CHUNK = 32


@dataclass
class ControllerInput:
    """What a batch of B UAVs knows at step k (absolute frame; slots padded, see ``*_used``).

    Attributes
    ----------
    x : (B, 9)       own measured state
    x_ref : (B, N+1, 9)  reference states x_r[l|k] (eq. 11 with flat attitude references)
    u_ref : (B, 4)   reference input u_r
    obstacles : (B, M, 3)  perceived cylinders: centre x, y [m] and constraint radius r_o [m]
    obstacle_used : (B, M) bool
    others_p, others_v : (B, J, 3)  current position / velocity of UAVs in sensing range
    others_used : (B, J) bool
    """

    x: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    obstacles: np.ndarray
    obstacle_used: np.ndarray
    others_p: np.ndarray
    others_v: np.ndarray
    others_used: np.ndarray


@dataclass
class StepStats:
    """Per-UAV solver statistics of one control step (arrays of length B)."""

    status: list[QPStatus]
    iterations: np.ndarray  # OSQP iterations, summed over SQP iterations
    sqp_iterations: np.ndarray
    solve_time_s: np.ndarray  # OSQP update + solve time
    max_slack: np.ndarray  # largest constraint violation absorbed by a slack [m or m/s]
    slack_family: np.ndarray  # index into repro.core.qp.SLACK_FAMILIES of that slack (-1 if none)
    n_reciprocal: np.ndarray  # reciprocal constraints in the QP
    failed: np.ndarray  # bool: the QP failed and the shifted previous plan was applied
    fallback: np.ndarray  # bool: OSQP did not converge within max_iter; the fallback solver (solver.fallback) solved it


@dataclass
class ControllerOutput:
    u: np.ndarray  # (B, 4) input to apply (inside the input box)
    x_plan: np.ndarray  # (B, N+1, 9) predicted states (absolute frame)
    u_plan: np.ndarray  # (B, N, 4)
    stats: StepStats = field(repr=False)
    trace: dict = field(default_factory=dict, repr=False)  # see RTIController.step_trace


#: the per-step controller quantities :meth:`RTIController.step_trace` records (``sim.trace``)
TRACE_FIELDS = ("obstacle_slack", "obstacle_dual", "p_lin1", "p_plan1")


class RTIController:
    """NMPC for a batch of B UAVs, one QP backend each.

    All parameters are keyword-only.

    Parameters
    ----------
    batch : int
        Number of UAVs linearised together (1 for the per-UAV path). Each member only ever sees
        its own row of :class:`ControllerInput`.
    params : QuadrotorParams
        Prediction model.
    nmpc : repro.core.scenario.NMPCConfig
        Horizon, weights, safety ellipsoid and slack penalties.
    solver : repro.core.scenario.SolverConfig
        Backend settings and the RTI / SQP policy.
    p_min, p_max : (3,) array_like
        Position box [m].
    v_max : float
        Speed limit [m/s].
    n_obstacles, n_neighbours : int
        Obstacle and neighbour slots M and J of the fixed QP pattern.
    backend_factory : callable ``(P, A, settings) -> backend``
        Builds one backend per member. A backend with ``condensed = True`` (DAQP) is handed the
        input-condensed QP of :mod:`repro.core.condense`; any other gets the sparse QP, and if it has a
        ``dense_fallback`` the condensed QP of a member it leaves unsolved goes there.
    trace : bool
        Record :meth:`step_trace` in every :class:`ControllerOutput` (``sim.trace``).
    """

    def __init__(self, *, batch: int, params: QuadrotorParams, nmpc, solver, p_min, p_max, v_max: float,
                 n_obstacles: int, n_neighbours: int, backend_factory: Callable, trace: bool = False):
        self.B = batch
        self.trace = bool(trace)
        self.params = params
        self.nmpc = nmpc
        self.solver = solver
        self.h = nmpc.h
        self.N = nmpc.horizon
        self.p_min = np.asarray(p_min, float)
        self.p_max = np.asarray(p_max, float)
        self.v_limit = v_max - nmpc.speed_margin
        weights = QPWeights(np.asarray(nmpc.q_diag, float), np.asarray(nmpc.qu_diag, float),
                            nmpc.slack_l1, nmpc.slack_l2, nmpc.slack_scale, np.asarray(nmpc.slack_weights, float),
                            du_diag=np.asarray(getattr(nmpc, "du_diag", (0.0,) * NU), float))
        self.layout = QPLayout(self.N, n_obstacles, n_neighbours, weights)
        A = self.layout.pattern()
        self.backends = [backend_factory(self.layout.P, A, solver) for _ in range(batch)]
        self.condensed = bool(self.backends) and bool(getattr(self.backends[0], "condensed", False))
        needs_dense = self.condensed or any(getattr(b, "dense_fallback", None) is not None for b in self.backends)
        self.condensed_layout = CondensedLayout(self.layout) if needs_dense else None
        l_idx = np.arange(self.N + 1)
        self.r_hat = ellipsoid.error_ball_radius(l_idx, self.h, params.thrust_max, nmpc.m_r)
        # pair_margin (0 on the paper configs) widens the ellipsoid in the controller only, as obstacle_margin
        # widens the cylinders: the rows then hold on the vehicle despite its position misprediction
        theta = np.asarray(nmpc.theta, float) + float(getattr(nmpc, "pair_margin", 0.0))
        self.theta_tilde = ellipsoid.outer_semi_axes(theta, self.r_hat)
        self._model = dynamics.kernel_constants(params)
        self._u_box = (params.u_min, params.u_max)  # (the params' properties build new arrays per call)
        self._steps = np.arange(self.N + 1) * self.h  # (N+1,) prediction times [s]
        if nmpc.reciprocal_mode not in step_kernel.MODES:
            raise ValueError(f"nmpc.reciprocal_mode: expected one of {sorted(step_kernel.MODES)}, "
                             f"got {nmpc.reciprocal_mode!r}")
        self._mode = step_kernel.MODES[nmpc.reciprocal_mode]
        self._x_plan: np.ndarray | None = None  # (B, N+1, 9) previous optimal plan, absolute
        self._u_plan: np.ndarray | None = None
        self._y: list[np.ndarray | None] = [None] * batch
        # the condensed QP's active set of each member (bound and row flags; shifted next step), if it has one
        cl = self.condensed_layout
        if cl is not None:
            self._act_bounds = np.zeros((batch, cl.nz), np.int32)
            self._act_rows = np.zeros((batch, cl.n_rows), np.int32)
            self._act_have = np.zeros(batch, np.bool_)
        # the QP's arrays, refilled every linearisation (fresh 0.1-1 MB arrays per step cost page faults)
        lay = self.layout
        self._qp_buffers = (np.empty((batch, lay.nnz)), np.empty((batch, lay.n_var)), np.empty((batch, lay.n_con)),
                            np.empty((batch, lay.n_con)))

    # ------------------------------------------------------------------------------------------
    #: the ControllerInput fields whose shapes are checked (the compiled kernels do not check bounds)
    _INPUT_FIELDS = ("x", "x_ref", "u_ref", "obstacles", "obstacle_used", "others_p", "others_v", "others_used")

    def _check(self, inp: ControllerInput) -> None:
        """The input's shapes, compared as one tuple (the expected one is built once, at the first step)."""
        shapes = (inp.x.shape, inp.x_ref.shape, inp.u_ref.shape, inp.obstacles.shape, inp.obstacle_used.shape,
                  inp.others_p.shape, inp.others_v.shape, inp.others_used.shape)
        want = self.__dict__.get("_input_shapes")
        if want is None:
            B, N, M, J = self.B, self.N, self.layout.M, self.layout.J
            want = self._input_shapes = ((B, NX), (B, N + 1, NX), (B, NU), (B, M, 3), (B, M), (B, J, 3), (B, J, 3),
                                         (B, J))
        if shapes != want:
            name, got, shape = next(t for t in zip(self._INPUT_FIELDS, shapes, want, strict=True) if t[1] != t[2])
            raise ShapeError(f"ControllerInput.{name}: expected shape {shape}, got {got}")

    def shifted_plan(self, x_meas: np.ndarray, u_ref: np.ndarray):
        """Shifted previous plan (x̄ (B, N+1, 9), ū (B, N, 4)); at the first step a hover roll-out."""
        if self._x_plan is None:
            u = np.broadcast_to(u_ref[:, None, :], (self.B, self.N, NU)).copy()
            x = np.empty((self.B, self.N + 1, NX))
            x[:, 0] = x_meas
            for l in range(self.N):
                self._euler(x[:, l + 1], x[:, l], u[:, l])
            return x, u
        xp, up = self._x_plan, self._u_plan
        x = np.empty_like(xp)
        u = np.empty_like(up)
        x[:, :-1] = xp[:, 1:]
        self._euler(x[:, -1], xp[:, -1], up[:, -1])
        u[:, :-1] = up[:, 1:]
        u[:, -1] = up[:, -1]
        return x, u

    def _euler(self, out, x, u) -> None:
        """``out = x + h f(x, u)`` for (B, 9) / (B, 4) arrays (:func:`repro.core.dynamics.euler_step`, compiled)."""
        dynamics_kernel.euler_steps_into(out, np.ascontiguousarray(x), np.ascontiguousarray(u), float(self.h),
                                         *self._model)

    def collision_check(self, p_bar: np.ndarray, others_pred: np.ndarray, used: np.ndarray) -> np.ndarray:
        """Stages to constrain (docs/model.md#collision-check): (B, J, N+1) bool.

        ``p_bar`` (B, N+1, 3) shifted own plan, ``others_pred`` (B, J, N+1, 3) constant-velocity
        predictions. A stage l >= 1 is flagged when ||Θ̃_l^{-1}(p̄_l - p̂_j[l])|| < 1 + check_margin;
        mode "first" keeps the first flagged stage of each neighbour, "all" keeps every one, and
        "horizon" constrains every stage regardless of the check.
        """
        mode = self.nmpc.reciprocal_mode
        if mode == "horizon":  # every stage against every sensed UAV (benchmark / IPOPT-equivalent NLP)
            flagged = np.repeat(used[:, :, None], self.N + 1, axis=2)
            flagged[:, :, :2] = False
            return flagged
        d = (p_bar[:, None] - others_pred) / self.theta_tilde
        c = np.sqrt(np.add.reduce(d * d, axis=-1))  # (B, J, N+1): np.linalg.norm's sums, without its dispatch
        flagged = (c < 1.0 + self.nmpc.check_margin) & used[:, :, None]
        # p̂[0] and p̂[1] = p[k] + h v[k] are fixed by the measured state: a constraint there cannot be
        # acted on (the QP leaves those rows unbounded), so the first *flagged* stage is sought from l = 2.
        flagged[:, :, :2] = False
        if mode == "all":
            return flagged
        first = np.zeros_like(flagged)
        any_flag = flagged.any(axis=-1)
        lc = np.argmax(flagged, axis=-1)
        b, j = np.nonzero(any_flag)
        first[b, j, lc[b, j]] = True
        return first

    def prepare(self, inp: ControllerInput):
        """Shift the previous plan, run the collision check and build the step's QP data (local frame).

        Returns
        -------
        origin : (B, 3)  the local frame's origin (each UAV's measured position)
        data : QPData
        x_lin, u_lin : (B, N+1, 9), (B, N, 4)  the shifted plan in the local frame
        rec_active : (B, J, N+1) bool  the constrained (neighbour, stage) pairs
        """
        self._check(inp)
        B, N, J, M = self.B, self.N, self.layout.J, self.layout.M
        have_plan = self._x_plan is not None
        if have_plan:
            x_plan, u_plan = self._x_plan, self._u_plan
            x_bar, u_bar = np.empty_like(x_plan), np.empty_like(u_plan)
        else:  # the first step: a hover roll-out (the kernel only sets its first state)
            x_bar, u_bar = self.shifted_plan(inp.x, inp.u_ref)
            x_plan, u_plan = x_bar, u_bar
        x_lin, x0, x_ref = np.empty_like(x_bar), np.empty((B, NX)), np.empty((B, N + 1, NX))
        obst, p_min, p_max = np.empty((B, M, 3)), np.empty((B, 3)), np.empty((B, 3))
        neighbours, rec_active = np.empty((B, J, N + 1, 3)), np.empty((B, J, N + 1), dtype=np.bool_)
        step_kernel.prepare_into(x_bar, u_bar, x_lin, x0, x_ref, obst, p_min, p_max, neighbours, rec_active,
                                    have_plan, x_plan, u_plan, _f(inp.x), _f(inp.x_ref), _f(inp.obstacles),
                                    _f(inp.others_p), _f(inp.others_v), np.ascontiguousarray(inp.others_used, np.bool_),
                                    self._steps, self.theta_tilde, self.p_min, self.p_max, self._mode,
                                    1.0 + self.nmpc.check_margin, float(self.h), *self._model)
        origin = inp.x[:, :3].copy()
        data = QPData(x0=x0, x_ref=x_ref, u_ref=inp.u_ref, p_min=p_min, p_max=p_max, v_limit=self.v_limit,
                      obstacles=obst, obstacle_used=inp.obstacle_used, neighbours=neighbours, rec_active=rec_active,
                      theta_tilde=self.theta_tilde,
                      u_prev=inp.u_ref if self._u_plan is None else self._u_plan[:, 0])  # the input now applied
        return origin, data, x_lin, u_bar, rec_active

    def finish(self, origin, w_sol, shifted, status, rec_active, *, iterations, sqp_iterations, solve_time_s,
               fallback) -> ControllerOutput:
        """Apply the failure policy, store the plan (absolute frame) and assemble the step's output.

        ``w_sol`` (B, n_var) holds each member's solution in its local frame; ``shifted`` the shifted
        plan ``(x, u)`` that failed members fall back to.
        """
        B, lay = self.B, self.layout
        x_sol, u_sol, s_sol = lay.split(w_sol)  # views: w_sol is this step's own array
        failed = np.array([not st.usable for st in status], dtype=np.bool_)
        if not all(st.usable for st in status):
            if self.solver.on_failure == "raise":
                b = int(np.argmax(failed))
                raise SolverFailure(f"NMPC QP of batch member {b} ended with status {status[b].value} after "
                                    f"{iterations[b]} iterations; set solver.on_failure = \"hold_last\" to apply "
                                    "the shifted previous plan instead, or raise solver.max_iter")
            x_sol[failed], u_sol[failed], s_sol[failed] = shifted[0][failed], shifted[1][failed], 0.0
            self._y = [None if f else y for f, y in zip(failed, self._y, strict=True)]
        u_apply, vmax, fam, n_rec = np.empty((B, NU)), np.empty(B), np.empty(B, np.int64), np.empty(B, np.int64)
        step_kernel.finish_into(u_apply, vmax, fam, n_rec, x_sol, u_sol, s_sol, _f(origin), rec_active,
                                float(self.nmpc.slack_scale), NS, *self._u_box)  # (the box exactly)
        self._x_plan, self._u_plan = x_sol, u_sol
        trace = self.step_trace(origin, shifted[0], x_sol, s_sol) if self.trace else {}
        stats = StepStats(status=status, iterations=iterations, sqp_iterations=sqp_iterations,
                          solve_time_s=solve_time_s, max_slack=vmax, slack_family=fam, n_reciprocal=n_rec,
                          failed=failed, fallback=fallback)
        return ControllerOutput(u=u_apply, x_plan=x_sol, u_plan=u_sol, stats=stats, trace=trace)

    def step_trace(self, origin, x_lin, x_sol, s_sol) -> dict[str, np.ndarray]:
        """What explains an obstacle approach, per member (``sim.trace``; no effect on the control).

        ``obstacle_slack`` (B,) the largest obstacle-row violation the slack absorbed [m];
        ``obstacle_dual`` (B,) the largest obstacle-row multiplier |y| of the sparse solver (NaN when the
        condensed fallback solved the step: it returns no multipliers); ``p_lin1`` (B, 3) the linearisation
        point of stage 1 (the shifted previous plan) and ``p_plan1`` (B, 3) the solution's stage 1, both
        absolute [m]: stage 1 is the prediction of the position ``input_delay + h`` after the measurement.
        """
        rows = self.layout.row_blocks["obstacle"]
        dual = np.array([np.nan if y is None or rows.stop == rows.start else float(np.max(np.abs(y[rows])))
                         for y in self._y])
        slack = s_sol[:, :, 2].max(axis=1) / float(self.nmpc.slack_scale) if self.layout.M else np.zeros(self.B)
        return {"obstacle_slack": np.maximum(slack, 0.0), "obstacle_dual": dual,
                "p_lin1": x_lin[:, 1, :3] + origin, "p_plan1": x_sol[:, 1, :3].copy()}  # (x_sol: absolute already)

    def step(self, inp: ControllerInput) -> ControllerOutput:
        """Solve one control step for the whole batch (RTI: one QP; ``mode = "sqp"``: to convergence)."""
        B, lay = self.B, self.layout
        origin, data, x_lin, u_lin, rec_active = self.prepare(inp)
        shifted = (x_lin, u_lin)  # (read only below: x_lin and u_lin are replaced, never written)
        status: list[QPStatus] = [QPStatus.SOLVED] * B
        iters = np.zeros(B, dtype=np.int64)
        sqp_iters = np.zeros(B, dtype=np.int64)
        times = np.zeros(B)
        fallback = np.zeros(B, dtype=bool)
        n_iter = self.solver.sqp_max_iter if self.solver.mode == "sqp" else 1
        if n_iter == 1 and self.condensed:  # RTI by an active-set solver: the whole batch in arrays
            vals, q, lo, hi = linearise_coo(lay, data, x_lin, u_lin, self.params, self.h, out=self._qp_buffers)
            w_sol = self._rti_condensed(vals, q, lo, hi, u_lin.reshape(B, -1), status, iters, sqp_iters, times)
            return self.finish(origin, w_sol, shifted, status, rec_active, iterations=iters,
                               sqp_iterations=sqp_iters, solve_time_s=times, fallback=fallback)
        w_sol = lay.join(x_lin, u_lin)
        w_qp = w_sol.copy()  # each member's latest QP solution
        rolled = np.zeros(B, dtype=bool)  # the iterate's states are the roll-out of its inputs (SQP)
        active = np.ones(B, dtype=bool)  # still iterating (SQP) and not failed
        for sqp_k in range(n_iter):
            vals, q, lo, hi = linearise_coo(lay, data, x_lin, u_lin, self.params, self.h, out=self._qp_buffers)
            u_guess = u_lin.reshape(B, -1)
            if self.condensed:
                sols = self._solve_condensed(np.nonzero(active)[0], vals, q, lo, hi, u_guess, shift=sqp_k == 0)
            else:
                sols = self._solve_sparse(np.nonzero(active)[0], vals, q, lo, hi, w_sol, u_guess, shift=sqp_k == 0)
            for b, sol in sols:
                iters[b] += sol.iterations
                sqp_iters[b] += 1
                times[b] += sol.solve_time_s
                fallback[b] |= sol.fallback
                status[b] = sol.status
                if not sol.status.usable:
                    active[b] = False
                    continue
                w_qp[b] = sol.x
                if n_iter > 1 and np.max(np.abs(sol.x[: lay.s0] - w_sol[b, : lay.s0])) < self.solver.sqp_tol:
                    active[b] = False
            if n_iter == 1:  # RTI: the QP's solution, as it is
                w_sol = w_qp
                break
            # globalise only far from convergence: near it the full step converges fast, while the
            # merit's kinks at active soft rows would cut it (the Maratos effect, measured: no
            # convergence to 1e-9 in 100 iterations with the search always on)
            took = np.array([b for b, sol in sols if sol.status.usable
                             and np.max(np.abs(sol.x[: lay.s0] - w_sol[b, : lay.s0])) > sqp.LOCAL_STEP],
                            dtype=np.int64)
            if took.size:
                w_sol[took] = self._globalised(took, data, vals, q, lo, hi, w_sol, w_qp, rolled)
            rest = np.setdiff1d([b for b, sol in sols if sol.status.usable], took)
            w_sol[rest] = w_qp[rest]
            rolled[took], rolled[rest] = True, False
            if not active.any():
                break
            x_lin, u_lin, _ = (a.copy() for a in lay.split(w_sol))
        return self.finish(origin, w_sol, shifted, status, rec_active, iterations=iters, sqp_iterations=sqp_iters,
                           solve_time_s=times, fallback=fallback)

    def _globalised(self, members, data: QPData, vals, q, lo, hi, w_lin, w_qp, rolled) -> np.ndarray:
        """Full SQP's next iterates (len(members), n_var): the QP step scaled by :func:`repro.core.sqp.line_search`.

        The states are the Euler roll-out of the accepted inputs, the slacks their violations
        (the iterate is consistent, so its merit is the NLP's objective at it).
        """
        lay = self.layout
        sub = _members(data, members)
        rows = sqp.constraint_rows(lay, vals[members], w_lin[members])
        dec = sqp.model_decrease(lay, q[members], rows, lo[members], hi[members], w_lin[members], w_qp[members])
        x0, u0, _ = lay.split(w_lin[members])
        _, u1, _ = lay.split(w_qp[members])
        # after the first SQP iteration the iterate is a roll-out (below): its states serve the search
        _, u_new, x_new, s_new = sqp.line_search(lay, sub, q[members], u0, u1 - u0, dec, self.h, self.params,
                                                 x_lin=x0, rolled=rolled[members])
        return lay.join(x_new, u_new, s_new)

    def _solve_sparse(self, members, vals, q, lo, hi, w_warm, u_guess, shift: bool):
        """Each member's sparse QP by its backend; unsolved ones go to its dense fallback if it has one."""
        Ax = vals[:, self.layout.csc_perm]
        out = []
        for b in members:
            sol = self.backends[b].solve(q[b], lo[b], hi[b], Ax[b], warm_x=w_warm[b], warm_y=self._y[b])
            dense = getattr(self.backends[b], "dense_fallback", None)
            if sol.status is not QPStatus.SOLVED and dense is not None:
                (_, fb), = self._solve_condensed([b], vals, q, lo, hi, u_guess, shift=shift, solvers=[dense])
                if fb.status.usable:
                    sol = dataclasses.replace(fb, iterations=sol.iterations,
                                              solve_time_s=sol.solve_time_s + fb.solve_time_s, fallback=True)
            if sol.status.usable:
                self._y[b] = sol.y  # None after a condensed fallback: OSQP keeps its own iterate
            out.append((b, sol))
        return out

    def _solve_condensed(self, members, vals, q, lo, hi, u_guess, shift: bool, solvers=None):
        """The condensed QPs of ``members`` (one batched condensing), each solved by its dense solver.

        The previous active set of each member, shifted by one stage at the first QP of a control
        step (as the plan is), warm-starts the active-set solver; the linearisation point
        ``u_guess`` (B, 4N) lets it leave out rows far from their bounds (checked at the solution).
        """
        members = np.asarray(members, dtype=np.int64)
        if members.size == 0:
            return []
        out = []
        for chunk, w, res in self._condensed_chunks(members, vals, q, lo, hi, u_guess, shift, solvers):
            out += [(b, QPSolution(x=w[k], y=None, status=st, iterations=int(it), solve_time_s=res.solve_time_s))
                    for k, (b, st, it) in enumerate(zip(chunk.tolist(), res.status, res.iterations.tolist(),
                                                        strict=True))]
        return out

    def _condensed_chunks(self, members, vals, q, lo, hi, u_guess, shift: bool, solvers=None):
        """:meth:`_solve_condensed`'s work, chunk by chunk: yields ``(members of the chunk, w (K, n_var), DenseBatch)``."""
        solvers = solvers if solvers is not None else [self.backends[b] for b in members]
        for i in range(0, members.size, CONDENSE_CHUNK):  # (chunks keep the dense arrays in cache)
            chunk = members[i : i + CONDENSE_CHUNK]
            w, res = self._condense_and_solve(chunk, vals, q, lo, hi, u_guess, shift, solvers[i : i + CONDENSE_CHUNK])
            yield chunk, w, res

    def _rti_condensed(self, vals, q, lo, hi, u_guess, status, iters, sqp_iters, times) -> np.ndarray:
        """The RTI step of a condensed backend for the whole batch, written into the step's arrays (no per-member
        objects: at n = 1000 they cost more than the bookkeeping they carry). Returns w (B, n_var); the rows
        of members whose QP failed are replaced by :meth:`finish`."""
        w_sol = np.empty((self.B, self.layout.n_var))
        for chunk, w, res in self._condensed_chunks(np.arange(self.B, dtype=np.int64), vals, q, lo, hi, u_guess,
                                                    True):
            m0, m1 = int(chunk[0]), int(chunk[-1]) + 1
            w_sol[m0:m1] = w
            status[m0:m1] = res.status
            iters[m0:m1] += res.iterations
            sqp_iters[m0:m1] += 1
            times[m0:m1] += res.solve_time_s
        return w_sol

    def _condense_and_solve(self, members, vals, q, lo, hi, u_guess, shift, solvers):
        cl = self.condensed_layout
        # a run of consecutive members (always, on the RTI path) is a slice: views instead of gathers
        m0, m1 = int(members[0]), int(members[-1]) + 1
        sel = slice(m0, m1) if m1 - m0 == members.size else members
        fused = getattr(solvers[0], "condense_and_solve", None)
        if fused is not None and shift and isinstance(sel, slice):  # the steps below in one compiled call, if it can
            out = fused(cl, vals, q, lo, hi, members, u_guess[sel], self._act_bounds[sel], self._act_rows[sel],
                        self._act_have[sel], SCREEN_MARGIN)
            if out is not None:
                return out
        cqp = condense(cl, vals, q, lo, hi, members)
        have = self._act_have[sel]
        wb, wr = self._act_bounds[sel], self._act_rows[sel]
        if shift:  # the plan moved one stage: so does its active set
            wb, wr = wb[:, cl.shift_vars], wr[:, cl.shift_rows]
        guess = np.zeros((members.size, cl.nz))
        guess[:, : u_guess.shape[1]] = u_guess[sel]
        rows, cols = screen(cl, cqp, guess, SCREEN_MARGIN, wr, have)
        finite = finite_rows(cl, members.size)
        # one call for all members (their solvers are alike: the controller's backends, or one fallback)
        res = solvers[0].solve_dense_arrays(cqp.H, cqp.f, cqp.z_lo, cqp.z_hi, cqp.C, cqp.lo, cqp.hi, wb, wr, have,
                                            rows=rows, cols=cols, finite=finite)
        usable = [st.usable for st in res.status]
        self._act_have[sel] = usable
        if all(usable):
            self._act_bounds[sel], self._act_rows[sel] = res.bounds, res.flags
        else:
            u = np.array(usable)[:, None]
            self._act_bounds[sel], self._act_rows[sel] = np.where(u, res.bounds, 0), np.where(u, res.flags, 0)
        return expand(cl, cqp, res.z), res


def _members(data: QPData, members: np.ndarray) -> QPData:
    """The rows ``members`` of a batch's QPData (shared fields kept)."""
    per = {f.name: getattr(data, f.name) for f in dataclasses.fields(data)}
    for k in ("x0", "x_ref", "u_ref", "p_min", "p_max", "obstacles", "obstacle_used", "neighbours", "rec_active"):
        per[k] = per[k][members]
    return QPData(**per)
