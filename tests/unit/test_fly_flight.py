"""Emulated flights end to end: the toolkit's controller -> mapper -> cflib's real packet code -> fake
firmware -> vehicle model -> poses -> supervisor -> log; the log replays to the run's metrics; and every
supervisor rule fires in a flight with nothing lost from the log."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("cflib")

from repro.core import analysis  # noqa: E402
from repro.fly import emulator  # noqa: E402
from repro.fly.clock import VirtualClock  # noqa: E402
from repro.fly.flight import Emulation, FlightOptions, fly  # noqa: E402
from repro.fly.plant import TakeoffRefused  # noqa: E402
from repro.fly.poses import PoseFaults, ReplaySource  # noqa: E402
from repro.fly.supervisor import SafetyLimits  # noqa: E402
from repro.io.config import load_scenario
from repro.io.vicon import read_vicon  # noqa: E402
from repro.io.vicon_write import write_vicon  # noqa: E402
from repro.replays.pipeline import replay as replay_log  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TRIANGLE = ROOT / "configs/fly/triangle.toml"


def short(duration=3.0):
    return load_scenario(TRIANGLE, overrides=[f"sim.duration={duration}", "scenario.snapshot_times=[0.0]"])


def in_air(transport="driver", **kw):
    """Emulated vehicles that start hovering at the initial positions (no take-off: short tests)."""
    return FlightOptions(fast=True, takeoff_s=0.0, emulation=Emulation(on_ground=False, transport=transport), **kw)


def events(out):
    return pd.read_csv(Path(out) / "events.csv")


def ticks_logged(out):
    return len(pd.read_csv(Path(out) / "ticks.csv"))


def pose_frames(out):
    return read_vicon(Path(out) / "poses.csv").frames


def logged_x(out, subject):
    """(clock time of each pose read after tick k, logged x [m] of ``subject`` then): frame k + 2 is that read."""
    f = pose_frames(out)
    ticks = pd.read_csv(Path(out) / "ticks.csv")
    return ticks.t_s.to_numpy() + ticks.period_s.to_numpy(), f[f.subject == subject].x_m.to_numpy()[1:]


@pytest.fixture(scope="module")
def triangle_flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("fly") / "triangle"
    s = load_scenario(TRIANGLE)
    res = fly(s, out, FlightOptions(fast=True))  # take off from the floor, fly 10 s, land
    return s, out, res


def test_three_uav_flight_runs_end_to_end_without_collisions(triangle_flight):
    s, out, res = triangle_flight
    assert res.completed, res.message
    K = int(round(s.sim.duration / s.nmpc.h))
    assert res.result.x.shape == (K + 1, 3, 9)
    # every setpoint went through cflib's Commander into the fake firmware's decoder
    assert all(fw.setpoints >= K and fw.extposes >= K for fw in res.emulators)  # and mocap reached the estimator
    # no collision: independent check on the logged poses (every frame, take-off and landing included)
    f = pose_frames(out)
    p = np.stack([f[f.subject == n][["x_m", "y_m", "z_m"]].to_numpy() for n in ("cf1", "cf2", "cf3")], axis=1)
    d = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1)[:, [0, 0, 1], [1, 2, 2]]
    assert np.nanmin(d) > 2 * s.scenario.r_uav
    assert analysis.summarize(s, res.result)["min_dij"] > 1.0  # outside every safety ellipsoid
    # the formation was reached: the paper's metric at the end, per edge
    m = analysis.run_metrics(s, res.result.t, res.result.x, None, None, res.result.phase)
    assert m.eps_f_per_edge[-1] < 0.05
    ev = events(out)
    assert list(ev.kind[:2]) == ["preflight_ok", "formation_start"] and (ev.kind == "landed").sum() == 3
    assert ev.kind.iloc[-1] == "notify_stop"


def assert_log_replays_to_the_run(s, out, res):
    """``repro replay`` of the flight's poses.csv gives the run's states and metrics."""
    r = replay_log(out / "poses.csv", out / "replay.toml", controller=False)
    K = len(res.result.t)
    st = r.states
    np.testing.assert_allclose(st.t[:K], res.result.t, atol=1e-9)
    # positions: written with 10 significant digits in mm (|p| < 2 m -> < 2e-10 m), no interpolation on the grid
    np.testing.assert_allclose(st.x[:K, :, :3], res.result.x[:, :, :3], atol=1e-8)
    mf = analysis.run_metrics(s, res.result.t, res.result.x, None, None, res.result.phase)
    for name in ("min_dij", "min_dim", "eps_f", "eps_f_per_edge", "max_pair_offset_error"):
        np.testing.assert_allclose(getattr(r.metrics, name)[:K], getattr(mf, name), atol=1e-8, err_msg=name)
    # velocities: the flight differences the last two poses, the replay fits a 0.25 s Savitzky-Golay window.
    # Both estimate v inside that window, so they differ by at most the velocity's own change over it
    # (half-width 3 samples at 20 Hz, one more for the backward difference).
    v = res.result.x[:, :, 3:6]
    swing = max(np.abs(v[j:] - v[:-j]).max() for j in range(1, 5))
    assert np.abs(st.x[:K, :, 3:6] - v).max() <= swing
    for name in ("eps_v", "speed"):
        assert np.abs(getattr(r.metrics, name)[:K] - getattr(mf, name)).max() <= 2 * swing, name


def test_flight_log_replays_to_the_same_metrics(triangle_flight):
    assert_log_replays_to_the_run(*triangle_flight)


@pytest.mark.slow
def test_seven_uav_hexagon_flight_end_to_end_and_replayed(tmp_path):
    """The paper's hardware flight (7 Crazyflies, 0.8 m hexagon past a pole, 30 s), emulated (~1 min)."""
    s = load_scenario(ROOT / "configs/scenarios/hardware.toml")
    out = tmp_path / "hexagon"
    res = fly(s, out, FlightOptions(fast=True))
    assert res.completed, res.message
    summary = analysis.summarize(s, res.result)
    assert summary["min_dij"] > 1.0 and summary["min_dim"] > 0.0  # no pair inside an ellipsoid, the pole missed
    assert summary["final_eps_f_per_edge"] < 0.01 and summary["failed_solves"] == 0
    f = pose_frames(out)
    p = np.stack([f[f.subject == f"cf{i}"][["x_m", "y_m", "z_m"]].to_numpy() for i in range(1, 8)], axis=1)
    d = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1)
    assert np.nanmin(d[:, *np.triu_indices(7, 1)]) > 2 * s.scenario.r_uav
    assert_log_replays_to_the_run(s, out, res)


