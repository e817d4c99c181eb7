"""Tests of the condensed QP (repro.core.condense), its DAQP solve, and the exact-penalty slack formulation.

Oracles are independent of the code under test: the sparse QP's own rows evaluated on expanded
points (the condensing is a change of variables, so every row and the cost must agree at sampled
points), and Clarabel (interior point, tolerance 1e-10) on the sparse QP and on the hard QP
without slacks.
"""

import dataclasses

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp

from repro.core.condense import CondensedLayout, condense, expand, screen
from repro.core.qp import NS, NU, QPLayout, linearise_coo
from repro.core.scenario import SolverConfig
from repro.core.status import QPStatus
from repro.io.config import load_scenario
from repro.sim.simulate import simulate
from repro.solvers import make_backend
from repro.solvers.daqp_backend import DAQPBackend

from .test_qp import PARAMS, WEIGHTS, H, J, M, N, lin_point, make_data


@pytest.fixture(scope="module")
def layout():
    return QPLayout(N, M, J, WEIGHTS)


def sampled_qp(layout, seed, scale=0.3, shift=(0.0, 0.0)):
    """A sparse QP of the test case at a random linearisation point; the obstacle moved by ``shift``."""
    rng = np.random.default_rng(seed)
    data = make_data(rng)
    data.obstacles[0, 0, :2] += shift
    x_lin, u_lin = lin_point(rng, data, scale=scale)
    vals, q, lo, hi = linearise_coo(layout, data, x_lin, u_lin, PARAMS, H)
    return vals, q, lo, hi


def clarabel_qp(P, q, A, lo, hi, tol=1e-10):
    """min ½xᵀPx + qᵀx s.t. lo <= Ax <= hi by Clarabel (rows with infinite bounds dropped): (x, status)."""
    A = sp.csr_matrix(A)
    eq = np.isfinite(lo) & (lo == hi)
    up = np.isfinite(hi) & ~eq
    dn = np.isfinite(lo) & ~eq
    M_ = sp.vstack([A[eq], A[up], -A[dn]]).tocsc()
    b = np.concatenate([hi[eq], hi[up], -lo[dn]])
    cones = [clarabel.ZeroConeT(int(eq.sum())), clarabel.NonnegativeConeT(int(up.sum() + dn.sum()))]
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = tol
    sol = clarabel.DefaultSolver(sp.triu(sp.csc_matrix(P)).tocsc(), q, M_, b, cones, st).solve()
    return np.array(sol.x), str(sol.status)


def test_condensing_is_a_change_of_variables(layout):
    """At sampled z, the expanded w satisfies the sparse equality rows, the condensed rows with a bound
    equal the sparse rows (a row with none constrains nothing and is left 0), and the two costs differ
    by one constant: rounding-level agreement (1e-9 relative)."""
    cl = CondensedLayout(layout)
    vals, q, lo, hi = sampled_qp(layout, 1)
    cqp = condense(cl, vals, q, lo, hi)
    A = layout.pattern(vals[0, layout.csc_perm]).toarray()
    rb = layout.row_blocks
    eq_rows = np.r_[rb["init"], rb["dyn"]]
    w0 = expand(cl, cqp, np.zeros((1, cl.nz)))[0]  # the affine part a of x = a + G u
    fin = np.isfinite(lo[0, cl.rows])
    bounded = fin | np.isfinite(hi[0, cl.rows])
    assert not bounded.all()  # the case has unused slots
    np.testing.assert_allclose(cqp.lo[0][fin], (lo[0, cl.rows] - A[cl.rows] @ w0)[fin], atol=1e-12)
    rng = np.random.default_rng(2)
    consts = []
    for _ in range(5):
        z = rng.normal(0.0, 1.0, cl.nz)
        w = expand(cl, cqp, z[None])[0]
        np.testing.assert_allclose(A[eq_rows] @ w, lo[0, eq_rows], atol=1e-9)
        np.testing.assert_allclose((cqp.C[0] @ z)[bounded], (A[cl.rows] @ w - A[cl.rows] @ w0)[bounded], atol=1e-9)
        nu = NU * layout.N
        assert not cqp.C[0][~bounded, :nu].any()
        sparse_cost = 0.5 * w @ (layout.pdiag * w) + q[0] @ w
        dense_cost = 0.5 * z @ cqp.H[0] @ z + cqp.f[0] @ z
        consts.append(sparse_cost - dense_cost)
    assert np.ptp(consts) <= 1e-9 * max(1.0, np.abs(consts).max())


