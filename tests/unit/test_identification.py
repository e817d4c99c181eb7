"""Identification: exact recovery of tau, K (and a dead time) on plants whose model is known."""

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from repro.cli import main
from repro.core import identification as idn
from repro.core.dynamics import QuadrotorParams
from repro.core.plant import ModelPlant
from repro.errors import DataFormatError
from repro.io.config import load_scenario
from repro.io.tomlfile import read_toml

H = 0.01


class DelayedPlant(ModelPlant):
    """The toolkit's model behind an input dead time of ``lag`` whole samples (a test plant)."""

    def __init__(self, params, lag: int):
        super().__init__(params, H, 1)
        self.queue = [np.array([[params.g, 0.0, 0.0, 0.0]])] * lag

    def step(self, u, t):
        self.queue.append(np.array(u))
        return super().step(self.queue.pop(0), t)


def _record(plant):
    u = idn.step_test_inputs(idn.StepTestPlan(), H, 1, 9.81)
    x0 = np.zeros((1, 9))
    x0[0, 2] = 1.0
    t, x = idn.run_step_test(plant, x0, u)
    return t, x, u


def test_recovers_tau_and_k_of_the_toolkits_plant_exactly():
    params = QuadrotorParams(tau_phi=0.116, tau_theta=0.09, k_phi=1.0, k_theta=0.8, drag=(0.1, 0.15, 0.2))
    fit = idn.identify(*_record(ModelPlant(params, H, 1)))
    # The plant is the fitted model (RK4 of h/5 on a first-order lag: relative error ~1e-10); what is left
    # is the optimiser's termination, measured at ~2e-6: 1e-5 relative is "exact" with margin.
    assert fit.phi.tau == pytest.approx(0.116, rel=1e-5) and fit.phi.gain == pytest.approx(1.0, rel=1e-5)
    assert fit.theta.tau == pytest.approx(0.09, rel=1e-5) and fit.theta.gain == pytest.approx(0.8, rel=1e-5)
    assert fit.phi.dead_time < 1e-5 and fit.theta.dead_time < 1e-5
    assert fit.phi.r2 > 0.999999 and fit.thrust_tau < 1e-3  # the model's thrust acts at once
    # drag from one-sample velocity predictions with the attitude averaged over a sample: 1 % (measured 0.5 %)
    assert np.allclose(fit.drag, (0.1, 0.15, 0.2), rtol=0.01)


def test_recovers_a_dead_time():
    params = QuadrotorParams()
    fit = idn.identify(*_record(DelayedPlant(params, lag=3)))  # 30 ms
    assert fit.phi.dead_time == pytest.approx(0.03, abs=1e-6)
    assert fit.phi.tau == pytest.approx(0.116, rel=1e-5) and fit.phi.gain == pytest.approx(1.0, rel=1e-5)


def test_lag_response_matches_a_fine_forward_simulation():
    """Independent check of the exact delayed-ZOH solution: Euler with 10^4 sub-steps per sample."""
    rng = np.random.default_rng(0)
    r = rng.uniform(-1, 1, 40)
    tau, k, td, h = 0.1, 0.9, 0.027, 0.01
    y = idn.lag_response(r, 0.2, h, tau, k, td)
    n = 10_000
    dt = h / n
    yy, out = 0.2, [0.2]
    for step in range(40):
        for m in range(n):
            t = step * h + m * dt
            j = int(np.floor((t - td) / h + 1e-9))
            yy += dt * (k * r[max(j, 0)] - yy) / tau
        out.append(yy)
    assert np.allclose(y, out, atol=2e-4)  # forward Euler's O(dt) error: dt / tau ~ 1e-5 per unit change


def test_identify_refuses_a_record_that_does_not_excite_the_axes():
    t = np.arange(31) * 0.05
    x = np.zeros((31, 2, 9))
    u = np.tile([9.81, 0.0, 0.0, 0.0], (30, 2, 1))
    with pytest.raises(DataFormatError, match="phi_ref never changes"):
        idn.identify(t, x, u)


