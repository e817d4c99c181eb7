"""Real motion-capture backends through the child-process reader: a deadline instead of a hang."""

import time

import pytest

pytest.importorskip("motioncapture")

from repro.fly.clock import WallClock  # noqa: E402
from repro.fly.poses import MocapError, MocapSource  # noqa: E402


@pytest.mark.parametrize("kind, host", [("mock", "unused"), ("vrpn", "127.0.0.1")])
def test_a_stream_without_rigid_bodies_is_not_a_connection(kind, host):
    """VRPN with no server (and the library's mock) deliver empty frames at once; main counted that as
    connected and the flight went on to refuse take-off for missing poses, or worse (finding 9)."""
    t0 = time.perf_counter()
    with pytest.raises(MocapError, match=rf"^{kind} at '{host}': no frame with a rigid body within 1 s"):
        MocapSource(kind, host, WallClock(), connect_timeout_s=1.0)
    assert time.perf_counter() - t0 < 5.0


@pytest.mark.parametrize("kind", ["vicon", "optitrack"])
def test_no_server_is_a_one_line_error_within_the_deadline(kind):
    # with no server these two backends block inside the library, holding the interpreter lock
    t0 = time.perf_counter()
    with pytest.raises(MocapError, match=rf"^{kind} at '127.0.0.1': no frame with a rigid body within 1 s"):
        MocapSource(kind, "127.0.0.1", WallClock(), connect_timeout_s=1.0)
    assert time.perf_counter() - t0 < 5.0


def test_backend_error_is_reported():
    with pytest.raises(MocapError, match="qualisys at '127.0.0.1': RuntimeError"):
        MocapSource("qualisys", "127.0.0.1", WallClock(), connect_timeout_s=10.0)


def test_injected_yaw_flip_and_frozen_stream():
    """The mocap faults the supervisor must detect: a yaw off by 180 deg, and a stream that re-sends the last
    pose with fresh stamps."""
    import numpy as np

    from repro.core.rotations import euler_zyx_from_quaternion, quaternion_from_euler_zyx
    from repro.fly.clock import VirtualClock
    from repro.fly.poses import FaultyPoses, Pose, PoseFaults

    clock = VirtualClock()

    class Moving:
        def read(self):
            t = clock.now()
            return {"cf1": Pose(t, np.array([t, 0.0, 1.0]), quaternion_from_euler_zyx(np.array([0.0, 0.0, 0.3])))}

        def close(self):
            pass

    src = FaultyPoses(Moving(), PoseFaults(yaw_flips=[("cf1", 1.0, 2.0)], frozen=[("cf1", 3.0, 4.0)]), clock)
    yaw = lambda pose: float(euler_zyx_from_quaternion(pose.q)[2])  # noqa: E731
    clock.sleep_until(0.5)
    assert yaw(src.read()["cf1"]) == pytest.approx(0.3)
    clock.sleep_until(1.5)
    flipped = src.read()["cf1"]
    assert yaw(flipped) == pytest.approx(0.3 - np.pi) and np.linalg.norm(flipped.q) == pytest.approx(1.0)
    clock.sleep_until(2.9)
    src.read()
    clock.sleep_until(3.5)
    frozen = src.read()["cf1"]
    assert frozen.t == 3.5 and frozen.p[0] == pytest.approx(2.9)  # fresh stamp, stale content
    clock.sleep_until(4.5)
    assert src.read()["cf1"].p[0] == pytest.approx(4.5)