@pytest.mark.parametrize("seed", range(6))
def test_daqp_solves_the_sparse_qp(layout, seed):
    """DAQP on the condensed QP = Clarabel (1e-10) on the sparse QP: (x, u) within 1e-6.

    DAQP stops at an exact active set with primal/dual tolerances 1e-6 (its defaults), so its
    solution is that vertex up to rounding; 1e-6 leaves room for Clarabel's 1e-10 relative gap on
    cost entries up to 1e3.
    """
    cl = CondensedLayout(layout)
    vals, q, lo, hi = sampled_qp(layout, 10 + seed, scale=0.5)
    cqp = condense(cl, vals, q, lo, hi)
    ref, status = clarabel_qp(layout.P, q[0], layout.pattern(vals[0, layout.csc_perm]), lo[0], hi[0])
    assert status == "Solved"
    # with every row, and with the rows screened at a guess (here: zero inputs, far from the optimum,
    # so rows are left out that the solution violates and must be added back)
    guesses = (None, np.zeros(cl.nz), np.concatenate([ref[layout.u0 : layout.s0], np.zeros(NS * N)]))
    for guess in guesses:
        rows, cols = (None, None) if guess is None else (r[0] for r in screen(cl, cqp, guess[None], 0.5))
        if guess is not None:
            assert 0 < rows.sum() < np.isfinite(cqp.lo[0]).sum() + np.isfinite(cqp.hi[0]).sum()  # rows left out
        sol = DAQPBackend(SolverConfig()).solve_dense(cqp.H[0], cqp.f[0], cqp.z_lo[0], cqp.z_hi[0], cqp.C[0],
                                                      cqp.lo[0], cqp.hi[0], rows=rows, cols=cols)
        assert sol.status is QPStatus.SOLVED
        w = expand(cl, cqp, sol.z[None])[0]
        assert np.abs(w[: layout.s0] - ref[: layout.s0]).max() <= 1e-6
    # the warm start from its own active set reaches the same point in at most one more iteration
    again = DAQPBackend(SolverConfig()).solve_dense(cqp.H[0], cqp.f[0], cqp.z_lo[0], cqp.z_hi[0], cqp.C[0],
                                                    cqp.lo[0], cqp.hi[0], warm_active=sol.active)
    assert again.iterations <= 1
    np.testing.assert_allclose(again.z, sol.z, atol=1e-9)


def test_a_batch_of_qps_is_solved_as_each_alone(layout):
    """solve_dense_batch over four QPs (screened far from their optimum, so rows are added back in
    further rounds; two warm-started) gives each QP exactly what solving it alone gives: the same
    DAQP calls on the same data, so identical to the bit."""
    cl = CondensedLayout(layout)
    parts = [sampled_qp(layout, 20 + k, scale=0.5) for k in range(4)]
    vals, q, lo, hi = (np.concatenate([p[i] for p in parts]) for i in range(4))
    cqp = condense(cl, vals, q, lo, hi)
    rows, cols = (a.copy() for a in screen(cl, cqp, np.zeros((4, cl.nz)), 0.5))
    backend = DAQPBackend(SolverConfig())
    cold = [backend.solve_dense(cqp.H[k], cqp.f[k], cqp.z_lo[k], cqp.z_hi[k], cqp.C[k], cqp.lo[k], cqp.hi[k],
                                rows=rows[k], cols=cols[k]) for k in range(4)]
    warm = [None, cold[1].active, None, cold[3].active]
    batch = backend.solve_dense_batch(cqp.H, cqp.f, cqp.z_lo, cqp.z_hi, cqp.C, cqp.lo, cqp.hi, warm=warm,
                                      rows=rows, cols=cols)
    for k, got in enumerate(batch):
        alone = backend.solve_dense(cqp.H[k], cqp.f[k], cqp.z_lo[k], cqp.z_hi[k], cqp.C[k], cqp.lo[k], cqp.hi[k],
                                    warm_active=warm[k], rows=rows[k], cols=cols[k])
        assert got.status is alone.status is QPStatus.SOLVED
        assert got.iterations == alone.iterations
        np.testing.assert_array_equal(got.z, alone.z)
        for a, b in zip(got.active, alone.active, strict=True):
            np.testing.assert_array_equal(a, b)
    assert any(c.iterations > 0 for c in cold)


@pytest.mark.parametrize("seed", range(8))
def test_slacks_are_zero_whenever_the_hard_qp_is_feasible(layout, seed):
    """Exact penalty: on sampled QPs (obstacle moved into the path by up to 0.4 m), if the hard QP
    (all slacks fixed at 0) is feasible, the soft QP's optimum has zero slack and the hard optimum's
    (x, u) -- both by Clarabel at 1e-10, so neither OSQP nor DAQP is the oracle. Where the hard QP is
    infeasible, a slack is positive. Slack bound 1e-7 (violation units): Clarabel's interior point
    keeps a slack at ~tol x its scale off zero."""
    rng = np.random.default_rng(100 + seed)
    shift = rng.uniform(-0.4, 0.0, 2)
    vals, q, lo, hi = sampled_qp(layout, 100 + seed, scale=0.5, shift=shift)
    A = layout.pattern(vals[0, layout.csc_perm])
    soft, st_soft = clarabel_qp(layout.P, q[0], A, lo[0], hi[0])
    assert st_soft == "Solved"  # the soft QP is always feasible
    hlo, hhi = lo[0].copy(), hi[0].copy()
    rs = layout.row_blocks["slack"]
    hhi[rs] = 0.0  # s <= 0 with s >= 0: the hard QP
    hard, st_hard = clarabel_qp(layout.P, q[0], A, hlo, hhi)
    s = soft[layout.s0 :] / WEIGHTS.slack_scale
    if st_hard == "Solved":
        assert s.max() <= 1e-7
        assert np.abs(soft[: layout.s0] - hard[: layout.s0]).max() <= 1e-5
    else:
        assert st_hard in ("PrimalInfeasible", "AlmostPrimalInfeasible")
        assert s.max() > 1e-4


