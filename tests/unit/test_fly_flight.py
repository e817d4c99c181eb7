"""Emulated flights end to end: the toolkit's controller -> the setpoint streamer -> cflib's real packet code
-> the emulated firmware (repro.fly.firmware: its commander, watchdogs, high-level commander and estimator)
-> vehicle -> poses -> supervisor -> log. Every exit path ends in an on-board, closed-loop landing; the
checks are made on the emulated vehicles' true state and on the log, not on what the flight code believes.
"""

import os
import signal
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("cflib")

from repro.core import analysis  # noqa: E402
from repro.fly import emulator, plant  # noqa: E402
from repro.fly.flight import Emulation, FlightOptions, fly, safety_limits  # noqa: E402
from repro.fly.plant import TakeoffRefused  # noqa: E402
from repro.fly.poses import PoseFaults  # noqa: E402
from repro.io.config import load_scenario  # noqa: E402
from repro.io.vicon import read_vicon  # noqa: E402
from repro.replays.pipeline import replay as replay_log  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TRIANGLE = ROOT / "configs/fly/triangle.toml"
NAMES = ("cf1", "cf2", "cf3")


def short(duration=3.0):
    return load_scenario(TRIANGLE, overrides=[f"sim.duration={duration}", "scenario.snapshot_times=[0.0]"])


def opts(**kw):
    em = kw.pop("emulation", Emulation())
    return FlightOptions(fast=True, takeoff_s=1.5, emulation=em, **kw)


def events(out):
    return pd.read_csv(Path(out) / "events.csv")


def commands(out):
    return pd.read_csv(Path(out) / "commands.csv")


def positions(out):
    """Logged accepted poses (frames, n, 3) [m] and their frame times on the flight clock [s]."""
    f = read_vicon(Path(out) / "poses.csv").frames
    p = np.stack([f[f.subject == n][["x_m", "y_m", "z_m"]].to_numpy() for n in NAMES], axis=1)
    ticks = pd.read_csv(Path(out) / "ticks.csv")
    t = np.concatenate([[ticks.t_s.iloc[0]], ticks.t_s.to_numpy() + ticks.period_s.to_numpy()])
    return t[: len(p)], p[: len(t)]


def assert_landed_closed_loop(out, res, uavs=(1, 2, 3)):
    """Each vehicle in ``uavs`` landed on board (hl_land) and was below 0.1 m when its motors stopped --
    by the on-board stop (hl_stop) or by the firmware at the end of the landing plan, whichever came
    first (the emulated firmware's record); no emergency stop; on the floor now."""
    c = commands(out)
    t, p = positions(out)
    for u in uavs:
        mine = c[c.uav == u]
        assert "emergency_stop" not in set(mine.command)
        if "hl_land" not in set(mine.command):  # it had not risen above landed_z_m: stopped at once
            assert "hl_stop" in set(mine.command), f"UAV {u}: neither landed nor stopped"
        t_land = mine[mine.command.isin(["hl_land", "hl_stop"])].t_s.min()
        t_off = mine[mine.command == "hl_stop"].t_s.min()
        fw = res.emulators[u - 1] if res is not None else None
        if fw is not None:
            cuts = [e[0] for e in fw.commander.watchdog_events if e[0] > t_land and "motors off" in e[1]]
            t_off = min([t_off] + cuts)
            assert fw.x[2] < 0.1
        k = np.searchsorted(t, t_off, side="right") - 1
        if np.isnan(p[k, u - 1, 2]):  # no pose then (a stale vehicle): its true height is the emulator's
            continue
        assert p[k, u - 1, 2] < 0.1, f"UAV {u}: z = {p[k, u - 1, 2]:.3f} m when its motors stopped"


def assert_no_collision(out, s, uncontrolled=()):
    """No pair closer than 2 r_uav (the NMPC's safety distance) while both are in the air (z > 0.1 m), and
    none closer than r_uav while one of them is (a vehicle landing beside one on the floor: a 92 mm frame
    with its propellers spans ~0.13 m, so r_uav between centres still leaves a gap). A pair with an
    ``uncontrolled`` vehicle (UAV ids: a lost link) is held to r_uav only: the others avoid it through its
    pose, but the NMPC's 2 r_uav holds between vehicles that avoid each other, not around one that drifts."""
    _, p = positions(out)
    a, b = np.array([0, 0, 1]), np.array([1, 2, 2])
    d = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1)[:, a, b]
    up_a, up_b = p[:, a, 2] > 0.1, p[:, b, 2] > 0.1
    free = np.array([ia + 1 in uncontrolled or ib + 1 in uncontrolled for ia, ib in zip(a, b, strict=True)])
    assert np.nanmin(np.where(up_a & up_b & ~free, d, np.inf)) > 2 * s.scenario.r_uav
    assert np.nanmin(np.where(up_a | up_b, d, np.inf)) > s.scenario.r_uav


