"""Solver-independent QP status (STYLE §4): map solver statuses by *name*, unknown means FAILED."""

from enum import Enum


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
