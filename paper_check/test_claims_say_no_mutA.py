"""C6-C16 and C20 say "no" where a threshold, a tolerance or a premise is crossed (mutation triage, branch mutA).

Each case is built from what the claim means: a flatness reference or a dynamics that is off by just more than
the claim's tolerance (and one just inside it, which must still hold), an ellipsoid that misses the inflated
collision body in one of its radii, an airframe whose drag is not the same along x and y. Where the evaluator
is handed a wrong analysis (a patched support margin or dynamics), the wrong number is exact in binary so the
boundary itself is judged: the claims are strict or inclusive as docs/claims.md says.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from repro.core import dynamics, flatness
from repro.experiments import claims, claims_sim

ROOT = Path(__file__).resolve().parents[1]
CLAIMS_TOML = ROOT / "paper_check" / "claims.toml"


def _ctx(**kw) -> claims.ClaimContext:
    return claims.ClaimContext(config_root=ROOT / "configs", claims_path=CLAIMS_TOML, **kw)


def _one(ctx, cid):
    (r,) = claims.evaluate([cid], ctx)
    assert isinstance(r.code_gives, str) and r.code_gives
    return r


# --------------------------------------------------------------------------------------------------
# C20: the flatness references and (1b)


@pytest.mark.parametrize("offset, holds", [(1.1e-12, False), (0.9e-12, True), (-1.1e-12, False), (0.0, True)])
def test_c20_the_cruise_pitch_within_1e_12_of_the_drag_balance(monkeypatch, offset, holds):
    """theta_r at cruise v* = 1 must be atan(d_x / g) to 1e-12 rad; one just outside fails, one inside holds."""
    ref = flatness.reference_attitude

    def off(*a, **k):
        att, u = ref(*a, **k)
        return att + np.array([0.0, offset, 0.0]), u

    monkeypatch.setattr(claims_sim.flatness, "reference_attitude", off)
    assert _one(_ctx(), "C20").holds is holds


@pytest.mark.parametrize("phi, holds", [(2e-15, False), (-2e-15, False), (1e-15, False), (0.5e-15, True)])
def test_c20_a_cruise_roll_off_zero_breaks_it(monkeypatch, phi, holds):
    """Cruising along x needs no roll: phi_r must be 0 to 1e-15 (strictly: 1e-15 itself fails)."""
    ref = flatness.reference_attitude

    def rolled(*a, **k):
        att, u = ref(*a, **k)
        assert att[0] == 0.0  # the shipped reference: 0 exactly, so phi below is the roll exactly
        return att + np.array([phi, 0.0, 0.0]), u

    monkeypatch.setattr(claims_sim.flatness, "reference_attitude", rolled)
    assert _one(_ctx(), "C20").holds is holds


@pytest.mark.parametrize("delta, holds", [(1.1e-12, False), (0.5e-12, True), (1e-6, False)])
def test_c20_a_dynamics_off_by_more_than_the_tolerance_breaks_it(monkeypatch, delta, holds):
    """The random (a, v, psi) must be realised by (1b) to 1e-12: a model whose acceleration is off by delta."""
    real = dynamics.f

    def off(x, u, p):
        out = np.array(real(x, u, p), copy=True)
        out[..., 3] += delta
        return out

    monkeypatch.setattr(claims_sim, "f", off)
    assert _one(_ctx(), "C20").holds is holds


def test_c20_a_residual_of_exactly_the_tolerance_fails(monkeypatch):
    """With every sample at a = v = 0, psi = 0 the flat inputs realise a = 0 exactly; a model off by exactly 1e-12
    gives a residual of 1e-12, which is not < 1e-12."""

    class Zeros:
        def uniform(self, low, high, size):
            return np.zeros(size)

    monkeypatch.setattr(claims.ClaimContext, "rng", lambda self, stream: Zeros())
    assert _one(_ctx(), "C20").holds is True  # at rest the references are exact
    real = dynamics.f

    def off(x, u, p):
        out = np.array(real(x, u, p), copy=True)
        assert np.all(out[..., 3:6] == 0.0)
        out[..., 4] += 1e-12
        return out

    monkeypatch.setattr(claims_sim, "f", off)
    assert _one(_ctx(), "C20").holds is False


def test_c20_the_drag_balance_is_along_the_cruise_axis(monkeypatch):
    """An airframe with d_y != d_x: the cruise along x is balanced by d_x (theta_r = atan(d_x v*/g)), not d_y."""
    monkeypatch.setattr(claims_sim, "QuadrotorParams", lambda: dynamics.QuadrotorParams(drag=(0.1, 0.3, 0.2)))
    r = _one(_ctx(), "C20")
    assert r.holds is True, r.code_gives
    assert f"theta_r = {np.arctan(0.1 / 9.81):.6f}" in r.code_gives or "atan(d_x v*/g)" in r.code_gives


# --------------------------------------------------------------------------------------------------
# C14: the inflated ellipsoid


def _with_theta(monkeypatch, theta):
    real = claims_sim.ellipsoid_inputs

    def inputs(ctx):
        _, radii = real(ctx)
        return np.asarray(theta, float), radii

    monkeypatch.setattr(claims_sim, "ellipsoid_inputs", inputs)


@pytest.mark.parametrize("theta, holds", [
    ([0.5, 0.5, 0.72], True),  # the paper's shape: theta_a = theta_b < theta_c
    ([0.5, 0.5, 0.5], False),  # a sphere: theta_b < theta_c fails
    ([0.5, 0.5, 0.4], False),  # flattened: theta_b > theta_c
    ([0.4, 0.5, 0.72], False),  # theta_a != theta_b
])
def test_c14_the_order_of_the_semi_axes(monkeypatch, theta, holds):
    _with_theta(monkeypatch, theta)
    r = _one(_ctx(), "C14")
    assert r.holds is holds and r.details["ordered"] is holds  # the margins hold for every theta here


@pytest.mark.parametrize("margin, holds", [(-1e-12, True), (-1.1e-12, False), (0.0, True), (-1e-3, False)])
def test_c14_the_support_margin_tolerance(monkeypatch, margin, holds):
    """Containment to 1e-12 m: a margin of exactly -1e-12 in some direction holds, -1.1e-12 does not."""
    real = claims_sim.ellipsoid.support_margin

    def margins(t_out, theta, r, d):
        m = np.maximum(np.asarray(real(t_out, theta, r, d)), 0.0)
        m[len(m) // 2] = margin
        return m

    monkeypatch.setattr(claims_sim.ellipsoid, "support_margin", margins)
    assert _one(_ctx(), "C14").holds is holds


def test_c14_every_radius_must_be_contained(monkeypatch):
    """The ellipsoid misses the ball only at the largest r_hat: one radius is enough to say no."""
    real = claims_sim.ellipsoid.support_margin
    _, radii = claims_sim.ellipsoid_inputs(_ctx())
    assert len(radii) > 1

    def margins(t_out, theta, r, d):
        m = np.asarray(real(t_out, theta, r, d), float).copy()
        if r == radii.max():
            m[0] = -1e-6
        return m

    monkeypatch.setattr(claims_sim.ellipsoid, "support_margin", margins)
    assert _one(_ctx(), "C14").holds is False


# --------------------------------------------------------------------------------------------------
# The saved-run claims on the synthetic flights of paper_check/test_claims_say_no.py

from paper_check.test_claims_say_no import _at, _verdicts, flights  # noqa: E402,F401  (flights: a fixture)


@pytest.mark.parametrize("over, holds", [(1e-3, True), (1.5e-3, False)])
def test_c11_a_speed_of_v_max_plus_the_1_mm_s_allowance_holds(tmp_path, flights, over, holds):
    """||v|| <= v_max + 1e-3 (the solver's tolerance): a UAV at exactly the allowance holds, beyond it does not."""
    def edit(s, res):
        k = len(res.t) // 4
        res.x[k, 0, 3:6] = (s.scenario.v_max + over, 0.0, 0.0)  # ||(a, 0, 0)|| = a exactly
        res.z_v[k, 0] = res.x[k, 0, 3:6]

    assert _verdicts(tmp_path, flights, _at("hexagon", edit), ids=("C11",))["C11"] is holds


def test_c8_a_flight_that_never_avoids_does_not_show_it(tmp_path, flights):
    """No UAV comes within 1.5 m of a cylinder: 'disturbed during avoidance' is not shown, C8 says no."""
    def edit(s, res):
        res.x[..., 1] += 100.0  # the whole flight far beside the cylinder field
        res.z[..., 1] += 100.0

    assert _verdicts(tmp_path, flights, _at("hexagon", edit), ids=("C8",))["C8"] is False


@pytest.mark.parametrize("where", ["a_x < -1.5", "a_x > 1.5", "v_x < -1.5", "v_x > 1.5", "psi < -2", "psi > 2"])
def test_c20_a_reference_wrong_in_one_part_of_the_envelope_breaks_it(monkeypatch, where):
    """A flatness reference that is right when cruising and accelerating gently forward but off by a microradian of
    pitch when braking hard (a_x < -1.5), accelerating hard, flying fast backwards or forwards (the drag term), or
    yawed far either way: (1b) is not realised there, and the random check over the envelope must find it."""
    flat = flatness.flat_attitude
    var, op, bound = where.split()

    def partly_wrong(a, v, psi, p):
        r = flat(a, v, psi, p)
        val = {"a_x": np.asarray(a)[..., 0], "v_x": np.asarray(v)[..., 0], "psi": np.asarray(psi)}[var]
        bad = val < float(bound) if op == "<" else val > float(bound)
        return r._replace(theta=r.theta + 1e-6 * bad)

    monkeypatch.setattr(claims_sim.flatness, "flat_attitude", partly_wrong)
    assert _one(_ctx(), "C20").holds is False


@pytest.mark.parametrize("short, holds", [(1.1e-12, False), (0.5e-12, True)])
def test_c14_a_ball_larger_than_its_ellipsoid_by_a_picometre(monkeypatch, short, holds):
    """The ball (+) ellipsoid grown by c in every direction (support r||d|| -> (r + c)||d||), c just past the config's
    least margin: the inflated ellipsoid then misses it by `short` in the worst sampled direction, judged per unit
    direction (a margin is a length in metres: directions must be unit vectors)."""
    base = _one(_ctx(), "C14")
    assert base.holds is True
    least = base.details["margins"]  # r_hat -> min margin of the config, >= 0
    real = claims_sim.ellipsoid.support_margin

    def grown(t_out, theta, r, d):
        c = least[float(r)] + short
        return np.asarray(real(t_out, theta, r, d)) - c * np.linalg.norm(d, axis=-1)

    monkeypatch.setattr(claims_sim.ellipsoid, "support_margin", grown)
    assert _one(_ctx(), "C14").holds is holds


@pytest.mark.parametrize("what, amount, holds", [("input", 1e-6, False), ("box", 0.01, False), ("box", 0.0, True)])
def test_c11_below_the_lower_bounds_breaks_it(tmp_path, flights, what, amount, holds):
    """The boxes have two sides: a thrust below T_min, a UAV below the floor p_min (and one exactly on it holds)."""
    def edit(s, res):
        k = len(res.t) // 4
        if what == "input":
            res.u[k, 0, 0] = s.model.params().u_min[0] - amount
        else:
            res.x[k, 0, 2] = s.scenario.p_min[2] - amount
            res.z[k, 0, 2] = res.x[k, 0, 2]

    assert _verdicts(tmp_path, flights, _at("hexagon", edit), ids=("C11",))["C11"] is holds


def test_c8_a_formed_but_not_final_letter_is_judged_by_the_switch_tolerance(tmp_path, flights):
    """The letter A left at 0.9 x 0.15 m per edge at its switch holds (0.15 m per edge before a switch); only the
    last letter, S, must be within 0.05 m at the end."""
    from paper_check.test_claims_say_no import _edges, _incident_edges

    def edit(s, res):
        k = int(np.searchsorted(res.t, s.phases[2].t_start - 1e-9)) - 1
        res.x[k, 0, 0] += 0.9 * 0.15 * _edges(s, 1) / _incident_edges(s, 1, 0)

    assert _verdicts(tmp_path, flights, _at("letters", edit), ids=("C8",))["C8"] is True


def _exactly(s, phase: int, uav: int, per_edge: float | None = None, total: float | None = None):
    """(n, 3) positions of phase ``phase``'s formation with UAV ``uav`` raised by e along z, e chosen so that the
    formation error is exactly ``total`` m, or exactly ``per_edge`` m per edge (the offsets are flat: the other
    edges' errors are 0 exactly, each incident one e exactly)."""
    from repro.core import metrics

    ph = s.phases[phase]
    off, n_e = ph.offsets_array(), len(ph.edges)
    k = sum(uav + 1 in e for e in ph.edges)
    assert not off[:, 2].any()
    target = total if total is not None else per_edge * n_e
    e = target / k
    for _ in range(200):
        p = off.copy()
        p[uav, 2] = e
        eps = float(metrics.formation_error_edges(p[None], off, ph.edges)[0])
        got = eps if total is not None else eps / max(n_e, 1.0)
        want = total if total is not None else per_edge
        if got == want:
            return p
        e = np.nextafter(e, np.inf if got < want else -np.inf)
    raise AssertionError("no exact case")


@pytest.mark.parametrize("where", ["letters_switch", "letters_end"])
def test_c8_a_formation_error_of_exactly_the_tolerance_fails(tmp_path, flights, where):
    """The tolerances are strict: eps_f/|E| of exactly 0.15 m at a letter's switch or 0.05 m at the last letter's end
    is not 'converged'. (The hexagon's 0.05 m cannot be met exactly: no double eps_f has eps_f / 12 == 0.05.)"""
    def edit(s, res):
        if where == "letters_switch":
            k = int(np.searchsorted(res.t, s.phases[1].t_start - 1e-9)) - 1
            res.x[k, :, :3] = _exactly(s, 0, 0, per_edge=0.15)
        else:
            res.x[-1, :, :3] = _exactly(s, 2, 0, per_edge=0.05)

    assert _verdicts(tmp_path, flights, _at("letters", edit), ids=("C8",))["C8"] is False


def test_c8_an_end_error_of_exactly_a_tenth_of_the_avoidance_peak_fails(tmp_path, flights):
    """'Converges afterwards': the end error must be below a tenth of the peak in avoidance; exactly a tenth is not."""
    from paper_check.test_claims_say_no import _expansion

    from repro.core import analysis

    def edit(s, res):
        res.x[..., :3] -= _expansion(s, res.t, 0.3, 10.0)  # a peak of 0.3 m per UAV: eps_f about 3.6 m
        m = analysis.run_metrics(s, res.t, res.x, res.z, res.z_v, res.phase)
        peak = float(m.eps_f[m.min_dim < 1.5].max())
        res.x[-1, :, :3] = _exactly(s, 0, 0, total=0.1 * peak)  # 0.36 m: 0.03 m per edge, below 0.05

    assert _verdicts(tmp_path, flights, _at("hexagon", edit), ids=("C8",))["C8"] is False


def test_c6_quotes_the_paper_mode_ablation_of_the_letters(tmp_path, flights):
    """With a saved letters_first run the row also quotes the letters flown in the paper's 'first' mode."""
    from paper_check.test_claims_say_no import _write

    s, res = flights["letters"]
    _write(tmp_path, "letters_first", s, res)
    v = _verdicts(tmp_path, flights, ids=("C6",))
    assert v["C6"] is True
    (r,) = claims.evaluate(["C6"], claims.ClaimContext(config_root=ROOT / "configs", claims_path=CLAIMS_TOML,
                                                       results_root=tmp_path))
    assert "with the paper's \"first\" mode: min d_ij = " in r.code_gives