def test_the_same_flight_through_cflibs_udp_driver_on_loopback(tmp_path):
    """cflib's own UdpDriver (real sockets, 127.0.0.1) to the emulated firmwares flies the same formation as
    the in-process driver. Not bit for bit: on the virtual clock a datagram often reaches the firmware after
    the physics step it was meant for (from the unlock on: the vehicle then falls for a tick), so the two
    flights differ by centimetres (1-10 cm seen over 2 s)."""
    s = short(2.0)
    runs = [fly(s, tmp_path / t, in_air(transport=t)) for t in ("driver", "udp")]
    assert all(r.completed for r in runs)
    assert all(fw.setpoints >= 40 for fw in runs[1].emulators)
    assert np.abs(runs[1].result.x[:, :, :3] - runs[0].result.x[:, :, :3]).max() < 0.25
    assert analysis.summarize(s, runs[1].result)["min_dij"] > 1.0


def test_stale_mocap_descends_that_vehicle_and_the_others_fly_on(tmp_path):
    out = tmp_path / "stale"
    res = fly(short(), out, in_air(pose_faults=PoseFaults(dropouts=[("cf2", 1.0, 99.0)])))
    assert res.completed
    ev = events(out)
    d = ev[ev.kind == "descend"]
    assert list(d.uav) == [2] and 1.1 <= d.t_s.iloc[0] <= 1.15  # first tick more than 100 ms after the last pose
    assert ((ev.kind == "stop") & (ev.uav == 2)).any()  # motors off after the descent
    cmds = pd.read_csv(out / "commands.csv")
    assert set(cmds[(cmds.uav != 2)].query("t_s < 3.0")["mode"]) == {"FLY"}
    t_read, cf2 = logged_x(out, "cf2")
    np.testing.assert_array_equal(np.isnan(cf2), t_read >= 1.0 - 1e-9)
    assert ticks_logged(out) == len(pose_frames(out)) // 3 - 1  # a pose row per tick plus the pre-flight one


