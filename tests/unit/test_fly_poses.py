"""Real motion-capture backends through the child-process reader: a deadline instead of a hang."""

import time

import pytest

pytest.importorskip("motioncapture")

from repro.fly.clock import WallClock  # noqa: E402
from repro.fly.poses import MocapError, MocapSource  # noqa: E402


def test_a_backend_streaming_only_empty_frames_is_not_connected():
    # the library's mock, and VRPN with no server, stream frames without a rigid body (finding 9 of issue 19)
    for kind in ("mock", "vrpn"):
        t0 = time.perf_counter()
        with pytest.raises(MocapError, match=rf"^{kind} at '127.0.0.1': no frame with a rigid body within 1 s"):
            MocapSource(kind, "127.0.0.1", WallClock(), connect_timeout_s=1.0)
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
