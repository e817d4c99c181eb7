"""A swarm's on-board step on several processes: :class:`ParallelSwarm` (``simulate(..., workers=W)``).

The UAVs are cut into W contiguous slices. This process flies the first slice itself; each other slice
lives in a worker process, a :class:`repro.sim.simulate.Swarm` holding only those UAVs
(``members=(lo, hi)``): their perception, formation inputs, horizon references and one batched NMPC
controller, exactly the computation a computer flying those UAVs would do. Each control step, the
measured states of the whole swarm and the reference models go to every worker through a pipe, all
slices are stepped at once, and their inputs and solver statistics come back and are concatenated in
UAV order. No UAV's computation depends on which slice it is in, so every input is bit-identical to
the one-process step (tested).

Why processes and not threads (docs/numerics.md#parallel-swarm): most of a step is Python that
holds the GIL (per-UAV perception, the DAQP call of each QP, the controller's bookkeeping); in the
n = 1000 profile the compiled kernels that could release it were a quarter of the step, so two
threads could gain at most ~1.15x, where two processes halve the on-board step. The pipe traffic is
small (the (n, 9) states out, the slice's (m, 4) inputs and statistics back).

Workers are started with the "spawn" method (clean interpreters: no inherited locks or threads), load
the compiled kernels before they report ready (:func:`repro.sim.kernels.warm`), and end when this
process closes the pool or dies (their pipe reaches end of file).
"""

from __future__ import annotations

import multiprocessing
import time
import traceback

import numpy as np

from repro.core.scenario import Scenario
from repro.errors import ConfigError

__all__ = ["ParallelSwarm", "slices"]

#: how long a worker may take to start (imports, kernels loaded, controllers built) [s]
START_TIMEOUT_S = 300.0


#: how much smaller this process's slice is than a worker's: besides its UAVs it runs the plant, the measurements
#: and the statistics (measured at n = 1000 with two processes: ~12 of this process's ~51 ms CPU per step, the
#: worker's slice alone ~39 ms; a slice of 0.42 n instead of 0.5 n evens them)
FIRST_SLICE_DISCOUNT = 0.3


def slices(n: int, workers: int, first_discount: float = 0.0) -> list[tuple[int, int]]:
    """``workers`` contiguous slices ``(lo, hi)`` of ``range(n)`` (none empty): equal, except the first, which is
    smaller by the fraction ``first_discount`` of a slice."""
    w = max(1, min(int(workers), n))
    weights = np.array([1.0 - first_discount] + [1.0] * (w - 1))
    cuts = np.concatenate([[0.0], np.cumsum(weights) / weights.sum() * n]).round().astype(int)
    cuts = np.maximum(cuts, np.arange(w + 1)) if n >= w else cuts  # (no empty slice)
    return [(int(a), int(b)) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]


def _serve(conn, swarm_type, s: Scenario, backend_factory, members: tuple[int, int]) -> None:
    """Worker process: build the slice's swarm (``swarm_type``), then answer step messages until told to stop."""
    try:
        from repro.sim import kernels

        kernels.warm()
        swarm = swarm_type(s, backend_factory, batched=True, members=members)
        conn.send(("ready", None))
    except Exception:  # noqa: BLE001  reported to the parent, which raises it
        conn.send(("error", traceback.format_exc()))
        return
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):  # the parent has gone
            return
        kind = msg[0]
        try:
            if kind == "step":
                conn.send(("ok", swarm.step(*msg[1:])))
            elif kind == "remove":
                swarm.remove_from_formation(msg[1])
                conn.send(("ok", None))
            else:  # "close"
                return
        except Exception:  # noqa: BLE001
            conn.send(("error", traceback.format_exc()))


