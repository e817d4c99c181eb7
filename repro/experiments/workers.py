"""Process pools whose workers never outlive the process that started them.

Edge module. A ``ProcessPoolExecutor`` worker blocks in a long simulation; if its parent is killed
(``kill -9``, an OOM kill, a closed terminal) nothing tells it to stop, and it would go on writing
into a sweep directory nobody watches. Two guards end it:

- on Linux the worker asks the kernel for ``SIGKILL`` when its parent dies
  (``prctl(PR_SET_PDEATHSIG)``, through ctypes: no dependency);
- on every platform a daemon thread in the worker polls ``os.getppid()`` every
  :data:`WATCH_PERIOD_S` seconds and exits the worker when the parent has gone (re-parenting
  changes it), which also covers the case where the kernel signal is tied to a parent thread.

multiprocessing's resource tracker exits by itself once every process holding its pipe is gone.
In the parent, :func:`guarded_pool` turns SIGTERM into an interruption and terminates the workers
on any exit from the ``with`` block that is not a normal one, instead of waiting for their runs.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor

__all__ = ["WATCH_PERIOD_S", "guarded_pool", "watch_parent"]

#: how often a worker checks that its parent is alive [s]
WATCH_PERIOD_S = 0.5
_PR_SET_PDEATHSIG = 1  # from <linux/prctl.h>


def _exit_when_orphaned(parent: int) -> None:
    while True:
        time.sleep(WATCH_PERIOD_S)
        if os.getppid() != parent:
            os._exit(1)  # no cleanup: the parent that would read our results is gone


def watch_parent(parent: int) -> None:
    """Worker initializer: end this process when ``parent`` (its parent's pid) dies."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watchdog thread below still ends the worker
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)
    threading.Thread(target=_exit_when_orphaned, args=(parent,), daemon=True, name="watch-parent").start()


def _init_worker(parent: int, initializer) -> None:
    watch_parent(parent)
    if initializer is not None:
        initializer()


class _Terminated(KeyboardInterrupt):
    """SIGTERM received by the parent: unwinds like Ctrl-C so that the pool is shut down."""


def _raise_terminated(signum, frame):
    raise _Terminated(f"signal {signum}")


@contextlib.contextmanager
def guarded_pool(workers: int, initializer=None) -> Iterator[ProcessPoolExecutor]:
    """A spawn-context ``ProcessPoolExecutor`` whose workers die with this process.

    ``initializer`` (a picklable function of no arguments), if given, runs in every worker after the
    parent watch (e.g. :func:`repro.sim.kernels.warm`: the compiled kernels loaded before any run).

    On a normal exit the pool is shut down and waited for. On an exception (including Ctrl-C and
    SIGTERM, which is turned into :class:`KeyboardInterrupt` while the pool runs, in the main
    thread) pending work is cancelled and the workers are terminated at once.
    """
    ctx = multiprocessing.get_context("spawn")  # clean interpreters: no inherited locks or threads
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                               initargs=(os.getpid(), initializer))
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield pool
    except BaseException:
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for p in procs:  # a worker deep in a simulation would otherwise finish it first
            with contextlib.suppress(Exception):
                p.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    else:
        pool.shutdown(wait=True)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