def assert_inside_fence(out, s):
    lim = safety_limits(s)
    _, p = positions(out)
    assert (p <= np.asarray(lim.geofence_max) + 1e-9)[np.isfinite(p)].all()
    assert (p >= np.asarray(lim.geofence_min) - 1e-9)[np.isfinite(p)].all()


@pytest.fixture(scope="module")
def triangle_flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("fly") / "triangle"
    s = load_scenario(TRIANGLE)
    res = fly(s, out, FlightOptions(fast=True, charge_compute=False))  # take off from the floor on board, fly 10 s, land on board
    return s, out, res


def test_three_uav_flight_runs_end_to_end_without_collisions(triangle_flight):
    s, out, res = triangle_flight
    assert res.completed, res.message
    K = int(round(s.sim.duration / s.nmpc.h))
    assert res.result.x.shape == (K + 1, 3, 9)
    assert all(fw.setpoints >= K and fw.extposes >= K for fw in res.emulators)
    assert_no_collision(out, s)
    assert analysis.summarize(s, res.result)["min_dij"] > 1.0
    m = analysis.run_metrics(s, res.result.t, res.result.x, None, None, res.result.phase)
    assert m.eps_f_per_edge[-1] < 0.05
    ev = events(out)
    assert list(ev.kind[:2]) == ["timing", "preflight_ok"] and (ev.kind == "landed").sum() == 3
    assert "nmpc.input_delay = 20.0 ms in the model; measured solve" in ev.detail.iloc[0]
    assert ev.kind.iloc[-1] == "notify_stop"
    assert_landed_closed_loop(out, res)
    # the emergency-stop watchdog was fed to the end (if this process died, the motors would stop within 1 s)
    assert all(fw.commander.estop_watchdog_t is not None and fw.commander.estop_watchdog_t > 10.0
               for fw in res.emulators)
    # the streamer: every flying vehicle got a setpoint at least every 100 ms (finding 1), at >= 50 Hz
    c = commands(out)
    for u in (1, 2, 3):
        a = c[(c.uav == u) & (c.command == "attitude")].t_s.to_numpy()
        assert len(a) >= s.sim.duration * 50 - 1 and np.diff(a).max() <= 0.1
    # battery, link quality and latency per tick, compute per tick (findings 10, 12)
    health = pd.read_csv(out / "health.csv")
    for _, h in health.groupby("uav"):  # each vehicle's battery, from its first log packet on (which can come a
        v = h.vbat_v.to_numpy()         # tick after the first health row on a loaded ground station)
        first = np.flatnonzero(~np.isnan(v))[0]
        assert first <= 5 and not np.isnan(v[first:]).any() and v[-1] < v[first]  # it sagged and drained
    assert health.link_quality_pct.notna().any()
    assert pd.read_csv(out / "ticks.csv").compute_s.notna().all()


def test_flight_log_replays_to_the_same_positions(triangle_flight):
    s, out, res = triangle_flight
    r = replay_log(out / "poses.csv", out / "replay.toml", controller=False)
    K = len(res.result.t)
    np.testing.assert_allclose(r.states.t[:K], res.result.t, atol=1e-9)
    np.testing.assert_allclose(r.states.x[:K, :, :3], res.result.x[:, :, :3], atol=1e-8)


