"""Tests of repro.replays (pipeline, filters, start, states, metrics, controller, outputs, simulated),
`repro replay` and `repro export-vicon`: log -> CSVs, Savitzky-Golay velocities, resampling with gaps,
time alignment, export -> read round trip, the open-loop controller replay against the run it was made
from, config errors, and C19."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from repro.cli import main
from repro.core import rotations
from repro.errors import ConfigError
from repro.io import results, vicon, vicon_write
from repro.io.config import load_scenario
from repro.io.replay_config import ReplayOptions, load_replay_config
from repro.replays.controller import controller_replay
from repro.replays.filters import interval_average, resample, savgol_derivative, savgol_window_samples
from repro.replays.metrics import C19_EPS_F_PER_EDGE_M, C19_EPS_V_MPS
from repro.replays.pipeline import replay
from repro.replays.simulated import export_run_to_vicon, simulated_log
from repro.replays.start import flight_start
from repro.replays.states import ReplayStates, replay_states
from repro.sim.simulate import Swarm, simulate
from repro.solvers.osqp_backend import make_backend

ROOT = Path(__file__).resolve().parents[2]
HARDWARE = ROOT / "configs" / "scenarios" / "hardware.toml"
REPLAY_CFG = ROOT / "configs" / "replay" / "hardware.toml"
SHIPPED_LOG = ROOT / "data" / "simulated_hardware_tracker.csv"
STEPS = 40  # 2 s of the hardware-like run: start-up transient included, 0.3 s to simulate

# write_vicon keeps 10 significant digits: positions below 2 m (2e3 mm) are off by at most
# 1e-9 m and helical angles by at most 1.6e-9 rad; 1e-8 bounds both (as in test_vicon.py).
WRITE_PRECISION = 1e-8


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A short saved run of the hardware-like scenario (docs/scenarios.md#hardware-like) and its scenario."""
    s = load_scenario(HARDWARE)
    res = simulate(s, make_backend, steps=STEPS)
    run_dir = results.save_run(tmp_path_factory.mktemp("run") / "hw", res, s)
    return s, res, run_dir


def _options(cfg, **kw):
    return dataclasses.replace(cfg, options=dataclasses.replace(cfg.options, **kw))


def _write_log(path, t, pos, quat, missing=None, fmt="tracker"):
    names = [f"cf{i + 1}" for i in range(pos.shape[1])]
    vicon_write.write_vicon(path, t, {nm: (pos[:, i], quat[:, i]) for i, nm in enumerate(names)}, format=fmt,
                      missing_mask=missing)
    return path


# --------------------------------------------------------------------------------------------------
# No config: the two CSVs