class ParallelSwarm:
    """The interface of :class:`repro.sim.simulate.Swarm` (batched), its slices stepped on ``workers`` processes.

    Parameters
    ----------
    s : Scenario
    backend_factory : callable
        Must be picklable (a module-level function such as :func:`repro.solvers.make_backend`): the
        workers build their own backends with it.
    workers : int
        Processes in all, this one included (>= 2; at most one per UAV).
    swarm_type : type
        The on-board logic of a slice, :class:`repro.sim.simulate.Swarm` (handed in, as the backend factory is,
        so that this module does not import the loop that uses it); must be importable by name.
    """

    def __init__(self, s: Scenario, backend_factory, workers: int, swarm_type):
        if s.faults.drop_probability > 0:
            raise ConfigError("simulate: workers > 1 does not support faults.drop_probability > 0 (each UAV's view "
                              "of the others is an (n, n) array held in one process); run with one worker")
        if s.sim.trace:
            raise ConfigError("simulate: workers > 1 does not support sim.trace = true (the controller trace is "
                              "gathered in one process); run with one worker")
        n = s.n_agents
        self.slices = slices(n, workers, FIRST_SLICE_DISCOUNT)
        self.local = swarm_type(s, backend_factory, batched=True, members=self.slices[0])
        self.params = self.local.params
        self.batched = True
        ctx = multiprocessing.get_context("spawn")
        self._workers = []
        try:
            for members in self.slices[1:]:
                parent, child = ctx.Pipe()
                proc = ctx.Process(target=_serve, args=(child, swarm_type, s, backend_factory, members), daemon=True,
                                   name=f"repro-swarm-{members[0]}-{members[1]}")
                proc.start()
                child.close()
                self._workers.append((members, parent, proc))
            for members, conn, _ in self._workers:
                self._answer(members, conn, timeout=START_TIMEOUT_S)
        except BaseException:
            self.close()
            raise

    def _answer(self, members, conn, timeout: float | None = None):
        if timeout is not None and not conn.poll(timeout):
            raise RuntimeError(f"simulate: the worker for UAVs {members[0] + 1}..{members[1]} did not start "
                               f"within {timeout:.0f} s")
        try:
            kind, value = conn.recv()
        except (EOFError, OSError) as exc:
            raise RuntimeError(f"simulate: the worker for UAVs {members[0] + 1}..{members[1]} died") from exc
        if kind == "error":
            raise RuntimeError(f"simulate: the worker for UAVs {members[0] + 1}..{members[1]} failed:\n{value}")
        return value

    def step(self, k: int, phase: int, x_meas, z, z_v, views=None, lead: float = 0.0):
        """:meth:`Swarm.step` of the whole swarm: (u (n, 4), u_f (n, 3), stats list, wall time).

        ``wall`` is the longest slice's controller time (the slices run at once).
        """
        if views is not None:  # (refused at construction; a programming error if it gets here)
            raise ValueError("ParallelSwarm.step: views are not supported")
        for _, conn, _ in self._workers:
            conn.send(("step", k, phase, x_meas, z, z_v, None, lead))
        parts = [self.local.step(k, phase, x_meas, z, z_v, None, lead)]
        parts += [self._answer(members, conn) for members, conn, _ in self._workers]
        u = np.concatenate([p[0] for p in parts])
        u_f = np.concatenate([p[1] for p in parts])
        stats = [st for p in parts for st in p[2]]
        return u, u_f, stats, max(p[3] for p in parts)

    def remove_from_formation(self, idx: int) -> None:
        self.local.remove_from_formation(idx)
        for _, conn, _ in self._workers:
            conn.send(("remove", idx))
        for members, conn, _ in self._workers:
            self._answer(members, conn)

    def close(self) -> None:
        """Stop the workers (idempotent)."""
        for _, conn, _ in self._workers:
            try:
                conn.send(("close",))
            except (OSError, ValueError):
                pass
        deadline = time.monotonic() + 5.0
        for _, conn, proc in self._workers:
            proc.join(max(0.0, deadline - time.monotonic()))
            if proc.is_alive():
                proc.terminate()
                proc.join(1.0)
            conn.close()
        self._workers = []