def test_nan_and_jumping_poses_are_rejected_and_the_flight_goes_on(tmp_path):
    out = tmp_path / "rejects"
    faults = PoseFaults(nans=[("cf1", 1.0, 1.04)], jumps=[("cf3", 1.5, 1.54, (0.5, 0.0, 0.0))])
    res = fly(short(), out, in_air(pose_faults=faults))
    assert res.completed
    ev = events(out)
    rej = ev[ev.kind == "pose_rejected"]
    assert list(rej.uav) == [1, 3]  # one per faulty tick (each fault lasts one 50 ms tick)
    assert not ev.kind.isin(["descend", "stop"]).any()  # 50 ms holes are not stale
    t_read, cf3 = logged_x(out, "cf3")
    faulty = (t_read >= 1.5 - 1e-9) & (t_read < 1.54)
    assert faulty.sum() == 1 and np.isnan(cf3[faulty]).all()  # a rejected pose is not logged as if it were true
    assert np.isfinite(cf3[~faulty]).all()


def test_motion_capture_dying_mid_flight_descends_everything(tmp_path, monkeypatch):
    from repro.fly import poses

    real = poses.EmulatedSource.read

    def dying(self):
        if self.clock.now() >= 1.0:
            raise poses.MocapError("vicon at 'host': stopped delivering frames (test)")
        return real(self)

    monkeypatch.setattr(poses.EmulatedSource, "read", dying)
    out = tmp_path / "mocap"
    res = fly(short(), out, in_air())
    ev = events(out)
    assert list(ev[ev.kind == "mocap_lost"].detail) == ["vicon at 'host': stopped delivering frames (test)"]
    assert sorted(ev[ev.kind == "descend"].uav) == [1, 2, 3] and sorted(ev[ev.kind == "stop"].uav) == [1, 2, 3]
    assert ev.kind.iloc[-1] == "notify_stop"


def test_leaving_the_geofence_stops_it_and_lands_the_others(tmp_path):
    out = tmp_path / "fence"
    s = short(6.0)
    fence = SafetyLimits(geofence_min=(-2.1, -2.1, -0.1), geofence_max=(-0.55, 2.1, 2.0))  # the drift crosses x = -0.55
    res = fly(s, out, in_air(safety=fence))
    ev = events(out)
    stop = ev[ev.kind == "stop"].iloc[0]
    assert "geofence" in stop.detail
    culprit = int(stop.uav)
    assert res.emulators[culprit - 1].locked_until_reboot  # emergency stop through cflib's supervisor port
    others = [u for u in (1, 2, 3) if u != culprit]
    assert sorted(ev[ev.kind == "land"].uav) == others and sorted(ev[ev.kind == "landed"].uav) == others
    assert all(res.emulators[u - 1].x[2] < 0.06 for u in others)
    assert ev.kind.iloc[-1] == "notify_stop"


def test_tilt_beyond_the_limit_stops(tmp_path):
    out = tmp_path / "tilt"
    res = fly(short(), out, in_air(safety=SafetyLimits(max_tilt_deg=0.5)))
    ev = events(out)
    assert not res.completed and ev[ev.kind == "stop"].detail.str.contains("tilt").any()


def test_lost_link_lands_the_others(tmp_path):
    out = tmp_path / "link"

    def drop(k, K):
        if k == 20:
            emulator._FIRMWARES["emu://2"].drop_link()

    res = fly(short(), out, in_air(), progress=drop)
    ev = events(out)
    lost = ev[ev.kind == "link_lost"]
    assert list(lost.uav) == [2]
    assert sorted(ev[ev.kind == "land"].uav) == [1, 3] and sorted(ev[ev.kind == "landed"].uav) == [1, 3]
    fw2 = res.emulators[1]
    # nothing reached the lost vehicle afterwards: its firmware watchdog levelled it and re-locked thrust
    assert fw2.thrust_locked