@pytest.mark.slow
def test_seven_uav_hexagon_flight_end_to_end_and_replayed(tmp_path):
    """The paper's hardware flight (7 Crazyflies, 0.8 m hexagon past a pole, 30 s), emulated: on-board
    take-off one after the other, the formation on the NMPC, on-board landings."""
    s = load_scenario(ROOT / "configs/scenarios/hardware.toml")
    out = tmp_path / "hexagon"
    res = fly(s, out, FlightOptions(fast=True))
    assert res.completed, res.message
    summary = analysis.summarize(s, res.result)
    assert summary["min_dij"] > 1.0 and summary["min_dim"] > 0.0 and summary["failed_solves"] == 0
    f = read_vicon(out / "poses.csv").frames
    p = np.stack([f[f.subject == f"cf{i}"][["x_m", "y_m", "z_m"]].to_numpy() for i in range(1, 8)], axis=1)
    d = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1)
    up = p[:, :, 2] > 0.1
    both = up[:, :, None] & up[:, None, :]
    iu = np.triu_indices(7, 1)
    assert np.nanmin(np.where(both, d, np.inf)[:, iu[0], iu[1]]) > 2 * s.scenario.r_uav
    r = replay_log(out / "poses.csv", out / "replay.toml", controller=False)
    K = len(res.result.t)
    np.testing.assert_allclose(r.states.x[:K, :, :3], res.result.x[:, :, :3], atol=1e-8)


# ---------------------------------------------------------------- SIGINT at any tick (findings 2-4)
def _sigint_at(monkeypatch, tick_k):
    real = plant.CrazyfliePlant._tick

    def tick(self, *a, **kw):
        if self.k == tick_k:
            os.kill(os.getpid(), signal.SIGINT)
        return real(self, *a, **kw)

    monkeypatch.setattr(plant.CrazyfliePlant, "_tick", tick)


#: ticks (of 50 ms) in the pre-flight (to tick 44-45), the staggered take-off, the formation, and the landing (the
#: formation starts at tick 104-112 as the motors are stronger or weaker, so it ends at 144-152; landed by ~200)
SIGINT_TICKS = {"preflight": 10, "takeoff": 70, "formation": 110, "landing": 175}


@pytest.mark.parametrize("scale", [0.9, 1.1])
@pytest.mark.parametrize("phase", list(SIGINT_TICKS))
def test_sigint_at_any_tick_lands_every_vehicle_closed_loop(tmp_path, monkeypatch, phase, scale):
    """Motors 10 % weaker or stronger than the thrust map: the on-board landing still reaches the floor
    (integral action on board), inside the geofence, before the motors stop."""
    s = short(2.0)
    _sigint_at(monkeypatch, SIGINT_TICKS[phase])
    out = tmp_path / "sigint"
    res = fly(s, out, opts(emulation=Emulation(motor_scale=scale)))
    ev = events(out)
    armed = sorted(set(ev[ev.kind == "takeoff"].uav))
    if phase == "preflight":
        assert not res.completed and armed == [] and "hl_takeoff" not in set(commands(out).command)
        return
    if phase == "landing":
        assert res.completed  # the scenario had ended: the landing goes on, the second request is ignored
    else:
        assert not res.completed and "Ctrl-C" in res.message
        assert ev[ev.kind == "land_all"].detail.iloc[0] == "Ctrl-C"
    assert armed and set(ev[ev.kind.isin(["landed", "stop"])].uav) >= set(armed)
    assert_landed_closed_loop(out, res, armed)
    assert_inside_fence(out, s)
    assert ev.kind.iloc[-1] == "notify_stop"


def test_a_second_sigint_does_not_stop_the_landing(tmp_path, monkeypatch):
    real = plant.CrazyfliePlant._tick

    def tick(self, *a, **kw):
        if self.k in (110, 115):
            os.kill(os.getpid(), signal.SIGINT)
        return real(self, *a, **kw)

    monkeypatch.setattr(plant.CrazyfliePlant, "_tick", tick)
    out = tmp_path / "twice"
    res = fly(short(2.0), out, opts())
    ev = events(out)
    assert (ev.kind == "signal_ignored").sum() == 1
    assert_landed_closed_loop(out, res)


def test_sigterm_lands_like_ctrl_c(tmp_path, monkeypatch):
    real = plant.CrazyfliePlant._tick

    def tick(self, *a, **kw):
        if self.k == 110:
            os.kill(os.getpid(), signal.SIGTERM)
        return real(self, *a, **kw)

    monkeypatch.setattr(plant.CrazyfliePlant, "_tick", tick)
    out = tmp_path / "term"
    res = fly(short(2.0), out, opts())
    assert events(out)[lambda e: e.kind == "land_all"].detail.iloc[0] == "SIGTERM"
    assert_landed_closed_loop(out, res)


def test_an_exception_in_the_loop_lands_everything(tmp_path):
    def fail(k, K):
        if k == 10:
            raise RuntimeError("boom")

    out = tmp_path / "boom"
    with pytest.raises(RuntimeError, match="boom"):
        fly(short(), out, opts(), progress=fail)
    assert events(out)[lambda e: e.kind == "land_all"].detail.iloc[0] == "RuntimeError: boom"
    assert_landed_closed_loop(out, None)