def test_steptest_and_identify_cli_write_a_usable_fragment(tmp_path, capsys):
    out = tmp_path / "st"
    assert main(["steptest", "configs/scenarios/hexagon.toml", "--out", str(out)]) == 0
    frag = tmp_path / "model.toml"
    assert main(["identify", str(out), "--toml", str(frag)]) == 0
    text = capsys.readouterr().out
    assert "tau  116.0 ms" in text and "R^2 1.0000" in text
    data = read_toml(frag)
    assert data["model"]["tau_phi"] == pytest.approx(0.116, rel=1e-5)
    # the model is the plant: the margin is the QP's own approximation margin, plus what the fitted drag (within
    # 1 %) mispredicts at the record's speeds (< 1 m/s) over 0.05 s: <= 1e-4 m/s per channel (measured 3e-5 in all)
    assert data["nmpc"]["speed_margin"] == pytest.approx(idn.APPROXIMATION_SPEED_MARGIN, abs=2e-4)
    # the fragment is a valid overlay of a scenario's [model] and [nmpc]
    cfg = tmp_path / "vehicle.toml"
    cfg.write_text(f'extends = "{Path("configs/scenarios/hexagon.toml").resolve()}"\n' + frag.read_text())
    s = load_scenario(cfg)
    assert s.model.tau_phi == pytest.approx(0.116, rel=1e-5) and s.nmpc.input_delay < 1e-5
    assert load_scenario("configs/scenarios/hexagon.toml").model.tau_phi == 0.116