def test_replay_without_config_writes_csvs_with_empty_cells_for_missing_samples(tmp_path):
    t = np.arange(30) / 100.0
    pos = np.stack([np.stack([t, 0.5 + 0 * t, 1.0 + 0 * t], axis=1),
                    np.stack([-t, -0.5 + 0 * t, 1.2 + 0 * t], axis=1)], axis=1)
    quat = np.broadcast_to([1.0, 0.0, 0.0, 0.0], (30, 2, 4)).copy()
    missing = np.zeros((30, 2), dtype=bool)
    missing[10:14, 1] = True  # cf2 occluded for 4 frames
    log = _write_log(tmp_path / "tiny.csv", t, pos, quat, missing)
    out = tmp_path / "out"
    assert main(["replay", str(log), "--out", str(out)]) == 0
    with (out / "trajectories.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == vicon.TRAJECTORY_CSV_COLUMNS
    body = [r for r in rows[1:] if r[1] == "cf2"]
    assert len(body) == 30 and len(rows) == 1 + 60
    for k, r in enumerate(body):
        if 10 <= k < 14:
            assert r[2:] == [""] * 7  # every pose cell empty, time and subject kept
        else:
            assert float(r[2]) == pytest.approx(-t[k], abs=WRITE_PRECISION)
    gaps = pd.read_csv(out / "gaps.csv")
    assert tuple(gaps.columns) == vicon.GAP_COLUMNS
    assert gaps.set_index("subject").loc["cf2", "n_gaps"] == 1
    assert gaps.set_index("subject").loc["cf2", "missing_s"] == pytest.approx(0.04)
    assert (out / "replay_trajectories.pdf").is_file() and (out / "replay_trajectories.png").is_file()
    assert not (out / "metrics.csv").exists()  # nothing formation-related without a config


# --------------------------------------------------------------------------------------------------
# Numerics


def test_savgol_velocity_of_a_noisy_quadratic_matches_the_noise_prediction():
    rng = np.random.default_rng(7)
    rate, window_s, sigma = 100.0, 0.25, 1e-3
    t = np.arange(3000) / rate
    a, v0 = np.array([0.3, -0.2, 0.05]), np.array([0.06, 0.0, -0.01])
    p_true = 0.5 * a * t[:, None] ** 2 + v0 * t[:, None]
    v_true = a * t[:, None] + v0
    exact = savgol_derivative(p_true[:, None, :], rate, window_s, 2)[:, 0]
    # an order-2 fit reproduces a quadratic exactly, edges included (mode "interp"); the residual
    # is float rounding of positions up to ~1.4e3 m scaled by rate: below 1e-9 m/s
    np.testing.assert_allclose(exact, v_true, atol=1e-9)
    p_noisy = p_true + rng.normal(0, sigma, p_true.shape)
    noisy = savgol_derivative(p_noisy[:, None, :], rate, window_s, 2)[:, 0]
    n = savgol_window_samples(window_s, rate, 2)
    assert n == 25
    # centre-point slope of a least-squares fit over n samples: std sigma sqrt(12 / (n (n^2 - 1))) rate
    sigma_v = sigma * math.sqrt(12.0 / (n * (n * n - 1))) * rate  # 2.77 mm/s
    inner = (noisy - v_true)[n:-n]
    rms = float(np.sqrt(np.mean(inner ** 2)))
    # 8850 samples correlated over ~25: ~1000 independent ones, so the RMS is within ~3 % of
    # sigma_v (1 sigma); 12 % is four of those
    assert rms == pytest.approx(sigma_v, rel=0.12)
    assert np.abs(inner).max() < 5.5 * sigma_v  # Gaussian: P(|e| > 5.5 sigma) ~ 4e-8 per sample
    assert abs(float(inner.mean())) < 0.2 * sigma_v  # unbiased (a quadratic is fitted exactly)


def test_savgol_runs_are_filtered_separately_and_short_runs_are_nan():
    rate = 100.0
    t = np.arange(200) / rate
    p = np.stack([t ** 2, 2 * t, 0 * t], axis=1)[:, None, :]
    p[90:110] = np.nan  # a gap
    p[150:153] = np.nan
    p[156:160] = np.nan  # leaves a 3-sample island 153-155, too short for an order-2 fit (needs >= 4)
    v = savgol_derivative(p, rate, 0.25, 2)[:, 0]
    assert np.isnan(v[90:110]).all() and np.isnan(v[150:160]).all()
    np.testing.assert_allclose(v[160:, 0], 2 * t[160:], atol=1e-9)  # 40 samples: a full window
    # both sides of the gap are still fitted exactly (no smearing across it); 1e-9: float rounding
    np.testing.assert_allclose(v[:90, 0], 2 * t[:90], atol=1e-9)
    np.testing.assert_allclose(v[110:150, 0], 2 * t[110:150], atol=1e-9)


def test_resampling_interpolates_linearly_and_keeps_long_gaps_nan():
    t = np.arange(0, 1.001, 0.01)
    y = np.stack([3 * t - 1, t], axis=1)
    y[40:60] = np.nan  # 0.40 .. 0.59 s missing
    grid = np.arange(0, 1.0001, 0.05) + 0.0025  # grid points between samples
    out = resample(t, y, grid[:-1])
    inside = (grid[:-1] > 0.39) & (grid[:-1] < 0.60)  # bracketed by a missing sample
    assert np.isnan(out[inside]).all()
    np.testing.assert_allclose(out[~inside, 0], 3 * grid[:-1][~inside] - 1, atol=1e-12)  # linear is exact
    exact = resample(t, y, t[:40])  # on the samples themselves: the samples, NaN neighbours or not
    np.testing.assert_array_equal(exact, y[:40])
    assert np.isnan(resample(t, y, [1.5])).all()  # no extrapolation


def test_replay_states_fill_short_gaps_and_keep_long_ones(run, tmp_path):
    s, res, _ = run
    sim = simulated_log(res.t, res.x, noise_m=0.0, n_gaps=0, rng=np.random.default_rng(0))
    missing = np.zeros_like(sim.missing)
    missing[50:60, 0] = True  # 0.10 s: filled (max_interpolate_gap_s = 0.2)
    missing[100:130, 1] = True  # 0.30 s: kept
    log = vicon.read_vicon(_write_log(tmp_path / "g.csv", sim.t, sim.positions, sim.quaternions, missing))
    cfg = _options(load_replay_config(REPLAY_CFG), start=0.0)
    st = replay_states(log, cfg)
    assert st.valid[:, 0].all()
    k_gap = (st.t > 1.0 - 1e-9) & (st.t < 1.3 - 1e-9)  # grid points on the missing samples 1.00-1.29 s
    assert k_gap.any() and not st.valid[k_gap, 1].any() and st.valid[~k_gap, 1].all()
    assert np.isfinite(st.x_bridged).all()  # the controller's copy is bridged


def test_interval_average_removes_the_control_rate_and_keeps_slow_signals():
    t = np.arange(1000) / 100.0
    fast = np.sin(2 * np.pi * 20.0 * t + 0.3)  # exactly the control rate 1/h = 20 Hz
    slow = 0.1 * t
    out = interval_average((fast + slow)[:, None], 5)[:, 0]
    # a boxcar of one period averages the 20 Hz sine to zero; a linear signal is unchanged
    np.testing.assert_allclose(out[2:-2], slow[2:-2], atol=1e-12)


def test_flight_start_finds_the_root_leaving_hover():
    opts = ReplayOptions()
    t = np.arange(600) / 100.0
    v = np.zeros((600, 3))
    v[300:, 0] = 0.06 * (1 - np.exp(-2.0 * (t[300:] - 3.0)))  # leaves hover at 3.00 s
    v[:, 0] += np.random.default_rng(0).normal(0, 0.002, 600) * (t < 3.0)
    start, rule = flight_start(t, v, [0.06, 0, 0], opts)
    # the last sample at <= 0.1 |v*| before the 0.5 |v*| crossing: rest ends 0.05 s after departure
    assert 3.0 <= start <= 3.06 and rule.startswith("auto")
    start, rule = flight_start(t, 0 * v, [0.06, 0, 0], opts)
    assert start == 0.0 and "never" in rule
    assert flight_start(t, v, [0, 0, 0], opts)[0] == 0.0
    assert flight_start(t, v, [0.06, 0, 0], dataclasses.replace(opts, start=1.5))[0] == 1.5


# --------------------------------------------------------------------------------------------------
# Export -> read round trip


def test_export_read_round_trip_reproduces_the_run(run, tmp_path):
    s, res, run_dir = run
    out = tmp_path / "exact.csv"
    info = export_run_to_vicon(run_dir, out, noise_mm=0.0, n_gaps=0, resolution_mm=None)
    assert info["simulated"] and info["subjects"] == [f"cf{i}" for i in range(1, 8)]
    log = vicon.read_vicon(out)
    t, pos, quat = log.to_arrays(from_t0=True)
    assert log.rate_hz == 100.0 and t.size == STEPS * 5 + 1
    k = np.arange(0, t.size, 5)  # the run's samples fall on every fifth frame
    np.testing.assert_allclose(pos[k], res.x[..., :3], atol=WRITE_PRECISION)
    np.testing.assert_allclose(rotations.euler_zyx_from_quaternion(quat[k]), res.x[..., 6:9], atol=WRITE_PRECISION)


def test_export_adds_the_requested_noise_and_gaps(run, tmp_path):
    s, res, run_dir = run
    out = tmp_path / "noisy.csv"
    assert main(["export-vicon", str(run_dir), "--format", "nexus", "--out", str(out), "--noise-mm", "1.0",
                 "--gaps", "2", "--seed", "5", "--resolution-mm", "0.001"]) == 0
    log = vicon.read_vicon(out)
    assert log.format == "nexus" and log.pose_section == "Segments"
    _, pos, _ = log.to_arrays(from_t0=True)
    exact = simulated_log(res.t, res.x, noise_m=0.0, n_gaps=0, rng=np.random.default_rng(0)).positions
    err = (pos - exact)[np.isfinite(pos)]
    # 7 x 3 x ~1400 samples of N(0, 1 mm): the sample std is within 2 % of 1 mm (1 sigma 0.5 %)
    assert float(np.std(err)) == pytest.approx(1e-3, rel=0.02)
    assert abs(float(err.mean())) < 1e-4
    assert int(log.gaps["n_gaps"].sum()) == 2
    longest = log.gaps["longest_gap_s"][log.gaps["n_gaps"] > 0]
    assert ((longest >= 0.05 - 1e-9) & (longest <= 0.3 + 1e-9)).all()


# --------------------------------------------------------------------------------------------------
# Controller replay


def _states_from_run(s, res):
    n = s.n_agents
    return ReplayStates(t=res.t, x=res.x, x_bridged=res.x, phase=res.phase, t_start=0.0, start_rule="test",
                           subjects=tuple(f"cf{i + 1}" for i in range(n)), attitude_source="log",
                           implied_tilt_ref=np.full(res.x.shape[:2] + (2,), np.nan), raw_t=res.t,
                           raw_p=res.x[..., :3], raw_v=res.x[..., 3:6], rate_hz=20.0)


def test_controller_replay_on_the_run_states_reproduces_the_run_inputs(run):
    s, res, _ = run
    cfg = _options(load_replay_config(REPLAY_CFG), reference_init="rest")  # A2, as the simulation
    c = controller_replay(cfg, _states_from_run(s, res), make_backend)
    # the same controller code, fed the same states, references and warm starts in the same order:
    # the same floating-point operations, so equal to the last bit (1e-12 leaves room for nothing else)
    np.testing.assert_allclose(c.u, res.u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(c.u_f, res.u_f, rtol=0, atol=1e-12)
    np.testing.assert_allclose(c.z, res.z, rtol=0, atol=1e-12)
    assert not c.skipped.any() and (c.active >= -1).all()
    assert (c.active[..., 0] <= 4 * s.nmpc.horizon).all()  # at most every input bound of the horizon


def test_controller_replay_of_a_noise_free_log_gives_the_run_inputs(run, tmp_path):
    s, res, _ = run
    sim = simulated_log(res.t, res.x, noise_m=0.0, n_gaps=0, rng=np.random.default_rng(0), lead_in_s=0.5)
    log = _write_log(tmp_path / "nf.csv", sim.t, sim.positions, sim.quaternions)
    # order 3 over 0.07 s: the positions are piecewise cubic (Hermite), so the velocity error is
    # the fit's residual across the control steps; start at the run's own t = 0 (after the hover)
    cfg = _options(load_replay_config(REPLAY_CFG), start=sim.run_start_s, savgol_order=3,
                   savgol_window_s=0.07, reference_init="rest")
    out = replay(log, cfg)
    st, c = out.states, out.controller
    K = res.u.shape[0]
    assert c.u.shape[0] == K
    np.testing.assert_allclose(st.x[..., :3], res.x[..., :3], atol=WRITE_PRECISION)
    np.testing.assert_allclose(st.x[..., 6:], res.x[..., 6:], atol=WRITE_PRECISION)
    dv = float(np.abs(st.x[..., 3:6] - res.x[..., 3:6]).max())
    assert dv < 5e-3  # interpolation + derivative residual; 1.9 mm/s measured in the start-up transient
    # how much one NMPC step moves its inputs per m/s of velocity error (finite difference, fresh
    # controllers, at the run's first state): about 8 (thrust) and 6 rad per m/s (tilt)
    x0, z0, zv0 = res.x[0], res.x[0, :, :3], np.zeros((s.n_agents, 3))
    u0 = Swarm(s, make_backend).step(0, 0, x0, z0, zv0)[0]
    x1 = x0.copy()
    x1[:, 3] += 1e-2
    gain = float((np.abs(Swarm(s, make_backend).step(0, 0, x1, z0, zv0)[0] - u0) / 1e-2).max())
    du = np.abs(c.u - res.u)
    # a velocity error dv moves the inputs by about gain x dv; the warm start carries a step's
    # difference into the next ones, so allow 5x that at the worst step and 1x for the median
    assert float(du.max()) < 5 * gain * dv
    assert float(np.median(du)) < gain * dv


# --------------------------------------------------------------------------------------------------
# Replay config errors


@pytest.mark.parametrize("edit, key", [
    (lambda t: t.replace("[replay]", "[replay]\nsmoothing = 3"),
     "replay: unknown key 'smoothing'; allowed: c19_time_s, max_interpolate_gap_s"),
    (lambda t: t.replace("cf7 = 7", ""), "subjects: expected a subject for every UAV"),
    (lambda t: t.replace("cf7 = 7", "cf7 = 6"), "subjects.cf7"),
    (lambda t: t.replace("cf7 = 7", "cf7 = 8"), "subjects.cf7: expected a UAV id"),
    (lambda t: t.replace("savgol_order = 2", "savgol_order = 2.5"), "replay.savgol_order"),
    (lambda t: t.replace('start = "auto"', "start = -1"), "replay.start"),
    (lambda t: t.replace('start = "auto"', 'start = "soon"'), "replay.start"),
    (lambda t: t.replace("savgol_window_s = 0.25", "savgol_window_s = 0"), "replay.savgol_window_s"),
    (lambda t: t.replace('"../scenarios/hardware.toml"', '"../scenarios/nowhere.toml"'),
     "scenario: expected an"),
    (lambda t: "colour = 'red'\n" + t, "bad.toml: unknown key 'colour'; allowed: replay, scenario, subjects"),
])
def test_bad_replay_config_errors_name_the_file_and_key(tmp_path, edit, key):
    (tmp_path / "replay").mkdir()
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "scenarios" / "hardware.toml").write_text(
        HARDWARE.read_text().replace('extends = "../base.toml"',
                                     f'extends = "{ROOT / "configs" / "base.toml"}"'))
    path = tmp_path / "replay" / "bad.toml"
    text = REPLAY_CFG.read_text()
    path.write_text(edit(text))
    assert edit(text) != text
    with pytest.raises(ConfigError) as exc:
        load_replay_config(path)
    assert str(exc.value).startswith(f"{path}: ") and key in str(exc.value)


def test_subject_missing_from_the_log_names_config_and_key(run, tmp_path):
    s, res, run_dir = run
    log = tmp_path / "log.csv"
    export_run_to_vicon(run_dir, log, noise_mm=0.0, n_gaps=0, subject_prefix="uav")
    assert main(["replay", str(log), "--config", str(REPLAY_CFG), "--out", str(tmp_path / "o")]) == 2
    with pytest.raises(ConfigError, match=r"hardware\.toml: subjects\.cf1: expected a subject of the log"):
        replay(log, REPLAY_CFG)


# --------------------------------------------------------------------------------------------------
# CLI with a config, and C19 on the shipped log


def test_cli_replay_with_config_writes_metrics_controller_and_summary(run, tmp_path):
    s, res, run_dir = run
    log = tmp_path / "sim_tracker.csv"
    assert main(["export-vicon", str(run_dir), "--out", str(log), "--gaps", "1", "--seed", "2"]) == 0
    out = tmp_path / "replay"
    assert main(["replay", str(log), "--config", str(REPLAY_CFG), "--out", str(out), "--no-progress",
                 "--no-figures"]) == 0
    metrics = pd.read_csv(out / "metrics.csv")
    assert {"t_s", "eps_f_m", "eps_f_per_edge_m", "min_dij", "min_dim_m",
            "eps_v_7_mps"} <= set(metrics.columns)
    np.testing.assert_allclose(np.diff(metrics["t_s"]), s.nmpc.h, atol=1e-9)
    ctrl = pd.read_csv(out / "controller_replay.csv")
    assert len(ctrl) == (len(metrics) - 1) * s.n_agents
    assert {"thrust_cmd", "phi_cmd", "theta_cmd", "phi_log", "tilt_cmd", "n_active", "active_inputs",
            "status", "reference_drift_m"} <= set(ctrl.columns)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["alignment"]["steps"] == len(metrics) - 1
    assert set(summary["c19"]) >= {"eps_f_per_edge_m", "max_eps_v_mps", "box_excursion_m", "min_dim_m",
                                   "holds"}
    assert summary["controller"]["failed_solves"] == 0


def test_c19_holds_on_the_shipped_simulated_log():
    import repro.experiments.claims_replay  # noqa: F401  (registers C19)
    from repro.experiments.claims import ClaimContext, evaluate

    assert SHIPPED_LOG.is_file() and SHIPPED_LOG.stat().st_size < 2_000_000
    ctx = ClaimContext(config_root=ROOT / "configs", claims_path=ROOT / "paper_check" / "claims.toml")
    (r,) = evaluate(["C19"], ctx)
    c = repro.experiments.claims_replay.hardware_replay(ctx).summary["c19"]
    assert r.holds is True and "simulated" in r.code_gives
    assert c["eps_f_per_edge_m"] < C19_EPS_F_PER_EDGE_M and c["max_eps_v_mps"] < C19_EPS_V_MPS
    assert c["min_dim_m"] > 0 and c["box_excursion_m"] == 0.0


def test_replay_figures_have_the_paper_panels_and_file_stems(run, tmp_path):
    from repro.plotting import replay_figures as rf

    s, res, run_dir = run
    log = tmp_path / "sim_tracker.csv"
    export_run_to_vicon(run_dir, log, noise_mm=1.0, n_gaps=0, seed=1)
    result = replay(log, REPLAY_CFG)
    st, m = result.states, result.metrics
    times = [0.0, 1.5]
    plot = rf.fig_formation_scenario(s, st, m, times, log_name=log.name)
    assert len(plot.axes) == 2
    assert len(plot.artists["safety_ellipses"]) == 2 * s.n_agents  # one Theta ellipse per UAV and panel
    ell = plot.artists["safety_ellipses"][0]
    assert (ell.width, ell.height) == pytest.approx((2 * s.nmpc.theta[0], 2 * s.nmpc.theta[1]))
    assert len(rf.fig_formation_error_real(s, st, m).axes) == 2  # eps_f over eps_v^i
    dis = rf.fig_controller_disagreement(st, result.controller)
    assert len(dis.axes) == s.n_agents and len(dis.artists["commanded"]) == s.n_agents
    paths = rf.draw_replay_figures(result, tmp_path / "figs")
    assert sorted({p.stem for p in paths}) == sorted(rf.STEMS)
    assert all(p.stat().st_size > 0 for p in paths)
