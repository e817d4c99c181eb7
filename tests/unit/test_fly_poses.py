"""Real motion-capture backends through the child-process reader: a deadline instead of a hang."""

import time

import pytest

pytest.importorskip("motioncapture")

from repro.fly.clock import WallClock  # noqa: E402
from repro.fly.poses import MocapError, MocapSource  # noqa: E402


def test_mock_backend_streams_frames_through_the_reader():
    src = MocapSource("mock", "unused", WallClock(), connect_timeout_s=10.0)
    try:
        assert src.read() == {}  # the library's mock has no rigid bodies: an empty frame, but a frame
        assert src._proc.poll() is None
    finally:
        src.close()
    assert src._proc.poll() is not None  # the child is gone


@pytest.mark.parametrize("kind", ["vicon", "optitrack"])
def test_no_server_is_a_one_line_error_within_the_deadline(kind):
    # with no server these two backends block inside the library, holding the interpreter lock
    t0 = time.perf_counter()
    with pytest.raises(MocapError, match=rf"^{kind} at '127.0.0.1': no frame within 1 s; expected a running"):
        MocapSource(kind, "127.0.0.1", WallClock(), connect_timeout_s=1.0)
    assert time.perf_counter() - t0 < 5.0


def test_backend_error_is_reported():
    with pytest.raises(MocapError, match="qualisys at '127.0.0.1': RuntimeError"):
        MocapSource("qualisys", "127.0.0.1", WallClock(), connect_timeout_s=10.0)