@pytest.mark.parametrize("exc, why", [(RuntimeError("boom"), "RuntimeError: boom"), (KeyboardInterrupt(), "Ctrl-C")])
def test_ctrl_c_or_an_exception_descends_briefly_then_notify_stops(tmp_path, exc, why):
    out = tmp_path / "abort"

    def fail(k, K):
        if k == 20:
            raise exc

    with pytest.raises(type(exc)):
        fly(short(), out, in_air(), progress=fail)
    ev = events(out)
    assert ev[ev.kind == "abort"].detail.iloc[0] == why
    assert sorted(ev[ev.kind == "descend"].uav) == [1, 2, 3]
    assert ev.kind.iloc[-1] == "notify_stop"
    assert ticks_logged(out) >= 20 + 20  # the 20 flown ticks and the 1 s descent, all on disk
    cmds = pd.read_csv(out / "commands.csv")
    assert (cmds[cmds["mode"] == "DESCEND"].thrust > 0).all()


def test_low_battery_refuses_takeoff(tmp_path):
    out = tmp_path / "battery"
    with pytest.raises(TakeoffRefused, match=r"UAV 1: battery 3\.50 V, expected >= 3\.80 V"):
        fly(short(), out, FlightOptions(fast=True, takeoff_s=0.0, emulation=Emulation(battery_v=3.5, on_ground=False)))
    assert set(events(out).kind) == {"takeoff_refused"}
    assert len(pd.read_csv(out / "commands.csv")) == 0  # nothing was commanded


def test_dry_run_sends_zero_thrust_with_everything_else_live(tmp_path):
    out = tmp_path / "dry"
    res = fly(short(1.0), out, FlightOptions(fast=True, dry_run=True, takeoff_s=0.0))
    cmds = pd.read_csv(out / "commands.csv")
    assert len(cmds) and (cmds.thrust == 0).all() and (cmds.T_mps2 > 0).all()
    assert all(fw.x[2] == 0.0 and fw.setpoints >= 20 for fw in res.emulators)  # still on the floor


def test_replayed_vicon_log_with_dropouts_as_the_pose_source(tmp_path):
    s = short()
    rate = 100.0
    t = np.arange(0, 4.0, 1 / rate)
    p0 = np.asarray(s.scenario.initial_positions, float)
    subjects, missing = {}, {}
    for i, name in enumerate(("cf1", "cf2", "cf3")):
        p = p0[i] + np.outer(t, [0.1, 0.0, 0.0])
        subjects[name] = (p, np.tile([1.0, 0, 0, 0], (len(t), 1)))
        missing[name] = (t >= 1.0) & (t < 1.5) if name == "cf2" else (t >= 2.0) & (t < 2.05)
    log = tmp_path / "recorded.csv"
    write_vicon(log, t, subjects, rate_hz=rate, missing_mask=missing, rotation="quaternion")

    # the source alone: the sample at or before the clock time, missing while occluded
    clock = VirtualClock()
    src = ReplaySource(log, clock)
    clock.sleep_until(0.503)
    got = src.read()
    np.testing.assert_allclose(got["cf1"].p, p0[0] + [0.05, 0, 0], atol=1e-8)
    assert got["cf1"].t == pytest.approx(0.50)
    clock.sleep_until(1.2)
    assert "cf2" not in src.read() and "cf1" in src.read()

    # streamed into a flight: cf2's 0.5 s occlusion makes it descend; cf3's 50 ms one is tolerated
    out = tmp_path / "replayed"
    res = fly(s, out, in_air(mocap=f"replay:{log}"))
    ev = events(out).query("t_s < 3.0")  # past 4 s the recording ends and every vehicle goes stale
    assert list(ev[ev.kind == "descend"].uav) == [2]
    assert not ((ev.uav == 3) & ev.kind.isin(["descend", "stop"])).any()
    assert res.completed
