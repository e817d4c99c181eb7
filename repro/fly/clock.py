"""Time for the flight loop: the wall clock, and a virtual clock that makes emulated flights fast.

Both give ``now()`` [s] and ``sleep_until(t)``. The loop is written once against this interface; a
test or ``repro fly --link sim --fast`` swaps the clock, nothing else.
"""

from __future__ import annotations

import time


class WallClock:
    """Monotonic wall time [s] since construction (``time.perf_counter``)."""

    def __init__(self):
        self._t0 = time.perf_counter()

    def now(self) -> float:
        return time.perf_counter() - self._t0

    def sleep_until(self, t: float) -> None:
        """Sleep until ``now() >= t``; returns at once when ``t`` has passed."""
        while (dt := t - self.now()) > 0:
            time.sleep(dt)


class VirtualClock:
    """A clock that jumps: ``sleep_until(t)`` sets the time to ``t`` at once (emulated flights only)."""

    def __init__(self, t0: float = 0.0):
        self._t = float(t0)

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        self._t = max(self._t, float(t))
