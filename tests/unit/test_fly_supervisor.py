"""The pure safety supervisor: one test per rule, on hand-made pose streams (noise added by hand, as a
live system has it; a bit-identical pose is a frozen stream)."""

import math

import numpy as np
import pytest

from repro.fly.poses import Pose
from repro.fly.supervisor import Health, Mode, SafetyLimits, Supervisor, battery_check, tilt_deg, yaw_deg

LIM = SafetyLimits(geofence_min=(-2, -2, -0.1), geofence_max=(2, 2, 2))
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
RNG = np.random.default_rng(0)


def pose(t, p, q=LEVEL, noise=1e-4):
    return Pose(t, np.asarray(p, float) + RNG.normal(0, noise, 3), np.asarray(q, float))


def yawed(deg):
    a = math.radians(deg) / 2
    return np.array([math.cos(a), 0.0, 0.0, math.sin(a)])


def run(sup, t, ps, health=None):
    return sup.update(t, ps, health or [Health() for _ in range(sup.n)])


def kinds(events):
    return [(e.uav, e.kind) for e in events]


def flying(n=2):
    sup = Supervisor(n, LIM)
    for i in range(n):
        sup.arm(i, 0.0)
    sup.start_formation(0.0)
    return sup


def test_steady_poses_keep_flying():
    sup = flying()
    for k in range(20):
        t = 0.05 * k
        assert run(sup, t, [pose(t, [0.01 * k, 0, 1]), pose(t, [1, 0, 1])]) == []
    assert sup.modes == [Mode.FLY, Mode.FLY] and sup.departed == set()


def test_stale_pose_lands_that_vehicle_only_and_it_departs():
    sup = flying()
    run(sup, 0.0, [pose(0.0, [0, 0, 1]), pose(0.0, [1, 0, 1])])
    assert run(sup, 0.1, [None, pose(0.1, [1, 0, 1])]) == []          # exactly 100 ms: not yet stale
    ev = run(sup, 0.15, [None, pose(0.15, [1, 0, 1])])
    assert kinds(ev) == [(1, "land")] and sup.modes == [Mode.LAND, Mode.FLY] and sup.departed == {0}
    # no pose to confirm the touch-down: stopped once the on-board landing had its time plus the grace
    t_end = 0.15 + sup.land_duration(0) + LIM.land_grace_s
    assert run(sup, t_end - 0.01, [None, pose(t_end - 0.01, [1, 0, 1])]) == []
    assert kinds(run(sup, t_end + 0.01, [None, pose(t_end + 0.01, [1, 0, 1])])) == [(1, "stop")]


def test_a_frozen_stream_is_not_accepted():
    sup = flying(1)
    p, q = np.array([0.0, 0.0, 1.0]), LEVEL
    frozen = [Pose(0.01 * k, p, q) for k in range(40)]  # new time stamps, the very same pose
    events = []
    for k, fp in enumerate(frozen):
        events += run(sup, fp.t, [fp])
    assert ("pose_frozen" in [e.kind for e in events]) and sup.modes == [Mode.LAND]
    frozen_at = next(e.t for e in events if e.kind == "pose_frozen")
    assert LIM.frozen_s < frozen_at <= LIM.frozen_s + 0.02
    # the same stream with noise is never frozen
    sup = flying(1)
    for k in range(40):
        assert run(sup, 0.01 * k, [pose(0.01 * k, p)]) == []


def test_a_flipped_yaw_is_rejected():
    sup = flying(1)
    run(sup, 0.0, [pose(0.0, [0, 0, 1], yawed(5))])
    ev = run(sup, 0.01, [pose(0.01, [0, 0, 1], yawed(185))])  # a symmetric marker set flipped by 180 deg
    assert kinds(ev) == [(1, "pose_rejected")] and "yaw turned 180.0 deg" in ev[0].detail
    assert yaw_deg(sup.accepted[0].q) == pytest.approx(5.0)
    assert run(sup, 0.02, [pose(0.02, [0, 0, 1], yawed(8))]) == []  # 3 deg in 20 ms: accepted


@pytest.mark.parametrize("bad", [[np.nan, 0, 1], [0.5, 0, 1]])
def test_nan_or_jumping_pose_is_rejected(bad):
    sup = flying(1)
    run(sup, 0.0, [pose(0.0, [0, 0, 1])])
    ev = run(sup, 0.05, [pose(0.05, bad)])
    assert kinds(ev) == [(1, "pose_rejected")] and sup.accepted[0].t == 0.0


