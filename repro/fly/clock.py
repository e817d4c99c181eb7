"""Time for the flight: the wall clock, and a virtual clock that makes emulated flights fast.

Both give ``now()`` [s], ``sleep_until(t)`` and ``periodic(period, fn)``, which runs ``fn()`` every
``period`` seconds independently of whoever sleeps (the setpoint streamer). The flight is written
once against this interface; a test or ``repro fly --link sim --fast`` swaps the clock, nothing else.

- :class:`WallClock`: ``periodic`` is a thread of its own (fixed-rate schedule, no drift: a late
  call is followed by the next one on the grid);
- :class:`VirtualClock`: time only moves in ``sleep_until`` (and ``spend``), which first runs every
  periodic call falling due on the way, each at its own time. ``spend(dt)`` moves the clock by
  ``dt`` as if the caller had been busy for it: the flight charges its controller's measured compute
  time this way, so a slow solve is as visible to the vehicles under ``--fast`` as on the wall clock.
"""

from __future__ import annotations

import threading
import time


class _Periodic:
    """A fixed-rate call of ``fn`` in its own thread (wall clock)."""

    def __init__(self, clock, period: float, fn, name: str):
        self.clock, self.period, self.fn = clock, float(period), fn
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name=name)
        self._thread.start()

    def _run(self) -> None:
        nxt = self.clock.now()
        while not self._stop.is_set():
            self.fn()
            nxt += self.period
            now = self.clock.now()
            if nxt < now:  # late: skip to the grid point ahead, never a burst of catch-up calls
                nxt += self.period * int((now - nxt) / self.period + 1)
            self._stop.wait(max(nxt - self.clock.now(), 0.0))

    def stop(self) -> None:
        self._stop.set()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout=5.0)


class WallClock:
    """Monotonic wall time [s] since construction (``time.perf_counter``)."""

    virtual = False

    def __init__(self):
        self._t0 = time.perf_counter()

    def now(self) -> float:
        return time.perf_counter() - self._t0

    def sleep_until(self, t: float) -> None:
        """Sleep until ``now() >= t``; returns at once when ``t`` has passed."""
        while (dt := t - self.now()) > 0:
            time.sleep(dt)

    def spend(self, dt: float) -> None:
        """Wall time passes by itself: nothing to do."""

    def periodic(self, period: float, fn, name: str = "periodic") -> _Periodic:
        return _Periodic(self, period, fn, name)


class _VirtualPeriodic:
    def __init__(self, clock, period: float, fn):
        self.clock, self.period, self.fn = clock, float(period), fn
        self.next = clock.now()
        self.stopped = False

    def stop(self) -> None:
        self.stopped = True
        if self in self.clock._periodic:
            self.clock._periodic.remove(self)


class VirtualClock:
    """A clock that jumps: ``sleep_until(t)`` runs the periodic calls due before ``t``, then sets the
    time to ``t`` (emulated flights only)."""

    virtual = True

    def __init__(self, t0: float = 0.0):
        self._t = float(t0)
        self._periodic: list[_VirtualPeriodic] = []
        self._running = False

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        t = float(t)
        if not self._running:  # a periodic call that sleeps does not run the others again
            self._running = True
            try:
                while self._periodic:
                    p = min(self._periodic, key=lambda q: q.next)
                    if p.next > t + 1e-12:
                        break
                    self._t = max(self._t, p.next)
                    p.next += p.period
                    p.fn()
            finally:
                self._running = False
        self._t = max(self._t, t)

    def spend(self, dt: float) -> None:
        """The caller was busy for ``dt`` seconds: time moves on, periodic calls run on the way."""
        self.sleep_until(self._t + max(float(dt), 0.0))

    def periodic(self, period: float, fn, name: str = "periodic") -> _VirtualPeriodic:
        p = _VirtualPeriodic(self, period, fn)
        self._periodic.append(p)
        return p
