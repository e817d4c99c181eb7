"""Every verdict C1-C20 says "no" on a case built from what the claim means, and "yes" beside it.

The saved-run claims (C6-C12, C15, C16) are judged on *synthetic* flights written here from the claim's
meaning, not from the evaluators' expressions: the UAVs sit exactly in formation and fly at v* (every claim
holds), then one thing is broken at a time — a pair brought to d_ij = 0.99, a UAV put into a cylinder, a box
excursion of 1 cm, a speed 2 mm/s over v_max, a thrust outside its bound, a failed QP, a formation error left at
1.1x a threshold — and the verdict vector must flip exactly where the broken claim is. Each threshold is pinned
from both sides (0.9x holds, 1.1x does not), so a loosened or tightened tolerance fails a test. The claims about
the theory (C1-C5, C17, C18) get formations that break their premise (a gain below sqrt(Delta), a graph without
spanning tree, a ring in which the spokes are not needed); where the theorem leaves no real counterexample (Xi 1
= 1, sufficiency of the gain bound) the evaluator is handed a wrong analysis and must notice it. C19 is judged on
copies of the shipped log edited as a CSV: a UAV out of the room, one into the pole, a drift in velocity.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from repro.core import analysis
from repro.core.topology import Digraph
from repro.experiments import claims, claims_report, claims_sim, claims_theory
from repro.io import results
from repro.io.config import load_scenario
from repro.sim.simulate import SimResult

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "configs" / "scenarios"
CLAIMS_TOML = ROOT / "paper_check" / "claims.toml"
RUN_CLAIMS = ("C6", "C7", "C8", "C9", "C10", "C11", "C15", "C16")

# --------------------------------------------------------------------------------------------------
# Synthetic flights: exactly in formation at v*, zero tracking error, inputs at the centre of their box


HEXAGON = dict(config="hexagon.toml", over={"sim.duration": 20.0, "scenario.obstacles": [[13.0, 3.0, 0.5]],
                                             "scenario.r_uav": 0.25, "scenario.snapshot_times": [0.0]})
LETTERS = dict(config="letters.toml", over={"scenario.obstacles": [], "scenario.snapshot_times": [0.0]})
CROSSING = dict(config="crossing.toml", over={"sim.duration": 5.0, "scenario.snapshot_times": [0.0]})


def _scenario(spec):
    return load_scenario(SCEN / spec["config"], overrides=spec["over"])


def ideal_flight(s) -> SimResult:
    """The formation of each phase, centred at (3, 0, 1.5) + v* t, velocity v*, z = p, z_v = v."""
    h = s.nmpc.h
    k_end = int(round(s.sim.duration / h))
    t = h * np.arange(k_end + 1)
    starts = np.array([ph.t_start for ph in s.phases])
    phase = np.searchsorted(starts, t + 1e-9, side="right") - 1
    offsets = np.stack([ph.offsets_array() - ph.offsets_array().mean(axis=0) for ph in s.phases])
    v_star = np.asarray(s.scenario.v_star, float)
    n = s.n_agents
    x = np.zeros((k_end + 1, n, 9))
    x[..., :3] = np.array([3.0, 0.0, 1.5]) + t[:, None, None] * v_star + offsets[phase]
    x[..., 3:6] = v_star
    p = s.model.params()
    u = np.broadcast_to(0.5 * (np.asarray(p.u_min) + np.asarray(p.u_max)), (k_end, n, 4)).copy()
    zeros = np.zeros((k_end, n))
    return SimResult(t=t, x=x, u=u, z=x[..., :3].copy(), z_v=x[..., 3:6].copy(), u_f=np.zeros((k_end, n, 3)),
                     phase=phase, status=zeros.astype(int), iterations=np.full((k_end, n), 20),
                     sqp_iterations=np.ones((k_end, n), int), solve_time_s=zeros + 1e-4,
                     step_time_s=np.full(k_end, 3e-4), max_slack=zeros.copy(), slack_family=zeros.astype(int) - 1,
                     n_reciprocal=zeros.astype(int), failed=zeros.astype(bool), fallback=zeros.astype(bool))


def _expansion(s, t, amplitude: float, t0: float, width: float = 1.0) -> np.ndarray:
    """(K+1, n, 3): the hexagon blown up radially by ``amplitude`` m around t0, each UAV along its offset from the
    centre UAV. On the regular hexagon every one of the 12 edges is then off by ``amplitude``: eps_f = 12 a."""
    off = s.phases[0].offsets_array()
    r = np.linalg.norm(off, axis=1, keepdims=True)
    radial = np.divide(off, r, out=np.zeros_like(off), where=r > 0)
    return amplitude * np.exp(-(((t - t0) / width) ** 2))[:, None, None] * radial


def _incident_edges(s, phase: int, uav: int) -> int:
    return sum(uav + 1 in e for e in s.phases[phase].edges)


def _edges(s, phase: int) -> int:
    return len(s.phases[phase].edges)


def _write(root: Path, name: str, s, res) -> None:
    results.save_run(root / name, res, s, summary=analysis.summarize(s, res))


@pytest.fixture(scope="module")
def flights():
    """name -> (Scenario, ideal SimResult with the avoidance disturbance of C8)."""
    hexagon, letters = _scenario(HEXAGON), _scenario(LETTERS)
    hx = ideal_flight(hexagon)
    # UAV 1 passes the cylinder at t = 10 s: the formation opens by 0.6 m (eps_f 7.2 m), then closes
    bump = _expansion(hexagon, hx.t, 0.6, 10.0)
    hx.x[..., :3] += bump
    hx.z += bump  # the reference follows: a formation error, not a tracking error
    return {"hexagon": (hexagon, hx), "letters": (letters, ideal_flight(letters))}


def _ctx(root: Path, config_root: Path = ROOT / "configs", **kw) -> claims.ClaimContext:
    return claims.ClaimContext(config_root=config_root, claims_path=CLAIMS_TOML, results_root=root, **kw)


def _verdicts(tmp_path, flights, edit=None, ids=RUN_CLAIMS) -> dict[str, bool | None]:
    """The verdicts of ``ids`` on the synthetic flights after ``edit(name, s, res)`` (a copy)."""
    for name, (s, res) in flights.items():
        res = SimResult(**{f.name: (np.copy(getattr(res, f.name)) if f.name not in ("info", "trace") else {})
                           for f in dataclasses.fields(SimResult)})
        if edit is not None:
            edit(name, s, res)
        _write(tmp_path, name, s, res)
    out = claims.evaluate(ids, _ctx(tmp_path))
    for r in out:
        _readable(r)
    return {r.id: r.holds for r in out}


ALL_HOLD = dict.fromkeys(RUN_CLAIMS, True)


def test_the_ideal_flight_meets_every_claim(tmp_path, flights):
    s, res = flights["hexagon"]
    m = analysis.run_metrics(s, res.t, res.x, res.z, res.z_v, res.phase)
    assert 0.0 < m.min_dim.min() < 1.5  # an avoidance window
    np.testing.assert_allclose(m.eps_f.max(), 12 * 0.6, rtol=1e-3)  # the disturbance in it, by hand
    assert _verdicts(tmp_path, flights) == ALL_HOLD


def _only(*broken) -> dict:
    return {**ALL_HOLD, **dict.fromkeys(broken, False)}


def _at(name, fn):
    return lambda n, s, res: fn(s, res) if n == name else None


@pytest.mark.parametrize("name", ["hexagon", "letters"])
@pytest.mark.parametrize("d_ij, holds", [(0.99, False), (1.01, True), (0.4, False), (1.0, False)])
def test_c6_a_pair_inside_the_ellipsoid_breaks_it(tmp_path, flights, name, d_ij, holds):
    def edit(s, res):
        k = len(res.t) // 3
        theta = np.asarray(s.nmpc.theta, float)
        # UAV 2 put at d_ij from UAV 1 along z (the other UAVs are >= 1.5 m away in the plane)
        res.x[k, 1, :3] = res.x[k, 0, :3] + np.array([0.0, 0.0, d_ij * theta[2]])
        if d_ij == 1.0:  # exactly on the ellipsoid: z = theta_c and 2 theta_c, whose difference is exact (Sterbenz)
            res.x[k, 0, 2], res.x[k, 1, :3] = theta[2], (*res.x[k, 0, :2], 2 * theta[2])
            assert np.linalg.norm((res.x[k, 1, :3] - res.x[k, 0, :3]) / theta) == 1.0
        res.z[k, :2] = res.x[k, :2, :3]

    v = _verdicts(tmp_path, flights, _at(name, edit), ids=("C6",))
    assert v["C6"] is holds


@pytest.mark.parametrize("d_im, holds", [(-0.01, False), (0.01, True), (0.0, False)])
def test_c7_a_uav_in_a_cylinder_breaks_it(tmp_path, flights, d_im, holds):
    def edit(s, res):
        k = len(res.t) // 4  # away from the avoidance window
        cx, cy, rad = s.obstacles_array()[0]
        res.x[k, 6, :2] = (cx, cy - rad - s.scenario.r_uav - d_im)  # UAV 7 beside the cylinder, d_im from it
        if d_im == 0.0:  # on the inflated surface exactly: 3 - (0.5 + 0.25) and back are exact in binary
            assert np.hypot(*(res.x[k, 6, :2] - (cx, cy))) - (rad + s.scenario.r_uav) == 0.0
        res.z[k, 6] = res.x[k, 6, :3]

    v = _verdicts(tmp_path, flights, _at("hexagon", edit), ids=("C7",))
    assert v["C7"] is holds


@pytest.mark.parametrize("factor, holds", [(1.1, False), (0.9, True)])
def test_c8_the_formation_error_left_at_the_end(tmp_path, flights, factor, holds):
    # eps_f / |E| at T_end = (edges at UAV 1) |e| / |E|: the error e that puts it at factor x 0.05 m
    def edit(s, res):
        e = factor * 0.05 * _edges(s, 0) / _incident_edges(s, 0, 0)
        res.x[-1, 0, 0] += e
        res.z[-1, 0, 0] += e

    v = _verdicts(tmp_path, flights, _at("hexagon", edit), ids=("C8",))
    assert v["C8"] is holds


def test_c8_a_disturbance_that_does_not_decay(tmp_path, flights):
    # the hexagon error at the end is small per edge (0.04 m) but not below a tenth of the avoidance peak (1.5 m)
    def edit(s, res):
        res.x[..., :3] -= _expansion(s, res.t, 0.6, 10.0)  # no disturbance in the window ...
        res.x[-1, 0, 0] += 0.04 * _edges(s, 0) / _incident_edges(s, 0, 0)  # ... and 0.04 m per edge at the end
        res.x[len(res.t) // 2 - 5 : len(res.t) // 2 + 5, 0, 0] += 0.3  # a small one while passing the cylinder

    v = _verdicts(tmp_path, flights, _at("hexagon", edit), ids=("C8",))
    assert v["C8"] is False


@pytest.mark.parametrize("phase, factor, holds", [(0, 1.1, False), (0, 0.9, True), (1, 1.1, False)])
def test_c8_letters_must_be_formed_before_each_switch(tmp_path, flights, phase, factor, holds):
    def edit(s, res):
        k = int(np.searchsorted(res.t, s.phases[phase + 1].t_start - 1e-9)) - 1  # the last sample of the phase
        res.x[k, 0, 0] += factor * 0.15 * _edges(s, phase) / _incident_edges(s, phase, 0)

    v = _verdicts(tmp_path, flights, _at("letters", edit), ids=("C8",))
    assert v["C8"] is holds


@pytest.mark.parametrize("factor, broken", [(1.1, ("C9", "C10", "C15")), (0.9, ())])
def test_c9_c10_c15_errors_at_the_end(tmp_path, flights, factor, broken):
    """At T_end UAV 3 of the letters is off: by factor x 0.05 m/s in velocity (C9, and C15's e_v as z_v does not
    follow), by factor x 0.1 m in position with its reference (C10), and its reference by factor x 0.05 m (C15)."""
    def edit(s, res):
        res.x[-1, 2, 3] += factor * 0.05
        res.x[-1, 2, 1] += factor * 0.1
        res.z[-1, 2, 1] += factor * 0.1 + factor * 0.05
        # the position error counted once per incident edge stays below C8's 0.05 m per edge
        assert factor * 0.1 * _incident_edges(s, 2, 2) / _edges(s, 2) < 0.05

    v = _verdicts(tmp_path, flights, _at("letters", edit))
    assert v == _only(*broken)


@pytest.mark.parametrize("name", ["hexagon", "letters"])
@pytest.mark.parametrize("what, cid", [("track_p", "C15"), ("track_v", "C15"), ("eps_v", "C9"), ("pair", "C10")])
@pytest.mark.parametrize("amount, holds", [("at", False), ("above", False), ("below", True)])
def test_each_end_error_alone_and_at_its_threshold(tmp_path, flights, name, what, cid, amount, holds):
    """One error at T_end in one run, exactly at its threshold (values whose differences are exact in binary:
    the claims are strict), 10 % above or below; the claim must say no at and above."""
    thr = {"C15": 0.05, "C9": 0.05, "C10": 0.1}[cid]
    a = {"at": thr, "above": 1.1 * thr, "below": 0.9 * thr}[amount]

    def edit(s, res):
        if what == "track_p":  # p_z - z_z = 2a - a = a exactly (Sterbenz)
            res.x[-1, 2, 2], res.z[-1, 2, 2] = 2 * a, a
        elif what == "track_v":  # v_y - z_v_y = a - 0
            res.x[-1, 2, 4] = a
        elif what == "eps_v":  # v_y - v*_y = a - 0, with z_v following (no tracking error)
            res.x[-1, 2, 4] = res.z_v[-1, 2, 1] = a
        else:  # every other UAV at z = a, UAV 3 at 2 a: p_i - p_j - delta*_ij = (0, 0, a) to rounding of 1e-16
            res.x[-1, :, 2], res.x[-1, 2, 2] = a, 2 * a
            res.z[-1, :, 2] = res.x[-1, :, 2]

    v = _verdicts(tmp_path, flights, _at(name, edit), ids=(cid,))
    assert v[cid] is holds


@pytest.mark.parametrize("what, amount, holds", [
    ("box", 0.01, False), ("box", 0.0, True), ("speed", 2e-3, False), ("speed", 0.5e-3, True),
    ("input", 1e-6, False), ("input", 0.0, True),
])
def test_c11_a_box_excursion_a_speed_or_an_input_over_its_bound(tmp_path, flights, what, amount, holds):
    def edit(s, res):
        k = len(res.t) // 4
        if what == "box":
            res.x[k, 0, 2] = s.scenario.p_max[2] + amount
            res.z[k, 0, 2] = res.x[k, 0, 2]
        elif what == "speed":
            res.x[k, 0, 3:6] = np.array([1.0, 0.0, 0.0]) * (s.scenario.v_max + amount)
            res.z_v[k, 0] = res.x[k, 0, 3:6]
        else:
            res.u[k, 0, 0] = s.model.params().u_max[0] + amount

    v = _verdicts(tmp_path, flights, _at("hexagon", edit), ids=("C11",))
    assert v["C11"] is holds


@pytest.mark.parametrize("name", ["hexagon", "letters"])
def test_c16_one_failed_qp_breaks_it(tmp_path, flights, name):
    def edit(s, res):
        res.failed[len(res.failed) // 2, 1] = True

    assert _verdicts(tmp_path, flights, _at(name, edit)) == _only("C16")


# --------------------------------------------------------------------------------------------------
# C12: the first-collision check against a constraint at every flagged stage (crossing swap)


def _crossing(first: dict, all_: dict):
    """Synthetic crossing runs; the dicts set the first / all modes' counts."""
    s = _scenario(CROSSING)
    out = {}
    for name, spec in (("crossing_first", first), ("crossing_all", all_)):
        res = ideal_flight(s)
        k = len(res.failed)
        res.n_reciprocal[:] = 0
        res.n_reciprocal[: k // 2] = spec.get("rec", 1)
        res.iterations[:] = spec.get("iters", 20)
        res.fallback[0, : spec.get("fallbacks", 0)] = True
        res.failed[1, : spec.get("failed", 0)] = True
        if spec.get("collide"):
            res.x[k // 3, 1, :3] = res.x[k // 3, 0, :3] + np.array([0.0, 0.0, 0.5 * s.nmpc.theta[2]])
        if "d_ij" in spec:  # UAV 2 stacked over UAV 1 at d_ij; at 1 exactly: z = theta_c and 2 theta_c (exact)
            tz = s.nmpc.theta[2]
            res.x[k // 3, 0, 2] = tz if spec["d_ij"] == 1.0 else res.x[k // 3, 0, 2]
            res.x[k // 3, 1, :3] = (*res.x[k // 3, 0, :2], res.x[k // 3, 0, 2] + spec["d_ij"] * tz)
        out[name] = (s, res)
    return out


@pytest.mark.parametrize("first, all_, holds", [
    ({"rec": 1}, {"rec": 3}, True),  # fewer constraints, same work, both safe
    ({"rec": 3}, {"rec": 3}, False),  # not fewer
    ({"rec": 5}, {"rec": 5 + 1}, True),  # n - 1 = 5 constraints at most: still the check's bound
    ({"rec": 6}, {"rec": 7}, False),  # more than n - 1 constraints in 'first' mode
    ({"rec": 1, "iters": 21}, {"rec": 3, "iters": 20}, False),  # more solver iterations
    ({"rec": 1, "fallbacks": 2}, {"rec": 3, "fallbacks": 1}, False),  # more fallback QPs
    ({"rec": 1, "failed": 1}, {"rec": 3}, False),  # a lower success rate
    ({"rec": 1, "failed": 1}, {"rec": 3, "failed": 2}, True),  # fewer failures than 'all': as reliable
    ({"rec": 1, "collide": True}, {"rec": 3}, False),  # the paper's mode collides: no safe reduction
    ({"rec": 1}, {"rec": 3, "collide": True}, True),  # only 'all' collides: the claim is about 'first'
    ({"rec": 1, "d_ij": 1.0}, {"rec": 3}, False),  # touching (d_ij = 1 exactly) is a collision
    ({"rec": 1, "d_ij": 1.2}, {"rec": 3}, True),  # close but clear: safe
])
def test_c12_fewer_constraints_no_more_work_as_reliable_and_safe(tmp_path, first, all_, holds):
    for name, (s, res) in _crossing(first, all_).items():
        _write(tmp_path, name, s, res)
    (r,) = claims.evaluate(["C12"], _ctx(tmp_path))
    _readable(r)
    assert r.holds is holds, r.code_gives
    for name, spec in (("crossing_first", first), ("crossing_all", all_)):  # the counts it judged, as written
        d = r.details[name]
        assert (d["failed"], d["fallbacks"], d["solves"]) == (spec.get("failed", 0), spec.get("fallbacks", 0),
                                                              res.failed.size)
        assert d["success"] == pytest.approx(1.0 - spec.get("failed", 0) / res.failed.size, rel=1e-15)
    assert ("does not hold as claimed" in r.code_gives) is (not holds)
    assert "(one run each, not judged)" in r.code_gives  # the wall clock is reported, never the judge


# --------------------------------------------------------------------------------------------------
# C13: the locality of the prediction, by behaviour


def test_c13_a_controller_that_reads_a_neighbours_attitude_is_caught(monkeypatch):
    ctx = _ctx(ROOT / "results-unused")
    (good,) = claims.evaluate(["C13"], ctx)
    assert good.holds is True and good.details["identical"] == good.details["checked"]
    from repro.sim import simulate as sim

    step = sim.Swarm.step

    def leaky(self, k, phase, x_meas, z, z_v, views=None, lead=0.0):  # every UAV "hears" the others' attitude
        x = x_meas.copy()
        x[:, 3:6] += 0.1 * x_meas[:, 6:9]
        p, v = x[:, :3], x[:, 3:6]
        return step(self, k, phase, x_meas, z, z_v, (np.broadcast_to(p, (len(p),) + p.shape),
                                                     np.broadcast_to(v, (len(v),) + v.shape)), lead)

    monkeypatch.setattr(sim.Swarm, "step", leaky)
    (bad,) = claims.evaluate(["C13"], _ctx(ROOT / "results-unused"))
    assert bad.holds is False and bad.details["identical"] < bad.details["checked"]


def _stale(which: int):
    """A Swarm.step whose UAVs see the others' positions (which = 0) or velocities (1) as they were at the first
    call of each step k: a controller that does not follow p_j[k] (or v_j[k])."""
    from repro.sim import simulate as sim

    step, seen = sim.Swarm.step, {}

    def stale(self, k, phase, x_meas, z, z_v, views=None, lead=0.0):
        now = (x_meas[:, :3], x_meas[:, 3:6])
        first = seen.setdefault(k, (now[0].copy(), now[1].copy()))
        n = len(x_meas)
        pv, vv = (np.broadcast_to(first[c] if c == which else now[c], (n, n, 3)).copy() for c in (0, 1))
        pv[np.arange(n), np.arange(n)], vv[np.arange(n), np.arange(n)] = now  # its own state: current
        return step(self, k, phase, x_meas, z, z_v, (pv, vv), lead)

    return stale


@pytest.mark.parametrize("which, count", [(0, "p_matters"), (1, "v_matters")])
def test_c13_a_controller_that_does_not_follow_p_j_or_v_j_is_caught(monkeypatch, which, count):
    from repro.sim import simulate as sim

    monkeypatch.setattr(sim.Swarm, "step", _stale(which))
    (bad,) = claims.evaluate(["C13"], _ctx(ROOT / "results-unused"))
    assert bad.holds is False and bad.details[count] == 0
    assert bad.details["identical"] == bad.details["checked"]  # nothing leaks: only the one input is ignored


@pytest.mark.parametrize("steps, holds", [(25, True), (30, False)])
def test_c13_one_neighbour_is_enough(tmp_path, monkeypatch, steps, holds):
    """Two UAVs swapping: UAV 2 is the only other one, and its p and v must matter at 1.25 s, when the collision
    check constrains UAV 1's QP. At 1.5 s no reciprocal constraint is in the QP: the check is not made there, and
    C13 is not shown."""
    root = tmp_path / "configs"
    shutil.copytree(ROOT / "configs", root)
    (root / "scenarios" / "crossing.toml").write_text(
        f'extends = "{(ROOT / "configs" / "scenarios" / "crossing.toml").as_posix()}"\n'
        "[scenario]\nn_agents = 2\ninitial_positions = [[2.5, 0.0, 1.5], [-2.5, 0.0, 1.5]]\n"
        '[[phases]]\nname = "swap"\nt_start = 0.0\noffsets = [[-2.4620194, -0.4341204, 0], [2.4620194, 0.4341204, 0]]\n'
        "edges = [[1, 2], [2, 1]]\npolylines = [[1, 2]]\n")
    check = claims_sim.locality_check
    monkeypatch.setattr(claims_sim, "locality_check", lambda s: check(s, steps=steps))
    r = _one(claims.ClaimContext(config_root=root, claims_path=CLAIMS_TOML), "C13")
    assert r.details["checked"] == 1 and (r.details["reciprocal_in_qp"] > 0) is holds
    assert r.holds is holds and r.details["p_matters"] == r.details["v_matters"] == 1


# --------------------------------------------------------------------------------------------------
# The theory claims on formations that break their premise


@pytest.fixture(scope="module")
def paper_cases():
    ctx = claims.ClaimContext(config_root=ROOT / "configs", claims_path=CLAIMS_TOML)
    return {name: ctx.case(name) for name in claims.PAPER_FORMATIONS}


def _with(paper_cases, **replace):
    cases = dict(paper_cases)
    for name, fields in replace.items():
        cases[name] = dataclasses.replace(cases[name], **fields)
    return claims.ClaimContext(config_root=ROOT / "configs", claims_path=CLAIMS_TOML, cases=cases)


def _one(ctx, cid):
    (r,) = claims.evaluate([cid], ctx)
    _readable(r)
    return r


def _readable(r) -> None:
    """Every verdict comes with what the paper says and what the code gives, as text the report can print."""
    assert isinstance(r.paper_says, str) and r.paper_says and isinstance(r.code_gives, str) and r.code_gives, r.id


def _xi_by_hand(graph: Digraph, gamma: float, h: float) -> np.ndarray:
    """Xi of eq. (5) from its 2 x 2 blocks: I_n (x) A - L (x) B."""
    a = np.asarray(graph.adjacency, float)
    blk_a = np.array([[1 - gamma * h, gamma * h], [gamma * h, 1 - gamma * h]])
    blk_b = np.array([[0.0, 0.0], [h / gamma, 0.0]])
    return np.kron(np.eye(graph.n), blk_a) - np.kron(np.diag(a.sum(1)) - a, blk_b)


@pytest.mark.parametrize("where", ["far_below", "just_below", "at_1_over_h"])
def test_c1_a_gain_outside_the_bound_breaks_it(paper_cases, where):
    hexagon = paper_cases["hexagon"]
    root_delta = math.sqrt(hexagon.graph.max_in_degree)
    # below sqrt(Delta) an entry h (gamma - deg_i / gamma) of Xi is negative; at gamma h = 1 the diagonal is 0
    gamma = {"far_below": 0.3 * root_delta, "just_below": 0.95 * root_delta, "at_1_over_h": 1.0 / hexagon.h}[where]
    xi = _xi_by_hand(hexagon.graph, gamma, hexagon.h)
    assert xi.min() < 0 or np.diag(xi).min() <= 0  # the case does break Xi >= 0 or diag(Xi) > 0
    assert _one(_with(paper_cases, hexagon={"gamma": gamma}), "C1").holds is False


@pytest.mark.parametrize("field, value", [("xi_nonnegative", False), ("xi_positive_diagonal", False),
                                          ("xi_row_sum_error", 2e-12), ("gamma_bound_ok", False)])
def test_c1_each_property_is_judged(paper_cases, monkeypatch, field, value):
    # Xi 1 = 1 and Xi >= 0 hold by the theorem on every admissible gain: the evaluator gets a wrong analysis
    assert _one(_with(paper_cases), "C1").holds is True
    check = claims_theory.theory.check
    monkeypatch.setattr(claims_theory.theory, "check",
                        lambda *a, **k: dataclasses.replace(check(*a, **k), **{field: value}))
    assert _one(_with(paper_cases), "C1").holds is False


def _without_spokes(case):
    return Digraph.from_edges(case.graph.n, [e for e in case.graph.edges if e[0] != 4])


def test_c1_a_row_sum_error_of_exactly_the_tolerance_holds(paper_cases, monkeypatch):
    tol = claims.ClaimContext(claims_path=CLAIMS_TOML).spec("C1").tolerance
    check = claims_theory.theory.check
    monkeypatch.setattr(claims_theory.theory, "check",
                        lambda *a, **k: dataclasses.replace(check(*a, **k), xi_row_sum_error=tol))
    assert _one(_with(paper_cases), "C1").holds is True


def test_c2_c4_a_graph_without_spanning_tree_breaks_them(paper_cases):
    hexagon = paper_cases["hexagon"]
    g = _without_spokes(hexagon)
    dg = nx.DiGraph([(s - 1, d - 1) for s, d in g.edges])
    dg.add_nodes_from(range(g.n))
    assert not any(len(nx.descendants(dg, r)) == g.n - 1 for r in dg)  # networkx: no root reaches everyone
    rng = np.random.default_rng(0)
    ctx = _with(paper_cases, hexagon={"graph": g, "p0": hexagon.p0 + rng.normal(0, 1, hexagon.p0.shape)})
    assert _one(ctx, "C2").holds is False
    assert _one(ctx, "C4").holds is False


def test_c2_the_power_limit_is_judged(paper_cases, monkeypatch):
    monkeypatch.setattr(claims_theory.convergence, "xi_limit_error", lambda *a, **k: 2e-8)  # tolerance 1e-8
    assert _one(_with(paper_cases), "C2").holds is False


def test_c3_a_wrong_xi_graph_breaks_it(paper_cases, monkeypatch):
    assert _one(_with(paper_cases), "C3").holds is True
    def no_edges(a, gamma, h):  # a G-bar without a single edge: no spanning tree, whatever G is
        return Digraph.from_edges(2 * np.shape(getattr(a, "adjacency", a))[0], [])

    monkeypatch.setattr(claims_theory.theory, "xi_graph", no_edges)
    assert _one(_with(paper_cases), "C3").holds is False


@pytest.mark.parametrize("slem_shift", [-2e-3, 2e-3, 0.0])
def test_c4_the_decay_rate_is_the_slem(paper_cases, monkeypatch, slem_shift):
    """The measured decay must match SLEM within 1e-3: a report of a faster SLEM than the flight shows fails."""
    check = claims_theory.theory.check
    monkeypatch.setattr(claims_theory.theory, "check",
                        lambda *a, **k: dataclasses.replace(r := check(*a, **k), slem=r.slem + slem_shift))
    assert _one(_with(paper_cases), "C4").holds is (slem_shift == 0.0)


@pytest.mark.parametrize("shift, holds", [(2e-3, False), (-2e-3, True), (0.5e-3, True)])
def test_c4_the_config_start_rate_is_bounded_by_slem(paper_cases, monkeypatch, shift, holds):
    """The decay from the config's start may be slower than SLEM by at most 1e-3 (it can be faster: a symmetric
    start need not excite the slowest mode); shifting that one rate, not the generic one, must decide."""
    rate, calls = claims_theory._decay_rate, []

    def shifted(err):
        calls.append(1)
        return rate(err) + (shift if len(calls) % 2 == 1 else 0.0)  # the first call per formation: config start

    monkeypatch.setattr(claims_theory, "_decay_rate", shifted)
    assert _one(_with(paper_cases), "C4").holds is holds


@pytest.mark.parametrize("where, size, holds", [("v_all", 0.9e-6, True), ("v_last", 1.1e-6, False),
                                                ("z_last", 1.1e-6, False)])
def test_c4_end_errors_per_uav_at_the_last_sample(paper_cases, monkeypatch, where, size, holds):
    """Every UAV's reference velocity 0.9e-6 m/s off along x at the end: each UAV is within 1e-6 (holds; their norm
    over all UAVs or per axis would not be); 1.1e-6 at the last sample only, in velocity or position, fails."""
    run = claims_theory.reference_run

    def perturbed(case, *a, **k):
        z, z_v = run(case, *a, **k)
        z, z_v = z.copy(), z_v.copy()
        if where == "v_all":
            z_v[-1, :, 0] += size
        elif where == "v_last":
            z_v[-1, 0, 0] += size
        else:
            z[-1, 0, 0] += size
        return z, z_v

    monkeypatch.setattr(claims_theory, "reference_run", perturbed)
    assert _one(_with(paper_cases), "C4").holds is holds


def test_c4_a_slow_formation_is_not_formed_in_60_s(paper_cases):
    # a 30-UAV chain at gamma = 1 (sqrt(Delta)): the tail settles far slower than 60 s, error > 1e-6 m
    n = 30
    chain = Digraph.from_edges(n, [(i, i + 1) for i in range(1, n)])
    hexagon = paper_cases["hexagon"]
    off = np.column_stack([1.5 * np.arange(n), np.zeros(n), np.zeros(n)])
    p0 = np.column_stack([np.zeros(n), 1.5 * np.arange(n), np.full(n, 1.5)])
    ctx = _with(paper_cases, hexagon={"graph": chain, "gamma": 1.0, "offsets": off, "p0": p0})
    z, _ = claims_theory.reference_run(ctx.case("hexagon"))
    err = max(np.linalg.norm(z[-1, i] - z[-1, j] - (off[i] - off[j])) for i in range(n) for j in range(n))
    assert err > 1e-6  # by hand: the chain has not settled
    assert _one(ctx, "C4").holds is False


def test_c5_a_graph_that_keeps_a_tree_without_its_spokes_breaks_it(paper_cases):
    # C5 removes the hexagon's spokes (edges out of UAV 4); with a ring through all seven UAVs a tree remains
    hexagon = paper_cases["hexagon"]
    ring = [(i, i % 7 + 1) for i in range(1, 8)] + [(4, k) for k in (1, 2, 3, 6, 7)]
    g = Digraph.from_edges(7, ring)
    assert _without_spokes(dataclasses.replace(hexagon, graph=g)).has_spanning_tree
    assert _one(_with(paper_cases, hexagon={"graph": g}), "C5").holds is False


def test_c17_says_yes_where_the_printed_law_is_right(paper_cases):
    # with every offset equal (a rendezvous) -delta*_ij = delta*_ij = 0: the printed law reaches the formation
    ctx = _with(paper_cases, hexagon={"offsets": np.zeros((7, 3))}, M={"offsets": np.zeros((9, 3))})
    r = _one(ctx, "C17")
    assert r.holds is True
    # and the report's sentence follows the verdict: no "expected no", a contradicted erratum instead
    sentence = claims_report.outcome_sentence([r])
    assert "expected" not in sentence and sentence.startswith("C17 holds although the cited erratum")
    assert claims_report.outcome_sentence([dataclasses.replace(r, holds=False)]).startswith(
        '"holds = **no**" on C17 (erratum E5) is the expected outcome')
    assert "holds although" not in claims_report.outcome_sentence([dataclasses.replace(r, holds=False)])
    other = dataclasses.replace(r, id="C12", where="contribution 2", holds=False)
    assert claims_report.outcome_sentence([other]) == ("C12 does not hold on this code and no erratum explains it: "
                                                       "see the rows.")
    assert claims_report.outcome_sentence([dataclasses.replace(other, holds=True)]) == ""  # nothing to explain


@pytest.mark.parametrize("right_on", ["hexagon", "M"])
def test_c17_needs_the_printed_law_right_on_every_formation(paper_cases, right_on):
    # the printed law reaches the formation only where all offsets are equal: on one formation it is not enough
    n = len(paper_cases[right_on].offsets)
    assert _one(_with(paper_cases, **{right_on: {"offsets": np.zeros((n, 3))}}), "C17").holds is False


def test_c18_a_counterexample_to_sufficiency_or_a_tight_bound_breaks_it(paper_cases, monkeypatch):
    assert _one(_with(paper_cases), "C18").holds is True
    check = claims_theory.theory.check

    def no_convergence_in_range(adj, gamma, h, **k):  # a (false) analysis: some admissible gain diverges
        r = check(adj, gamma, h, **k)
        g = adj if isinstance(adj, Digraph) else None
        delta = g.max_in_degree if g is not None else int(np.max(np.sum(np.asarray(adj) > 0, axis=1)))
        return dataclasses.replace(r, converges=False) if gamma >= math.sqrt(delta) and r.converges else r

    monkeypatch.setattr(claims_theory.theory, "check", no_convergence_in_range)
    assert _one(_with(paper_cases), "C18").holds is False
    monkeypatch.setattr(claims_theory.theory, "check", check)
    # the bound sqrt(Delta) is tight on a paper formation: then it is "necessary" there, not just sufficient
    monkeypatch.setattr(claims_theory.convergence, "exact_gamma_min", lambda g, h: math.sqrt(g.max_in_degree))
    assert _one(_with(paper_cases), "C18").holds is False


# --------------------------------------------------------------------------------------------------
# C14, C20: the geometry and the flatness references


def test_c14_reads_theta_from_the_config_and_an_unequal_pair_breaks_it(tmp_path):
    root = tmp_path / "configs"
    shutil.copytree(ROOT / "configs", root)
    ctx = claims.ClaimContext(config_root=root, claims_path=CLAIMS_TOML)
    base = _one(ctx, "C14")
    s = load_scenario(root / "scenarios" / "hexagon.toml")
    assert base.holds is True and f"Theta = {list(s.nmpc.theta)}" in base.code_gives
    with (root / "scenarios" / "hexagon.toml").open("a") as fh:
        fh.write("\n[nmpc]\ntheta = [0.6, 0.5, 0.72]\n")  # theta_a != theta_b: theta~_a = theta~_b fails
    r = _one(claims.ClaimContext(config_root=root, claims_path=CLAIMS_TOML), "C14")
    assert r.holds is False and "Theta = [0.6, 0.5, 0.72]" in r.code_gives


def test_c14_an_ellipsoid_that_does_not_contain_the_ball_breaks_it(monkeypatch):
    ctx = claims.ClaimContext(config_root=ROOT / "configs", claims_path=CLAIMS_TOML)
    # the printed formula with a tenth of the ball: smaller than Theta (+) B in some direction
    monkeypatch.setattr(claims_sim.ellipsoid, "outer_semi_axes",
                        lambda theta, r: np.sqrt(np.asarray(theta, float) ** 2 + (0.1 * r) ** 2))
    assert _one(ctx, "C14").holds is False


@pytest.mark.parametrize("bias", [1e-9, 0.0])
def test_c20_a_reference_off_by_a_nanoradian_breaks_it(monkeypatch, bias):
    from repro.core import flatness

    ctx = claims.ClaimContext(config_root=ROOT / "configs", claims_path=CLAIMS_TOML)
    flat = flatness.flat_attitude
    monkeypatch.setattr(claims_sim.flatness, "flat_attitude",
                        lambda *a, **k: (r := flat(*a, **k))._replace(theta=r.theta + bias))
    assert _one(ctx, "C20").holds is (bias == 0.0)


def test_c20_a_cruise_attitude_off_the_drag_balance_breaks_it(monkeypatch):
    from repro.core import flatness

    ctx = claims.ClaimContext(config_root=ROOT / "configs", claims_path=CLAIMS_TOML)
    ref = flatness.reference_attitude
    monkeypatch.setattr(claims_sim.flatness, "reference_attitude",
                        lambda *a, **k: ((att := ref(*a, **k))[0] * np.array([1.0, 1.0 + 1e-9, 1.0]), att[1]))
    assert _one(ctx, "C20").holds is False


# --------------------------------------------------------------------------------------------------
# C19: the replayed hardware log, edited as a CSV


def _edited_log(tmp_path: Path, edit) -> claims.ClaimContext:
    """A copy of the configs and of data/simulated_hardware_tracker.csv with ``edit(frame, t, cells)`` applied to
    every data row (cells as strings; TX, TY, TZ of subject s at columns 5 + 6 s, 6 + 6 s, 7 + 6 s, in mm)."""
    root = tmp_path / "repo"
    shutil.copytree(ROOT / "configs", root / "configs")
    (root / "data").mkdir()
    src = (ROOT / "data" / "simulated_hardware_tracker.csv").read_text().splitlines()
    rate = float(src[1])
    out = src[:5]
    for line in src[5:]:
        cells = line.split(",")
        if cells and cells[0].isdigit():
            edit(int(cells[0]), (int(cells[0]) - 1) / rate, cells)
        out.append(",".join(cells))
    (root / "data" / "simulated_hardware_tracker.csv").write_text("\n".join(out) + "\n")
    return claims.ClaimContext(config_root=root / "configs", claims_path=CLAIMS_TOML)


def _shift(cells, subject: int, axis: int, mm: float) -> None:
    col = 5 + 6 * subject + axis
    if cells[col]:
        cells[col] = f"{float(cells[col]) + mm:.3f}"


def test_c19_holds_on_the_unedited_copy(tmp_path):
    r = _one(_edited_log(tmp_path, lambda f, t, c: None), "C19")
    assert r.holds is True, r.code_gives


@pytest.mark.parametrize("what", ["out_of_room", "into_pole", "drift", "off_formation"])
def test_c19_says_no_on_a_log_that_breaks_it(tmp_path, what):
    s = load_scenario(SCEN / "hardware.toml")

    def edit(frame, t, cells):
        if what == "out_of_room" and 14.0 < t < 15.0:
            _shift(cells, 0, 2, 1000.0 * (s.scenario.p_max[2] + 0.05) - float(cells[7] or 0.0))  # cf1 above the ceiling
        elif what == "into_pole" and 20.0 < t < 20.5 and cells[5]:
            ox, oy, _ = s.scenario.obstacles[0]
            cells[5 + 6 * 4], cells[6 + 6 * 4] = f"{1000 * ox:.3f}", f"{1000 * oy:.3f}"  # cf5 on the pole's axis
        elif what == "drift" and t > 27.0:
            _shift(cells, 3, 1, 1000.0 * 0.05 * (t - 27.0))  # the root drifts at 0.05 m/s sideways: eps_v > 0.02
        elif what == "off_formation":
            _shift(cells, 0, 1, 1000.0 * 0.5)  # cf1 0.5 m off its slot throughout: eps_f / |E| > 0.05 m

    r = _one(_edited_log(tmp_path, edit), "C19")
    assert r.holds is False, r.code_gives


# --------------------------------------------------------------------------------------------------
# The report shows each verdict as it was given


def test_the_report_rows_and_counts_follow_the_verdicts():
    def result(cid, holds):
        return claims.ClaimResult(cid, "somewhere", f"statement {cid}", "paper", "code", holds)

    rows = [result("C1", True), result("C2", False), result("C3", None), result("C4", True)]
    text = claims_report.render_report(rows, [])
    assert "4 claims (docs/claims.md), 3 evaluated: 2 hold, 1 does not." in text
    cells = {line.split("|")[1].strip(): line.split("|")[-2].strip() for line in text.splitlines()
             if line.startswith("| C")}
    assert cells == {"C1": "yes", "C2": "**no**", "C3": "not evaluated", "C4": "yes"}
    two = claims_report.render_report([result("C1", False), result("C2", False)], [])
    assert "2 evaluated: 0 hold, 2 do not." in two


@pytest.mark.parametrize("broken, holds", [(False, True), (True, False)])
def test_the_vehicle_table_judges_the_hardware_flight_too(tmp_path, flights, broken, holds):
    """Under ``<results>/vehicle`` the claims read the hardware scenario beside hexagon and letters: a pair inside
    the ellipsoid in the hardware flight alone must make the vehicle table's C6 say no."""
    root = tmp_path / "vehicle"
    for name, (s, res) in flights.items():
        _write(root, name, s, res)
    hw = load_scenario(ROOT / "configs" / "vehicle" / "hardware.toml",
                       overrides={"sim.duration": 10.0, "scenario.snapshot_times": [0.0]})
    res = ideal_flight(hw)
    if broken:  # UAV 2 at 0.9 of the ellipsoid from UAV 1 along z, once
        k = len(res.t) // 2
        res.x[k, 1, :3] = res.x[k, 0, :3] + np.array([0.0, 0.0, 0.9 * hw.nmpc.theta[2]])
    _write(root, "hardware", hw, res)
    (c6,) = claims.evaluate(("C6",), _ctx(root))
    assert c6.holds is holds and "hardware" in c6.code_gives