def test_slack_multipliers_sit_beside_the_cost_entries(layout):
    """The always-active s >= 0 rows' multipliers are the slack's linear cost minus the constraint's
    pull: at most w_f slack_l1 / slack_scale (<= 1e3 with the shipped weights), the size of the
    Hessian's tracking entries (2-600), not 1e5-1e6."""
    assert WEIGHTS.slack_linear.max() <= 1e3
    assert WEIGHTS.slack_linear.max() <= 2 * layout.pdiag[: layout.s0].max()


def _short(name, backend, steps):
    s = load_scenario(f"configs/scenarios/{name}.toml", overrides={"solver.backend": backend})
    return s, simulate(s, make_backend, steps=steps)


@pytest.mark.parametrize("name, steps, tol", [("hexagon", 60, 1e-3), ("crossing", 40, 2e-3)])
def test_backends_agree_on_short_runs(name, steps, tol):
    """OSQP (eps 1e-6, exact DAQP fallback) and the condensed DAQP path fly the same closed loop:
    every applied input within ``tol`` (OSQP's 1e-6 relative tolerance on gradients of ~1e3, carried
    through the closed loop; observed 4e-4 on both) and positions within 1e-4 m.

    The crossing stops at 40 steps on purpose: from step ~46 its six UAVs squeeze through the
    centre with slacks active (the hard QPs are infeasible), and that symmetric squeeze turns input
    differences of 1e-3 into different manoeuvres (observed |Δu| up to 6 by step 60). Agreement
    there is a matter of the run's metrics, which the benchmark reports per backend."""
    _, a = _short(name, "osqp", steps)
    _, b = _short(name, "daqp", steps)
    assert not a.failed.any() and not b.failed.any()
    assert np.abs(a.u - b.u).max() <= tol
    np.testing.assert_allclose(a.x[..., :3], b.x[..., :3], atol=1e-4)


def test_backend_is_selectable_by_override_and_validated():
    from repro.errors import ConfigError

    s = load_scenario("configs/scenarios/hexagon.toml", overrides={"solver.backend": "daqp"})
    assert s.solver.backend == "daqp"
    assert getattr(make_backend(None, None, s.solver), "condensed", False)
    with pytest.raises(ConfigError, match="backend"):
        load_scenario("configs/scenarios/hexagon.toml", overrides={"solver.backend": "qpoases"})
    osqp = make_backend(QPLayout(N, M, J, WEIGHTS).P, QPLayout(N, M, J, WEIGHTS).pattern(), SolverConfig())
    assert osqp.dense_fallback is not None  # the shipped fallback is the condensed DAQP solve
    assert make_backend(QPLayout(N, M, J, WEIGHTS).P, QPLayout(N, M, J, WEIGHTS).pattern(),
                        dataclasses.replace(SolverConfig(), fallback="none")).dense_fallback is None


def test_condensed_controller_keeps_inputs_in_their_box():
    """The condensed path returns a plan that obeys the hard input box exactly (simple bounds in DAQP)."""
    s, r = _short("hexagon", "daqp", 20)
    lo, hi = s.model.params().u_min, s.model.params().u_max
    assert np.all(r.u >= lo - 1e-9) and np.all(r.u <= hi + 1e-9)


def test_clarabel_fallback_without_clarabel_is_a_one_line_config_error(monkeypatch):
    import sys

    from repro.errors import ConfigError

    monkeypatch.setitem(sys.modules, "clarabel", None)  # as if not installed (it is an optional extra)
    lay = QPLayout(N, M, J, WEIGHTS)
    with pytest.raises(ConfigError, match='solver.fallback = "clarabel" needs the clarabel package'):
        make_backend(lay.P, lay.pattern(), SolverConfig(fallback="clarabel"))


def test_osqp_extension_calls_solve_what_the_wrapper_solves():
    """The backend's direct calls into OSQP's extension give, step after step, the solutions the
    wrapper's public update/solve give (the same data reach the same C code: identical to the bit)."""
    from repro.solvers import osqp_backend

    layout = QPLayout(N, M, J, WEIGHTS)
    settings = SolverConfig()
    fast = osqp_backend.OSQPBackend(layout.P, layout.pattern(), settings)
    public = osqp_backend.OSQPBackend(layout.P, layout.pattern(), settings)
    for seed in range(4):
        vals, q, lo, hi = sampled_qp(layout, seed)
        Ax = vals[:, layout.csc_perm]
        a = fast.solve(q[0], lo[0], hi[0], Ax[0])
        b = public.solve(q[0], lo[0], hi[0], Ax[0])
        public._ext = None  # after the set-up, every update and solve through the wrapper's public calls
        assert fast._ext is not None
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.y, b.y)
        assert (a.status, a.iterations) == (b.status, b.iterations)
