"""Solver-independent QP status: map solver statuses by *name*, unknown means FAILED."""

from dataclasses import dataclass
from enum import Enum

import numpy as np


class QPStatus(Enum):
    SOLVED = "solved"
    INACCURATE = "solved_inaccurate"
    MAX_ITER = "max_iter"
    INFEASIBLE = "infeasible"
    FAILED = "failed"

    @property
    def usable(self) -> bool:
        """Whether the primal solution may be applied (solved, or solved to reduced accuracy)."""
        return self in (QPStatus.SOLVED, QPStatus.INACCURATE)


#: integer codes stored per step in saved runs
STATUS_CODES = {s: k for k, s in enumerate(QPStatus)}


@dataclass
class QPSolution:
    """One member's QP solution, as every backend returns it."""

    x: np.ndarray  # (n_var,) decision vector of the sparse QP (repro.core.qp layout)
    y: np.ndarray | None  # multipliers in OSQP's convention (None when the backend has none to warm-start OSQP)
    status: QPStatus
    iterations: int  # iterations of the primary solver (a fallback's are not added)
    solve_time_s: float
    fallback: bool = False  # solved by the fallback solver
