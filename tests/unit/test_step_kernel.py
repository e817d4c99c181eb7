"""Tests of repro.core.step_kernel: the compiled shift, prediction, collision check and local frame, and the
step's outputs after the solve.

The oracle is the numpy formulation written out here from the definitions (docs/model.md#collision-check):
the shifted plan with an Euler step of the last state (:func:`repro.core.dynamics.euler_step`), constant-
velocity predictions, the scaled distance ``||Θ̃_l^{-1}(p̄_l - p̂_j[l])||`` against ``1 + check_margin``
from stage 2 on, and positions relative to the measured one. The kernel evaluates the same
expressions in the same order, so the comparison is exact (tolerance 0): any reordering would show.
Random plans place many (neighbour, stage) pairs on both sides of the threshold.
"""

import dataclasses

import numpy as np
import pytest

from repro.core import dynamics
from repro.core.dynamics import QuadrotorParams
from repro.core.rti import ControllerInput, RTIController
from repro.core.scenario import NMPCConfig, SolverConfig
from repro.core.status import QPStatus
from repro.errors import ShapeError
from repro.solvers import make_backend

B, J, M = 3, 4, 2


def _controller(mode: str) -> RTIController:
    nmpc = dataclasses.replace(NMPCConfig(), reciprocal_mode=mode)
    return RTIController(batch=B, params=QuadrotorParams(), nmpc=nmpc, solver=SolverConfig(), p_min=[-5.0, -5.0, 0.2],
                         p_max=[5.0, 5.0, 4.0], v_max=2.0, n_obstacles=M, n_neighbours=J,
                         backend_factory=make_backend)


def _input(rng, N: int) -> ControllerInput:
    x = rng.normal(0.0, 1.0, (B, 9)) * [1, 1, 1, 0.5, 0.5, 0.5, 0.1, 0.1, 0.5]
    return ControllerInput(
        x=x, x_ref=rng.normal(0.0, 1.0, (B, N + 1, 9)), u_ref=np.tile([9.81, 0.0, 0.0, 0.0], (B, 1)),
        obstacles=rng.normal(0.0, 2.0, (B, M, 3)), obstacle_used=rng.random((B, M)) < 0.5,
        # neighbours near the UAV, so that the check flags some stages and not others
        others_p=x[:, None, :3] + rng.normal(0.0, 0.6, (B, J, 3)), others_v=rng.normal(0.0, 0.5, (B, J, 3)),
        others_used=rng.random((B, J)) < 0.8)


def _oracle(ctrl: RTIController, inp: ControllerInput, x_plan, u_plan):
    """The numpy formulation of the step's preparation (independent of the kernel)."""
    N, h = ctrl.N, ctrl.h
    x_bar = np.concatenate([x_plan[:, 1:], dynamics.euler_step(x_plan[:, -1], u_plan[:, -1], h, ctrl.params)[:, None]],
                           axis=1)
    x_bar[:, 0] = inp.x
    u_bar = np.concatenate([u_plan[:, 1:], u_plan[:, -1:]], axis=1)
    pred = inp.others_p[:, :, None, :] + (np.arange(N + 1) * h)[None, None, :, None] * inp.others_v[:, :, None, :]
    rec = ctrl.collision_check(x_bar[:, :, :3], pred, inp.others_used)
    o = inp.x[:, :3]
    x_lin = x_bar.copy()
    x_lin[..., :3] -= o[:, None]
    x_ref = inp.x_ref.copy()
    x_ref[..., :3] -= o[:, None]
    obst = inp.obstacles.copy()
    obst[..., :2] -= o[:, None, :2]
    return x_lin, u_bar, rec, pred - o[:, None, None], x_ref, obst


