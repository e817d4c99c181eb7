"""QP solver backends. The numerical core receives a backend factory; only this package imports a solver."""

from repro.solvers.status import QPStatus

__all__ = ["QPStatus"]