@pytest.mark.parametrize("key, kind", [("l", "land"), ("e", "estop")])
def test_land_all_and_estop_keys(tmp_path, key, kind):
    r, w = os.pipe()
    keys = os.fdopen(r, "r")

    def press(k, K):
        if k == 10:
            os.write(w, f"{key}\n".encode())
            import time

            time.sleep(0.2)  # the key thread reads it

    out = tmp_path / key
    res = fly(short(), out, opts(keys=keys), progress=press)
    os.close(w)
    assert not res.completed
    ev = events(out)
    assert sorted(ev[ev.kind == kind].uav) == [1, 2, 3]
    if kind == "land":
        assert_landed_closed_loop(out, res)
    else:
        assert all(fw.locked_until_reboot for fw in res.emulators)


# ---------------------------------------------------------------- one vehicle in trouble (findings 8-10)
def test_stale_pose_lands_that_vehicle_and_the_others_fly_on_without_following_it(tmp_path):
    s = short(4.0)
    out = tmp_path / "stale"
    res = fly(s, out, opts(pose_faults=PoseFaults(dropouts=[("cf2", 6.0, 99.0)]), emulation=Emulation(motor_scale=1.1)))
    ev = events(out)
    assert list(ev[ev.kind == "land"].uav)[:1] == [2] and "no accepted pose" in ev[ev.kind == "land"].detail.iloc[0]
    assert res.completed  # the others flew the scenario to its end
    c = commands(out)
    t_land2 = ev[(ev.kind == "land") & (ev.uav == 2)].t_s.iloc[0]
    end = ev[ev.kind == "land_all"].t_s.iloc[0]
    for u in (1, 3):
        fly_rows = c[(c.uav == u) & (c.command == "attitude") & (c.t_s > t_land2)]
        assert fly_rows.t_s.max() >= end - 0.05  # kept flying to the scenario's end
    # cf3 did not follow cf2 down (finding 8): its height stayed at the formation's
    t, p = positions(out)
    sel = (t > t_land2) & (t < end)
    assert np.nanmin(p[sel, 2, 2]) > 0.9 and np.nanmin(p[sel, 0, 2]) > 0.9
    assert_no_collision(out, s)
    assert_inside_fence(out, s)
    assert_landed_closed_loop(out, res, (1, 2, 3))


def test_low_battery_lands_that_vehicle(tmp_path):
    def drain(k, K):
        if k == 10:
            emulator._FIRMWARES["emu://1"].battery_v = 3.0

    s = short(4.0)
    out = tmp_path / "battery"
    res = fly(s, out, opts(), progress=drain)
    ev = events(out)
    land = ev[ev.kind == "land"]
    assert land.uav.iloc[0] == 1 and "battery" in land.detail.iloc[0]
    assert res.completed
    assert_landed_closed_loop(out, res)
    assert_no_collision(out, s)


def test_poor_link_lands_that_vehicle_and_a_lost_one_is_left_to_its_firmware(tmp_path):
    def degrade(k, K):
        if k == 10:
            emulator._FIRMWARES["emu://1"].link_quality = 20.0
        if k == 20:
            emulator._FIRMWARES["emu://3"].drop_link()

    s = short(4.0)
    out = tmp_path / "link"
    res = fly(s, out, opts(), progress=degrade)
    ev = events(out)
    assert "link quality 20 %" in ev[(ev.kind == "land") & (ev.uav == 1)].detail.iloc[0]
    assert list(ev[ev.kind == "link_lost"].uav) == [3]
    assert_landed_closed_loop(out, res, (1,))
    assert res.completed  # UAV 2 flew on to the end
    assert_no_collision(out, s, uncontrolled=(3,))


def test_a_stalled_controller_hovers_on_board_then_lands(tmp_path):
    """A 0.6 s solve (charged to the virtual clock): the streamer holds the last command 0.2 s, then the
    on-board commander holds position, then lands; no vehicle goes without a setpoint for 100 ms."""
    import time

    def stall(k, K):
        if k == 10:
            time.sleep(0.6)

    out = tmp_path / "stall"
    res = fly(short(), out, opts(charge_compute=True), progress=stall)
    ev = events(out)
    assert sorted(ev[ev.kind == "hover"].uav) == [1, 2, 3]
    c = commands(out)
    for u in (1, 2, 3):
        a = c[(c.uav == u) & (c.command == "attitude")].t_s.to_numpy()
        assert np.diff(a).max() <= 0.1  # held at 50 Hz until the on-board hold took over
    assert_landed_closed_loop(out, res)


