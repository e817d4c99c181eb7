"""QP solver backends. The numerical core receives a backend factory; only this package imports a solver.

:func:`make_backend` picks the backend named by ``settings.backend`` (``"osqp"``: the sparse QP by
ADMM; ``"daqp"``: the input-condensed QP by a dual active-set method), importing it only then.
"""

from repro.core.status import QPStatus

__all__ = ["QPStatus", "make_backend"]


def make_backend(P, A, settings):
    """Backend factory ``(P, A, settings) -> backend`` for :class:`repro.core.rti.RTIController`."""
    name = getattr(settings, "backend", "osqp")
    if name == "daqp":
        from repro.solvers import daqp_backend

        return daqp_backend.make_backend(P, A, settings)
    from repro.solvers import osqp_backend

    return osqp_backend.make_backend(P, A, settings)