def test_identify_cli_errors_are_one_line(tmp_path, capsys):
    assert main(["identify", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "steptest.npz" in err
    (tmp_path / "steptest.npz").write_bytes(b"not a zip")
    assert main(["identify", str(tmp_path)]) == 2
    assert "not a readable .npz" in capsys.readouterr().err
    assert main(["steptest", "configs/scenarios/hexagon.toml", "--out", str(tmp_path / "x"),
                 "--angle-step", "0.9"]) == 2
    assert "--angle-step" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------------
# The speed margin: velocity the model mispredicts over h + dead time


def test_velocity_prediction_error_is_zero_when_the_plant_is_the_model():
    params = QuadrotorParams(tau_phi=0.13, tau_theta=0.12, k_phi=0.97, k_theta=1.0, drag=(0.24, 0.24, 0.18))
    t, x, u = _record(ModelPlant(params, H, 1))
    horizontal, vertical = idn.velocity_prediction_error(t, x, u, params, 0.0, 0.05)
    # both sides are RK4 of eq. (1) with the same inputs (pieces of 10 ms, 2 vs 5 sub-steps): ~1e-10 m/s
    assert horizontal < 1e-7 and vertical < 1e-7
    t, x, u = _record(DelayedPlant(params, lag=3))  # and through a known 30 ms dead time
    assert max(idn.velocity_prediction_error(t, x, u, params, 0.03, 0.08)) < 1e-7
    assert idn.speed_margin(0.0, 0.0) == idn.APPROXIMATION_SPEED_MARGIN


class ThrustLagPlant:
    """Eq. (1) (the independent oracle) whose thrust acts through a first-order lag ``tau_T`` (a test plant)."""

    def __init__(self, params, tau_thrust: float, eq1, substeps: int = 50):
        self.params, self.tau, self.f, self.m = params, tau_thrust, eq1, substeps
        self.h, self.n_agents = H, 1

    def reset(self, x0):
        self.x, self.thrust = np.array(x0, dtype=float), self.params.g
        return self.x.copy()

    def step(self, u, t):
        dt = self.h / self.m
        for _ in range(self.m):  # forward Euler of the 10-state system, 0.2 ms steps
            ue = np.array(u[0], dtype=float)
            ue[0] = self.thrust
            self.x[0] = self.x[0] + dt * self.f(self.x[0], ue, self.params)
            self.thrust += dt * (u[0][0] - self.thrust) / self.tau
        return self.x.copy()

    def close(self):
        pass


def test_velocity_prediction_error_of_a_thrust_lag_matches_its_closed_form(eq1):
    params, tau_t, amp, window = QuadrotorParams(), 0.07, 1.0, 0.05
    u = np.tile([params.g, 0.0, 0.0, 0.0], (250, 1, 1))
    u[50:150, 0, 0] += amp
    u[150:250, 0, 0] -= amp
    x0 = np.zeros((1, 9))
    t, x = idn.run_step_test(ThrustLagPlant(params, tau_t, eq1), x0, u)
    horizontal, vertical = idn.velocity_prediction_error(t, x, u, params, 0.0, window)
    # worst window: the reversal (a step of 2 amp from a settled lag) at its start; the lagging thrust is short
    # by 2 amp exp(-s / tau_T), so the vertical velocity by 2 amp tau_T (1 - exp(-window / tau_T)) = 71.4 mm/s.
    # 1 %: the drag acts on the difference too (d_z window / 2 = 0.5 %), Euler's error is ~1e-3 of that.
    assert vertical == pytest.approx(2 * amp * tau_t * (1 - np.exp(-window / tau_t)), rel=0.01)
    assert horizontal < 1e-9  # a level vehicle: thrust moves it vertically only


# --------------------------------------------------------------------------------------------------
# The attitude response as a lag and a resonant pair; the position tube


def test_resonant_response_matches_a_fine_euler_integration():
    """Independent check of the exact delayed-ZOH transition: forward Euler with 2 10^4 sub-steps per sample."""
    rng = np.random.default_rng(1)
    r = rng.uniform(-1, 1, 30)
    tau, omega, zeta, k, td, h = 0.15, 25.0, 0.1, 0.9, 0.013, 0.01
    y = idn.resonant_response(r, 0.1, h, tau, omega, zeta, k, td)
    n = 20_000
    dt = h / n
    pos, vel, w, out = 0.1, 0.0, 0.1, [0.1]
    for step in range(30):
        for m in range(n):
            t = step * h + m * dt
            rk = r[max(int(np.floor((t - td) / h + 1e-9)), 0)]
            pos, vel, w = pos + dt * vel, vel + dt * (omega**2 * (w - pos) - 2 * zeta * omega * vel), \
                w + dt * (k * rk - w) / tau
        out.append(pos)
    assert np.allclose(y, out, atol=5e-4)


def test_on_a_first_order_plant_the_resonant_fit_finds_no_ringing():
    params = QuadrotorParams(tau_phi=0.116, tau_theta=0.116)
    t, x, u = _record(ModelPlant(params, H, 1))
    first = idn.identify(t, x, u).phi
    fit = idn.fit_resonant(u[..., 1], x[..., 6], H, first)
    assert not fit.rings and fit.r2 >= first.r2 - 1e-9
    assert fit.tau == pytest.approx(0.116, rel=0.05)  # the pair, well damped and fast, takes little of the lag


def test_the_tube_is_the_model_plant_margin_when_the_plant_is_the_model():
    params = QuadrotorParams(drag=(0.24, 0.24, 0.18))
    t, x, u = _record(ModelPlant(params, H, 1))
    err = idn.position_prediction_error(t, x, u, params, 0.0, 0.5)
    assert max(err) < 1e-7
    assert idn.tube_margins(err) == pytest.approx((0.03, 0.0), abs=1e-6)
    assert idn.tube_margins((0.02, 0.03)) == pytest.approx((0.05, 0.06))  # horizontal for cylinders; 2 x worst for pairs


def test_rotorpy_crazyflie_rings_where_its_attitude_loop_says_it_must():
    """RotorPy's cmd_ctatt is a PD law (kp_att, kd_att) acting through first-order motors (tau_m): linearised,
    a'' (tau_m s + 1) = -kp (a - r) - kd a', whose characteristic polynomial tau_m s^3 + s^2 + kd s + kp has a real
    pole and a complex pair. The fit, which knows none of this, must find both (frequency and lag within 3 %;
    its damping is lower than the continuous loop's 0.148, as RotorPy evaluates the PD law once per 0.01 s step)."""
    pytest.importorskip("rotorpy")
    from repro.sim.rotorpy_plant import RotorPyPlant

    plant = RotorPyPlant(H, 1)
    p = plant.params
    t, x, u = _record(plant)
    fit = idn.fit_resonant(u[..., 1], x[..., 6], H)
    roots = np.roots([p["tau_m"], 1.0, p["kd_att"], p["kp_att"]])
    pair, real = roots[np.iscomplex(roots)][0], roots[~np.iscomplex(roots)].real[0]
    assert fit.rings and fit.omega == pytest.approx(abs(pair), rel=0.03)
    assert fit.tau == pytest.approx(-1.0 / real, rel=0.03)
    assert fit.zeta < -pair.real / abs(pair) and fit.r2 > 0.9999
    first = idn.identify(t, x, u).phi
    assert first.r2 < 0.99 and first.dead_time > 0.02  # the first-order fit turns the pair's phase into a dead time


# ---------------------------------------------------------------- refusals: no fragment from a record no fit explains
def _write_record(root, t, x, u):
    root.mkdir()
    np.savez(root / "steptest.npz", t=t, x=x, u=u)
    return root


@pytest.mark.parametrize("channel", ["attitude", "velocity"])
def test_identify_refuses_a_record_its_fits_do_not_explain(tmp_path, capsys, channel):
    """The exact plant's record identifies; the same record with the channel's measurements replaced by noise of
    the signal's own size (so no lag, pair, thrust lag or drag can explain it) is refused in one line, and no
    fragment is written."""
    from repro.cli import main

    t, x, u = _record(ModelPlant(QuadrotorParams(), H, 1))
    ok = _write_record(tmp_path / "ok", t, x, u)
    assert main(["identify", str(ok), "--toml", str(tmp_path / "ok.toml")]) == 0
    rng = np.random.default_rng(0)
    bad = x.copy()
    cols = [6, 7] if channel == "attitude" else [3, 4, 5]
    bad[..., cols] = rng.standard_normal(bad[..., cols].shape) * np.abs(x[..., cols]).max()
    rec = _write_record(tmp_path / "bad", t, bad, u)
    capsys.readouterr()
    assert main(["identify", str(rec), "--toml", str(tmp_path / "bad.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no fragment written" in err[0] and "steptest.npz" in err[0]
    assert ("attitude fit" in err[0]) == (channel == "attitude")
    assert not (tmp_path / "bad.toml").exists()


def test_the_rate_weight_is_written_where_the_probe_clips_a_rotor_and_only_there():
    """The toolkit's own plant: no ringing. Its fragment has no du_diag with a clean probe (or none at all), and
    has the weight, with the measurement beside it, when the probe clipped a rotor in one sample of its 110."""
    t, x, u = _record(ModelPlant(QuadrotorParams(), H, 1))
    fit = idn.identify(t, x, u)
    resonant = (idn.fit_resonant(u[..., 1], x[..., 6], H, fit.phi), idn.fit_resonant(u[..., 2], x[..., 7], H, fit.theta))
    assert not any(r.rings for r in resonant)
    for saturation in (None, (0.4, 0.0)):
        assert "du_diag" not in idn.toml_fragment(fit, "rec", resonant=resonant, saturation=saturation)
    text = idn.toml_fragment(fit, "rec", resonant=resonant, saturation=(0.4, 1 / 110))
    line = next(ln for ln in text.splitlines() if ln.startswith("du_diag"))
    assert tomllib.loads(text)["nmpc"]["du_diag"] == list(idn.RATE_WEIGHT)
    assert "0.8 rad attitude step clips the rotors (0.9 % of the probe)" in line


def test_the_probe_is_the_largest_step_the_input_box_allows_and_the_model_plant_records_none():
    u = idn.saturation_probe_inputs(0.4, H, 9.81)
    phi = u[:, 0, 1]
    assert phi.max() == 0.4 and phi.min() == -0.4 and np.abs(np.diff(phi)).max() == pytest.approx(0.8)
    assert np.all(u[:, 0, 0] == 9.81) and np.all(u[:, 0, 2:] == 0.0)
    x0 = np.zeros((1, 9))
    x0[0, 2] = 1.0
    assert idn.run_saturation_probe(ModelPlant(QuadrotorParams(), H, 1), x0, u) is None


def test_the_tube_covers_the_first_constrained_stage_and_a_short_record_is_refused(tmp_path, capsys, monkeypatch):
    """The obstacle and pair rows start at stage 2 (repro/core/qp.py: l = 2..N; stage 1 is fixed by x_0), which
    the loop reaches 2 h + dead time after the measurement: the tube is the misprediction over that window, and the
    whole horizon's is only reported. A record shorter than the longest window is refused in one line."""
    from repro.cli import main

    t, x, u = _record(ModelPlant(QuadrotorParams(), H, 1))
    rec = _write_record(tmp_path / "rec", t, x, u)
    windows = []
    real = idn.position_prediction_error
    monkeypatch.setattr(idn, "position_prediction_error", lambda *a: windows.append(a[-1]) or real(*a))
    assert main(["identify", str(rec), "--control-period", "0.05", "--horizon", "10"]) == 0
    out = capsys.readouterr().out
    js = json.loads(out[out.index("{"):])
    dead = 0.5 * (js["phi"]["dead_time_s"] + js["theta"]["dead_time_s"])
    assert windows == [pytest.approx(2 * 0.05 + dead), pytest.approx(10 * 0.05 + dead)]
    assert js["position_error_m"] == list(real(t, x, u, idn.model_params(idn.identify(t, x, u)), dead, windows[0]))
    assert main(["identify", str(rec), "--horizon", "190", "--toml", str(tmp_path / "f.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "shorter than the prediction window" in err[0] and not (tmp_path / "f.toml").exists()