# ---------------------------------------------------------------- pre-flight refusals (findings 6, 7)
@pytest.mark.parametrize("emulation, message", [
    (Emulation(start_offsets=((0, -0.5, 0), (0, 0.5, 0), (0, 0, 0))), "swapped vehicles?"),
    (Emulation(start_offsets=((0, 0, 0.5), (0, 0, 0), (0, 0, 0)), on_ground=True), "expected on the floor"),
    (Emulation(yaw0=np.pi / 2), "expected facing +x"),
    (Emulation(battery_v=3.5), "battery 3.50 V, expected >= 3.80 V"),
])
def test_preflight_refuses_with_one_line(tmp_path, emulation, message):
    out = tmp_path / "refused"
    with pytest.raises(TakeoffRefused, match=message.replace("?", r"\?").replace("+", r"\+")):
        fly(short(), out, opts(emulation=emulation))
    assert "hl_takeoff" not in set(commands(out).command)  # nothing armed


def test_a_y_up_stream_is_refused(tmp_path, monkeypatch):
    from repro.fly import poses

    real = poses.EmulatedSource.read

    def y_up(self):  # the same room streamed Y-up: (x, y, z) -> (x, z, -y), attitude rotated alike
        out = {}
        for name, ps in real(self).items():
            rx = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0])
            w1, x1, y1, z1 = rx
            w2, x2, y2, z2 = ps.q
            q = [w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                 w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2]
            out[name] = poses.Pose(ps.t, np.array([ps.p[0], ps.p[2], -ps.p[1]]), np.array(q))
        return out

    monkeypatch.setattr(poses.EmulatedSource, "read", y_up)
    with pytest.raises(TakeoffRefused, match="tilted 90 deg, expected upright"):
        fly(short(), tmp_path / "yup", opts())


def test_swapped_rigid_body_names_are_caught_at_take_off_and_everything_lands(tmp_path):
    out = tmp_path / "names"
    # the body called cf1 is on radio cf2's vehicle and vice versa; placed by what motion capture shows
    swapped = Emulation(subjects=("cf2", "cf1", "cf3"), start_offsets=((0, -0.5, 0), (0, 0.5, 0), (0, 0, 0)))
    res = fly(short(), out, opts(emulation=swapped))
    ev = events(out)
    assert not res.completed and "identity_check_failed" in set(ev.kind)
    assert "swapped rigid-body names" in ev[ev.kind == "identity_check_failed"].detail.iloc[0]
    assert all(fw.x[2] < 0.1 for fw in res.emulators)


def test_a_loop_delay_over_one_period_is_refused(tmp_path):
    with pytest.raises(TakeoffRefused, match=r"the loop's delay .* ms exceeds one control period \(50 ms\)"):
        fly(short(), tmp_path / "late", opts(mocap_latency_s=0.06))
    assert "hl_takeoff" not in set(commands(tmp_path / "late").command)


def test_a_slow_controller_is_refused_before_arming(tmp_path):
    with pytest.raises(TakeoffRefused, match=r"the controller's solve took .* ms after its compile"):
        fly(short(), tmp_path / "slow", opts(max_solve_s=1e-7))
    assert not (tmp_path / "slow" / "commands.csv").exists()  # not even connected


@pytest.mark.parametrize("fault, kind", [("frozen", "pose_frozen"), ("yaw_flips", "pose_rejected")])
def test_a_frozen_stream_or_a_flipped_yaw_lands_that_vehicle(tmp_path, fault, kind):
    """Finding 9: a tracker re-sending its last pose, or a symmetric marker set matched the wrong way round,
    is not taken as the truth: the vehicle lands on its on-board estimate, the others fly on."""
    s = short(4.0)
    out = tmp_path / fault
    res = fly(s, out, opts(pose_faults=PoseFaults(**{fault: [("cf2", 6.0, 99.0)]})))
    ev = events(out)
    assert (ev[ev.kind == kind].uav == 2).all() and (ev.kind == kind).any()
    land = ev[ev.kind == "land"]
    assert land.uav.iloc[0] == 2 and "no accepted pose" in land.detail.iloc[0]
    assert res.completed
    assert_landed_closed_loop(out, res)
    assert_no_collision(out, s)


