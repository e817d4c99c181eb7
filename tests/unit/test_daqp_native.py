"""DAQP's C routine called from compiled code (repro.solvers.daqp_native) against the ``daqp.solve`` wrapper.

The compiled path must be the wrapper's call to the bit: the same ``daqp_quadprog`` on the same arrays and
settings. Checked on random QPs (hypothesis), on condensed QPs of the controller with screening and warm
starts, on closed loops of the paper's scenarios, and against an independent solver (Clarabel, an
interior-point method, to 1e-10). The struct layout is checked
against the bytes the wrapper itself passes (gdb on the running wrapper), where gdb can attach.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap

import daqp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from repro.core.condense import CondensedLayout, condense, screen
from repro.core.qp import QPLayout
from repro.core.scenario import SolverConfig
from repro.solvers import daqp_native
from repro.solvers.daqp_backend import DAQPBackend

from .test_condense import clarabel_qp, sampled_qp
from .test_qp import WEIGHTS, J, M, N

pytestmark = pytest.mark.skipif(not daqp_native.AVAILABLE, reason=f"native DAQP call unavailable: "
                                                                   f"{daqp_native.REASON}")

INF = 1e30


def native_solve(H, f, A, bu, bl, sense, iter_limit=1000):
    """One native call on fresh arrays (as the wrapper's): ``(x, exit flag, iterations, λ)``."""
    n, mA = f.size, A.shape[0]
    x, lam = np.full(n, np.nan), np.full(bu.size, np.nan)  # (zeroed by the call, as the wrapper's are)
    flag, it = daqp_native._quadprog(np.ascontiguousarray(H).ravel(), f.copy(), np.ascontiguousarray(A).ravel(),
                                     bu.copy(), bl.copy(), sense.copy(), n, mA, x, lam,
                                     daqp_native.settings_block(iter_limit), np.zeros(10, np.int64),
                                     np.zeros(8, np.int64))
    return x, int(flag), int(it), lam


@st.composite
def qps(draw):
    """A strictly convex QP: n variables with simple bounds, mA general rows, some bounds infinite, some rows
    flagged active (a warm start, possibly a bad one)."""
    n = draw(st.integers(1, 8))
    mA = draw(st.integers(0, 10))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    L = rng.normal(size=(n, n))
    H = L @ L.T + draw(st.sampled_from([1e-3, 0.1, 1.0])) * np.eye(n)
    f = rng.normal(size=n) * draw(st.sampled_from([0.1, 1.0, 10.0]))
    A = rng.normal(size=(mA, n))
    m = n + mA
    centre = rng.normal(size=m) * 0.5
    width = rng.uniform(0.0, 2.0, size=m)
    bu, bl = centre + width, centre - width
    bu[rng.random(m) < 0.2] = INF
    bl[rng.random(m) < 0.2] = -INF
    sense = np.where(rng.random(m) < draw(st.sampled_from([0.0, 0.3])), daqp_native.kernels.ACTIVE, 0)
    sense = (sense | np.where((sense > 0) & (rng.random(m) < 0.5), daqp_native.kernels.LOWER, 0)).astype(np.int32)
    return H, f, A, bu, bl, sense


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(qps())
def test_native_call_is_the_wrappers_to_the_bit(qp):
    """Same exit flag and iterations as daqp.solve on any QP, and where it found the optimum (flag 1 or 2) the
    same primal and dual solution, bit for bit. (After another exit DAQP writes no solution: the wrapper then
    returns its output arrays as allocated, uninitialised memory, and the controller discards them, as the
    status is not usable.)"""
    H, f, A, bu, bl, sense = qp
    x, flag, it, lam = native_solve(H, f, A, bu, bl, sense)
    xw, _, flagw, info = daqp.solve(H, f, A, bu.copy(), bl.copy(), sense.copy(), iter_limit=1000)
    assert (flag, it) == (flagw, info["iterations"])
    if flag not in (1, 2):
        return
    np.testing.assert_array_equal(x, xw)
    np.testing.assert_array_equal(lam, info["lam"])


@settings(max_examples=60, deadline=None)
@given(qps())
def test_native_solution_is_the_independent_solvers(qp):
    """Where DAQP reports an optimum from a cold start, Clarabel (interior point, 1e-10) finds the same point
    (1e-5: DAQP stops at its active set within primal/dual tolerances 1e-6); where it reports infeasible,
    Clarabel does too."""
    H, f, A, bu, bl, _ = qp
    n = f.size
    x, flag, _, _ = native_solve(H, f, A, bu, bl, np.zeros(bu.size, np.int32))
    G = np.vstack([np.eye(n), A])
    ref, status = clarabel_qp(H, f, G, np.where(bl <= -INF, -np.inf, bl), np.where(bu >= INF, np.inf, bu))
    if flag in (1, 2):
        assert status == "Solved"
        np.testing.assert_allclose(x, ref, atol=1e-5 * max(1.0, np.abs(ref).max()))
    elif flag == -1:
        assert status in ("PrimalInfeasible", "AlmostPrimalInfeasible")


@pytest.fixture(scope="module")
def layout():
    return QPLayout(N, M, J, WEIGHTS)


@pytest.mark.parametrize("seed", range(4))
def test_condensed_batches_are_the_wrappers_to_the_bit(layout, seed):
    """The backend's rounds (screened far from the optimum, so rows are added back; half warm-started from an
    active set, some of them a wrong one) give the same z, active sets, iterations and status natively and
    through the wrapper."""
    cl = CondensedLayout(layout)
    parts = [sampled_qp(layout, 100 * seed + k, scale=0.5) for k in range(4)]
    vals, q, lo, hi = (np.concatenate([p[i] for p in parts]) for i in range(4))
    cqp = condense(cl, vals, q, lo, hi)
    rows, cols = screen(cl, cqp, np.zeros((4, cl.nz)), 0.5)
    first = DAQPBackend(SolverConfig(), native=False).solve_dense_batch(cqp.H, cqp.f, cqp.z_lo, cqp.z_hi, cqp.C,
                                                                       cqp.lo, cqp.hi, warm=[None] * 4)
    rng = np.random.default_rng(seed)
    wrong = (first[2].active[0], np.where(rng.random(cl.n_rows) < 0.3, 1, 0).astype(np.int32))
    warm = [None, first[1].active, wrong, first[3].active]
    out = [DAQPBackend(SolverConfig(), native=nat).solve_dense_batch(cqp.H, cqp.f, cqp.z_lo, cqp.z_hi, cqp.C,
                                                                     cqp.lo, cqp.hi, warm=warm, rows=rows.copy(),
                                                                     cols=cols.copy())
           for nat in (True, False)]
    for a, b in zip(*out, strict=True):
        assert a.status is b.status
        assert a.iterations == b.iterations
        np.testing.assert_array_equal(a.z, b.z)
        for fa, fb in zip(a.active, b.active, strict=True):
            np.testing.assert_array_equal(fa, fb)


@pytest.mark.parametrize("name, steps", [("hexagon", 40), ("crossing", 60)])
def test_closed_loops_are_the_wrappers_to_the_bit(name, steps, monkeypatch):
    """A paper scenario flown with the native call and with the wrapper: identical inputs and states."""
    from repro.io.config import load_scenario
    from repro.sim.simulate import simulate
    from repro.solvers import daqp_backend, make_backend

    runs = []
    for nat in (True, False):
        monkeypatch.setattr(daqp_native, "AVAILABLE", nat)
        s = load_scenario(f"configs/scenarios/{name}.toml", overrides={"solver.backend": "daqp"})
        runs.append(simulate(s, make_backend, steps=steps))
        assert daqp_backend.make_backend(settings=s.solver).native is nat
    np.testing.assert_array_equal(runs[0].u, runs[1].u)
    np.testing.assert_array_equal(runs[0].x, runs[1].x)


def test_another_daqp_version_falls_back_to_the_wrapper_with_its_reason(monkeypatch):
    """The layout is pinned: with any other DAQP version the native call is not bound, and the reason says so."""
    monkeypatch.setattr(daqp_native.importlib.metadata, "version", lambda name: "0.12.0")
    ok, reason, fn = daqp_native._bind()
    assert not ok and fn is None
    assert "0.12.0" in reason and daqp_native.VERIFIED_VERSION in reason
    monkeypatch.setattr(daqp_native, "AVAILABLE", False)
    assert not DAQPBackend(SolverConfig()).native
    assert not DAQPBackend(SolverConfig(), native=True).native


def test_repeated_calls_free_daqps_workspace():
    """daqp_quadprog allocates and frees its workspace per call: 20,000 calls leave the resident size within
    8 MB of where it was after the first thousand (a leak of one workspace per call, ~2 kB here, would add 40 MB)."""
    rng = np.random.default_rng(0)
    n, mA = 8, 12
    L = rng.normal(size=(n, n))
    H, f, A = L @ L.T + np.eye(n), rng.normal(size=n), rng.normal(size=(mA, n))
    bu, bl = np.full(n + mA, 0.5), np.full(n + mA, -0.5)
    sense = np.zeros(n + mA, np.int32)

    def rss_kb():
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * 4

    for _ in range(1000):
        native_solve(H, f, A, bu, bl, sense)
    before = rss_kb()
    for _ in range(20000):
        native_solve(H, f, A, bu, bl, sense)
    assert rss_kb() - before < 8 * 1024


@pytest.mark.skipif(shutil.which("gdb") is None, reason="gdb not installed")
def test_settings_block_is_the_bytes_the_wrapper_passes(tmp_path):
    """gdb stops the wrapper's own call of daqp_quadprog and reads its DAQPSettings (136 bytes): they are
    :func:`repro.solvers.daqp_native.settings_block`, byte for byte (and the problem struct's sizes sit where
    the layout says)."""
    script = tmp_path / "one.py"
    script.write_text(textwrap.dedent("""
        import numpy as np, daqp
        H = np.array([[2.0, 0.1], [0.1, 1.0]]); A = np.array([[1.0, 1.0]])
        daqp.solve(H, np.array([1.0, -1.0]), A, np.array([1.0, 1.0, 0.5]), np.array([-1.0, -1.0, -0.5]),
                   np.zeros(3, dtype=np.int32), iter_limit=777)
    """))
    cmds = ["set breakpoint pending on", "break daqp_quadprog", f"run {script}", "x/17gx $rdx", "x/2gx $rsi", "kill"]
    args = ["gdb", "-q", "-batch", "-nx"] + [a for c in cmds for a in ("-ex", c)] + [sys.executable]
    out = subprocess.run(args, capture_output=True, text=True, timeout=120).stdout
    words = []
    for line in out.splitlines():
        if line.startswith("0x") and ":\t" in line:
            words += [int(w, 16) for w in line.split(":\t", 1)[1].split()]
    if len(words) != 19:
        pytest.skip(f"gdb could not stop the wrapper here: {out[-300:]!r}")
    np.testing.assert_array_equal(np.array(words[:17], np.uint64),
                                  daqp_native.settings_block(777).view(np.uint64))
    assert words[17] == 2 | (3 << 32)  # n = 2, m = 3
    assert words[18] & 0xFFFFFFFF == 2  # ms = 2 simple bounds