def test_controller_silent_hovers_then_lands():
    sup = flying(2)
    h = [Health(command_age=0.1), Health(command_age=0.05)]
    assert run(sup, 0.0, [pose(0.0, [0, 0, 1]), pose(0.0, [1, 0, 1])], h) == []
    h = [Health(command_age=LIM.hold_s + 0.01), Health(command_age=0.05)]
    ev = run(sup, 0.05, [pose(0.05, [0, 0, 1]), pose(0.05, [1, 0, 1])], h)
    assert kinds(ev) == [(1, "hover")] and 0 in sup.departed
    t = 0.05 + LIM.silent_land_s + 0.01
    assert kinds(run(sup, t, [pose(t, [0, 0, 1]), pose(t, [1, 0, 1])], h)) == [(1, "land")]


def test_low_battery_and_poor_link_land_that_vehicle_after_they_persist():
    sup = Supervisor(2, LIM, land_battery_v=[3.2, 3.2])
    for i in range(2):
        sup.arm(i, 0.0)
    sup.start_formation(0.0)
    h = [Health(vbat=3.1), Health(link_quality=20.0)]
    ev = []
    for k in range(30):
        t = 0.05 * k
        ev += run(sup, t, [pose(t, [0, 0, 1]), pose(t, [1, 0, 1])], h)
    land = {e.uav: e.t for e in ev if e.kind == "land"}
    assert land[1] == pytest.approx(LIM.battery_persist_s) and land[2] == pytest.approx(LIM.link_persist_s)
    assert "battery 3.10 V" in next(e.detail for e in ev if e.uav == 1)


def test_geofence_lands_everyone_and_landing_stops_at_the_floor():
    sup = flying(2)
    run(sup, 0.0, [pose(0.0, [1.9, 0, 1]), pose(0.0, [0, 0, 1])])
    ev = run(sup, 0.05, [pose(0.05, [2.05, 0, 1]), pose(0.05, [0, 0, 1])])
    assert sorted(kinds(ev)) == [(1, "land"), (2, "land")] and "geofence" in ev[0].detail
    ev = []
    for k in range(2, 80):  # both sink at 0.3 m/s; the first below landed_z_m is stopped
        t = 0.05 * k
        ev += run(sup, t, [pose(t, [2.05, 0, 1 - 0.3 * t]), pose(t, [0, 0, 1 - 0.25 * t])])
    assert [(e.uav, e.kind) for e in ev] == [(1, "landed"), (2, "landed")]
    # the first 50 ms tick after z = 1 - v t crosses landed_z_m (0.05 m): t = 0.95 / v
    assert 0.95 / 0.3 <= ev[0].t <= 0.95 / 0.3 + 0.05 + 1e-9 and 0.95 / 0.25 - 1e-3 <= ev[1].t <= 0.95 / 0.25 + 0.05
    assert sup.modes == [Mode.STOP, Mode.STOP] and sup.done


def test_tilt_beyond_the_limit_estops_it_and_lands_the_others():
    sup = flying(2)
    a = math.radians(LIM.max_tilt_deg + 5) / 2
    q = np.array([math.cos(a), math.sin(a), 0.0, 0.0])
    assert tilt_deg(q) == pytest.approx(LIM.max_tilt_deg + 5)
    ev = run(sup, 0.0, [pose(0.0, [0, 0, 1], q), pose(0.0, [1, 0, 1])])
    assert kinds(ev) == [(1, "estop"), (2, "land")]


def test_lost_link_is_lost_and_the_others_fly_on():
    sup = flying(2)
    ev = run(sup, 0.0, [pose(0.0, [0, 0, 1]), pose(0.0, [1, 0, 1])], [Health(link_ok=False), Health()])
    assert kinds(ev) == [(1, "link_lost")] and sup.modes == [Mode.LOST, Mode.FLY] and sup.departed == {0}
    assert not sup.done


def test_land_all_leaves_the_floor_alone_and_estop_all_stops_everything():
    sup = Supervisor(3, LIM)
    sup.arm(0, 0.0)
    sup.arm(1, 0.0)  # UAV 3 never armed
    ev = sup.land_all(1.0, "Ctrl-C")
    assert kinds(ev) == [(0, "land_all"), (1, "land"), (2, "land")] and sup.modes[2] == Mode.IDLE
    ev = sup.estop_all(1.1, "e-stop key")
    assert sup.modes == [Mode.ESTOP] * 3 and sup.done


def test_battery_check_refuses_low_or_missing_readings():
    ev = battery_check([4.0, 3.5, None, math.nan], [3.8] * 4)
    assert [e.uav for e in ev] == [2, 3, 4]
    assert ev[0].detail == "battery 3.50 V, expected >= 3.80 V"


def test_a_flipped_yaw_stays_rejected_however_long_it_lasts():
    sup = flying(1)
    run(sup, 0.0, [pose(0.0, [0, 0, 1], yawed(0))])
    for k in range(1, 200):  # 2 s of a flipped stream: never accepted, however much time has passed
        run(sup, 0.01 * k, [pose(0.01 * k, [0, 0, 1], yawed(180))])
    assert sup.accepted[0].t == 0.0 and sup.modes == [Mode.LAND]