@pytest.mark.parametrize("mode", ["first", "all", "horizon"])
def test_prepare_equals_the_numpy_formulation(mode):
    rng = np.random.default_rng(7)
    ctrl = _controller(mode)
    N = ctrl.N
    flagged = 0
    for _ in range(5):
        x_plan = rng.normal(0.0, 1.0, (B, N + 1, 9)) * 0.5
        u_plan = np.tile([9.81, 0.0, 0.0, 0.0], (B, N, 1)) + rng.normal(0.0, 0.3, (B, N, 4))
        ctrl._x_plan, ctrl._u_plan = x_plan, u_plan
        inp = _input(rng, N)
        origin, data, x_lin, u_lin, rec = ctrl.prepare(inp)
        want = _oracle(ctrl, inp, x_plan, u_plan)
        for got, exp in zip((x_lin, u_lin, rec, data.neighbours, data.x_ref, data.obstacles), want, strict=True):
            np.testing.assert_array_equal(got, exp)
        np.testing.assert_array_equal(data.x0[:, 3:], inp.x[:, 3:])
        assert not data.x0[:, :3].any()
        np.testing.assert_array_equal(data.p_min, ctrl.p_min - origin)
        np.testing.assert_array_equal(data.p_max, ctrl.p_max - origin)
        flagged += int(rec.sum())
    assert flagged > 0  # the check was exercised, not only its trivial outcome
    if mode == "first":
        assert (rec.sum(axis=-1) <= 1).all()


def test_the_first_step_rolls_out_from_the_measured_state():
    rng = np.random.default_rng(3)
    ctrl = _controller("first")
    inp = _input(rng, ctrl.N)
    _, data, x_lin, u_lin, _ = ctrl.prepare(inp)
    np.testing.assert_array_equal(u_lin, np.broadcast_to(inp.u_ref[:, None], u_lin.shape))
    x = inp.x.copy()
    for l in range(ctrl.N + 1):
        np.testing.assert_array_equal(x_lin[:, l, 3:], x[:, 3:])
        np.testing.assert_array_equal(x_lin[:, l, :3], x[:, :3] - inp.x[:, :3])
        x = dynamics.euler_step(x, inp.u_ref, ctrl.h, ctrl.params)



def test_finish_equals_the_numpy_formulation():
    """The step's outputs against the numpy expressions they replace (exact: the same operations), on
    solutions with no positive slack, with ties of the largest one, and outside the input box."""
    rng = np.random.default_rng(11)
    ctrl = _controller("first")
    N, lay = ctrl.N, ctrl.layout
    for case in range(4):
        w = rng.normal(0.0, 1.0, (B, lay.n_var))
        w[:, lay.n_x : lay.s0] *= 20.0  # inputs beyond the box
        s = w[:, lay.s0 :]
        s[:] = np.abs(s)
        if case == 1:
            s[0] = 0.0  # member 0: no slack in use
        if case == 2:
            s[1, [3, 7]] = s[1].max() + 1.0  # a tie: the first one counts
        origin = rng.normal(0.0, 3.0, (B, 3))
        rec = rng.random((B, J, N + 1)) < 0.3
        x_sol, u_sol, s_sol = lay.split(w.copy())
        viol = s_sol.reshape(B, -1) / ctrl.nmpc.slack_scale
        vmax = viol.max(axis=1)
        out = ctrl.finish(origin, w.copy(), None, [QPStatus.SOLVED] * B, rec, iterations=np.zeros(B, np.int64),
                          sqp_iterations=np.zeros(B, np.int64), solve_time_s=np.zeros(B), fallback=np.zeros(B, bool))
        x_want = x_sol.copy()
        x_want[..., :3] += origin[:, None, :]
        np.testing.assert_array_equal(out.x_plan, x_want)
        np.testing.assert_array_equal(out.u, np.clip(u_sol[:, 0], ctrl.params.u_min, ctrl.params.u_max))
        np.testing.assert_array_equal(out.stats.max_slack, np.maximum(vmax, 0.0))
        np.testing.assert_array_equal(out.stats.slack_family, np.where(vmax > 0, np.argmax(viol, axis=1) % 4, -1))
        np.testing.assert_array_equal(out.stats.n_reciprocal, rec.sum(axis=(1, 2)))
        if case == 1:
            assert out.stats.slack_family[0] == -1 and out.stats.max_slack[0] == 0.0



@pytest.mark.parametrize("field", ["x", "x_ref", "obstacle_used", "others_v", "others_used"])
def test_an_input_of_the_wrong_shape_is_refused_before_the_kernels(field):
    """The kernels do not check bounds: a wrong shape must stop the step with the field's name."""
    ctrl = _controller("first")
    inp = _input(np.random.default_rng(5), ctrl.N)
    bad = getattr(inp, field)
    inp = dataclasses.replace(inp, **{field: np.concatenate([bad, bad[:1]])[: B + 1] if field != "x_ref"
                                      else bad[:, :-1]})
    with pytest.raises(ShapeError, match=f"ControllerInput.{field}: expected shape"):
        ctrl.step(inp)