def test_an_error_in_the_streamer_lands_everything_and_the_others_still_get_setpoints(tmp_path, monkeypatch):
    """One vehicle's sends fail in the streamer (a bug, a dead radio path): the others still get their
    setpoints, and the control loop's watchdog lands every vehicle."""
    from repro.fly import streamer

    real = streamer.Streamer._send_attitude

    def broken(self, i, t):
        if i == 1 and t > 6.0:
            raise OSError("radio path of UAV 2 broke")
        real(self, i, t)

    monkeypatch.setattr(streamer.Streamer, "_send_attitude", broken)
    out = tmp_path / "streamer"
    res = fly(short(), out, opts())
    ev = events(out)
    assert (ev.kind == "streamer_error").sum() == 1 and "radio path of UAV 2 broke" in ev.detail[ev.kind == "streamer_error"].iloc[0]
    assert ev[ev.kind == "land_all"].detail.iloc[0].startswith("streamer failed: RuntimeError: UAV 2: OSError")
    c = commands(out)
    t_err = ev[ev.kind == "streamer_error"].t_s.iloc[0]
    for u in (1, 3):  # kept on 50 Hz setpoints until their landing began
        a = c[(c.uav == u) & (c.command == "attitude")].t_s.to_numpy()
        assert np.diff(a).max() <= 0.1 and a.max() >= t_err
    assert_landed_closed_loop(out, res)


def test_a_hung_streamer_is_bypassed_and_the_vehicles_land_on_board(tmp_path, monkeypatch):
    """The streamer stops running altogether: the control loop's watchdog commands the on-board landings
    itself; each firmware then lands on its estimate and stops its motors at the plan's end."""
    from repro.fly import streamer

    real = streamer.Streamer._call

    def hang(self, t):
        if t < 6.0:
            real(self, t)

    monkeypatch.setattr(streamer.Streamer, "_call", hang)
    out = tmp_path / "hung"
    res = fly(short(), out, opts())
    ev = events(out)
    assert "the setpoint streamer did not run" in ev[ev.kind == "land_all"].detail.iloc[0]
    c = commands(out)
    assert sorted(c[c.command == "hl_land"].uav) == [1, 2, 3]
    assert sorted(c[c.command == "hl_stop"].uav) == [1, 2, 3]
    for fw in res.emulators:  # landed on board, on the floor, the emergency-stop watchdog still fed
        assert "land" in fw.hl_commands and fw.x[2] < 0.1
        assert "emergency" not in fw.commander.lock_reason, fw.commander.lock_reason


def test_a_locked_firmware_is_refused_before_arming(tmp_path, monkeypatch):
    """A vehicle still locked by the previous flight's emergency-stop watchdog (supervisor.info bit 6)."""
    from repro.fly import flight

    real = flight.make_emulators

    def locked(*a, **kw):
        fws = real(*a, **kw)
        fws[1].commander.stop("emergency-stop watchdog expired")
        return fws

    monkeypatch.setattr(flight, "make_emulators", locked)
    with pytest.raises(TakeoffRefused, match=r"UAV 2 \(cf2\): its firmware is locked"):
        fly(short(), tmp_path / "locked", opts())


@pytest.mark.slow  # ~2 min: a flight per SIGINT tick
@pytest.mark.parametrize("scale", [0.9, 1.1])
def test_sigint_at_every_seventh_tick_from_preflight_to_landing(tmp_path, monkeypatch, scale):
    """The done-means of issue 19 swept: SIGINT at ticks 0, 7, 14, ... up to the end of the landing, with the
    motors 10 % weaker or stronger than the map: every armed vehicle is below 0.1 m when its motors stop,
    and no pose leaves the geofence."""
    s = short(2.0)
    worst = []
    for k in range(0, 190, 7):
        _sigint_at(monkeypatch, k)
        out = tmp_path / f"k{k}"
        res = fly(s, out, opts(emulation=Emulation(motor_scale=scale)))
        ev = events(out)
        armed = sorted(set(ev[ev.kind == "takeoff"].uav))
        if armed:
            assert_landed_closed_loop(out, res, armed)
        assert_inside_fence(out, s)
        t, p = positions(out)
        worst.append((k, len(armed), float(np.nanmax(p[:, :, 2]))))
        monkeypatch.undo()
    assert len(worst) == 28
