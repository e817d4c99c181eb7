"""The pure safety supervisor: one test per rule, on hand-made pose streams."""

import math

import numpy as np
import pytest

from repro.fly.poses import Pose
from repro.fly.supervisor import Mode, SafetyLimits, Supervisor, battery_check, tilt_deg

LIM = SafetyLimits(stale_s=0.1, max_speed_mps=3.0, jump_tolerance_m=0.05, geofence_min=(-2, -2, -0.1),
                   geofence_max=(2, 2, 2), max_tilt_deg=35.0, descent_s=2.5)
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def pose(t, p, q=LEVEL):
    return Pose(t, np.asarray(p, float), np.asarray(q, float))


def run(sup, t, ps, links=None):
    return sup.update(t, ps, links or [True] * sup.n)


def kinds(events):
    return [(e.uav, e.kind) for e in events]


def test_steady_poses_keep_flying():
    sup = Supervisor(2, LIM)
    for k in range(20):
        t = 0.05 * k
        assert run(sup, t, [pose(t, [0.01 * k, 0, 1]), pose(t, [1, 0, 1])]) == []
    assert sup.modes == [Mode.FLY, Mode.FLY]


def test_stale_pose_descends_that_vehicle_only_then_stops_it():
    sup = Supervisor(2, LIM)
    run(sup, 0.0, [pose(0.0, [0, 0, 1]), pose(0.0, [1, 0, 1])])
    assert run(sup, 0.1, [None, pose(0.1, [1, 0, 1])]) == []          # exactly 100 ms: not yet stale
    ev = run(sup, 0.15, [None, pose(0.15, [1, 0, 1])])
    assert kinds(ev) == [(1, "descend")] and sup.modes == [Mode.DESCEND, Mode.FLY]
    run(sup, 0.15 + 2.4, [None, pose(2.55, [1, 0, 1])])
    assert sup.modes[0] == Mode.DESCEND
    ev = run(sup, 0.15 + 2.5, [None, pose(2.65, [1, 0, 1])])
    assert kinds(ev) == [(1, "stop")] and sup.modes == [Mode.STOP, Mode.FLY]


@pytest.mark.parametrize("bad", [pose(0.05, [np.nan, 0, 1]), pose(0.05, [0, 0, 1], [np.nan] * 4),
                                 pose(0.05, [1.0, 0, 1])])  # 1 m in 50 ms: 20 m/s
def test_impossible_poses_are_rejected_and_the_last_good_one_kept(bad):
    sup = Supervisor(1, LIM)
    run(sup, 0.0, [pose(0.0, [0, 0, 1])])
    ev = run(sup, 0.05, [bad])
    assert kinds(ev) == [(1, "pose_rejected")]
    np.testing.assert_array_equal(sup.accepted[0].p, [0, 0, 1])
    assert sup.modes == [Mode.FLY]
    # a jump that persists means no accepted pose: the vehicle descends once that is stale
    ev = run(sup, 0.15, [Pose(0.15, bad.p, bad.q)])  # 1 m in 150 ms is still impossible
    assert kinds(ev) == [(1, "pose_rejected"), (1, "descend")]


def test_a_fast_but_possible_move_is_accepted():
    sup = Supervisor(1, LIM)
    run(sup, 0.0, [pose(0.0, [0, 0, 1])])
    assert run(sup, 0.05, [pose(0.05, [0.19, 0, 1])]) == []  # 3.8 m/s over 50 ms < 3 m/s * 0.05 + 0.05 m
    assert sup.accepted[0].p[0] == 0.19


def test_geofence_stops_the_vehicle_and_lands_the_others():
    sup = Supervisor(3, LIM)
    run(sup, 0.0, [pose(0.0, [1.9, 0, 1]), pose(0.0, [0, 0, 1]), pose(0.0, [0, 1, 1])])
    ev = run(sup, 0.05, [pose(0.05, [2.01, 0, 1]), pose(0.05, [0, 0, 1]), pose(0.05, [0, 1, 1])])
    assert kinds(ev) == [(1, "stop"), (2, "land"), (3, "land")]
    assert sup.modes == [Mode.STOP, Mode.LAND, Mode.LAND]
    np.testing.assert_allclose(sup.landing_target(1, 0.05 + 1.0), [0, 0, 1 - LIM.land_speed_mps])


def test_tilt_beyond_the_limit_stops():
    half = math.radians(40.0) / 2  # 40 deg about x
    q = [math.cos(half), math.sin(half), 0.0, 0.0]
    assert tilt_deg(q) == pytest.approx(40.0)
    sup = Supervisor(2, LIM)
    ev = run(sup, 0.0, [pose(0.0, [0, 0, 1], q), pose(0.0, [1, 0, 1])])
    assert kinds(ev) == [(1, "stop"), (2, "land")]


def test_lost_link_lands_the_others():
    sup = Supervisor(3, LIM)
    ps = [pose(0.0, [0, 0, 1]), pose(0.0, [1, 0, 1]), pose(0.0, [0, 1, 1])]
    ev = run(sup, 0.0, ps, [True, False, True])
    assert kinds(ev) == [(2, "link_lost"), (1, "land"), (3, "land")]
    assert sup.modes == [Mode.LAND, Mode.LOST, Mode.LAND]


def test_landing_ends_below_the_landed_height():
    sup = Supervisor(1, LIM)
    run(sup, 0.0, [pose(0.0, [0, 0, 1])])
    assert kinds(sup.land(0, 0.0, "test")) == [(1, "land")]
    for k, z in enumerate(np.linspace(1.0, 0.06, 20)):
        assert run(sup, 0.05 * k, [pose(0.05 * k, [0, 0, z])]) == []
    ev = run(sup, 1.0, [pose(1.0, [0, 0, 0.04])])
    assert kinds(ev) == [(1, "landed")] and sup.done


def test_abort_descends_everything_still_flying():
    sup = Supervisor(2, LIM)
    run(sup, 0.0, [pose(0.0, [0, 0, 1]), pose(0.0, [1, 0, 1])])
    ev = sup.abort(0.05, "Ctrl-C")
    assert kinds(ev) == [(0, "abort"), (1, "descend"), (2, "descend")]


def test_low_or_missing_battery_refuses_takeoff():
    ev = battery_check([4.1, 3.5, None], [3.8, 3.8, 3.8])
    assert kinds(ev) == [(2, "takeoff_refused"), (3, "takeoff_refused")]
    assert battery_check([3.8], [3.8]) == []
