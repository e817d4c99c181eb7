"""The verdict of a run: was it safe, did the controller work, did it finish — from its summary numbers.

A run's verdict has three levels, each with an exit status of ``repro simulate``:

- ``failed`` (exit :data:`EXIT_FAILED`, always): the run was aborted (the plant blew up or a UAV left the
  box far behind, :func:`repro.sim.simulate.blow_up`) or every QP failed, so no number of the run describes a
  controlled flight;
- ``unsafe`` (exit :data:`EXIT_UNSAFE` with ``--strict``, else 0): a collision between UAVs (``d_ij <= 1``)
  or with a cylinder (``d_im <= 0``), a position outside the box by more than :data:`BOX_TOL_M`, or a
  failed QP (its step flew the held input);
- ``safe`` otherwise. Fallback solves and slack use are reported, not judged: a fallback QP is solved, and a
  slack only shows in the plan; the flown distances above are the judge.

Pure: reads a summary dict (:func:`repro.core.analysis.summarize`), no files, no prints.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["BOX_TOL_M", "EXIT_UNSAFE", "EXIT_FAILED", "SLACK_TOL", "Verdict", "verdict"]

EXIT_UNSAFE = 3
"""Exit status of ``repro simulate --strict`` (and ``repro sweep --strict``) on an unsafe verdict."""
EXIT_FAILED = 4
"""Exit status of ``repro simulate`` when the run aborted or every QP failed."""
BOX_TOL_M = 1e-3
"""Box violations up to 1 mm are not judged: the box is a soft QP constraint met to OSQP's tolerance."""
SLACK_TOL = 1e-4
"""A step "uses slack" when its largest slack exceeds this (the summary's ``slack_steps``)."""


@dataclass(frozen=True)
class Verdict:
    """What happened in one run (counts over all samples, solves and UAVs)."""

    collision_pairs: int
    collision_obstacles: int
    collision_samples_uav: int
    collision_samples_obstacle: int
    failed_qps: int
    fallback_qps: int
    solves: int
    slack_steps: int
    max_slack: float
    box_violation_m: float
    aborted: bool
    abort_reason: str | None

    @property
    def all_qps_failed(self) -> bool:
        return self.solves > 0 and self.failed_qps == self.solves

    @property
    def failed(self) -> bool:
        return self.aborted or self.all_qps_failed

    @property
    def unsafe(self) -> bool:
        return (self.failed or self.collision_samples_uav > 0 or self.collision_samples_obstacle > 0
                or self.box_violation_m > BOX_TOL_M or self.failed_qps > 0)

    @property
    def label(self) -> str:
        return "FAILED" if self.failed else "UNSAFE" if self.unsafe else "safe"

    def problems(self) -> list[str]:
        """What makes the verdict failed or unsafe (empty when safe)."""
        out = []
        if self.aborted:
            out.append(f"aborted: {self.abort_reason}")
        if self.all_qps_failed:
            out.append(f"every QP failed ({self.failed_qps}/{self.solves})")
        elif self.failed_qps:
            out.append(f"{self.failed_qps} failed QPs")
        if self.collision_samples_uav:
            out.append(f"{self.collision_pairs} colliding UAV pairs (d_ij <= 1)")
        if self.collision_samples_obstacle:
            out.append(f"{self.collision_obstacles} UAV-cylinder collisions (d_im <= 0)")
        if self.box_violation_m > BOX_TOL_M:
            out.append(f"box violation {self.box_violation_m:.3g} m")
        return out

    def line(self) -> str:
        """The one-line verdict ``repro simulate`` prints."""
        parts = [
            f"verdict: {self.label}",
            f"collisions: {self.collision_pairs} pairs, {self.collision_obstacles} UAV-cylinder",
            f"failed QPs: {self.failed_qps}/{self.solves}",
            f"fallback QPs: {self.fallback_qps}",
            f"slack: {self.slack_steps} steps (max {self.max_slack:.3g})",
            f"box violation: {self.box_violation_m:.3g} m",
            "aborted: " + (f"yes ({self.abort_reason})" if self.aborted else "no"),
        ]
        return "; ".join(parts)

    def exit_code(self, strict: bool) -> int:
        """0, :data:`EXIT_UNSAFE` (only with ``strict``) or :data:`EXIT_FAILED`."""
        if self.failed:
            return EXIT_FAILED
        return EXIT_UNSAFE if strict and self.unsafe else 0

    def columns(self) -> dict:
        """The verdict as columns of a sweep table."""
        return {"verdict": self.label, "aborted": self.aborted, "all_qps_failed": self.all_qps_failed,
                "collision_pairs": self.collision_pairs, "collision_obstacles": self.collision_obstacles,
                "box_violation_m": self.box_violation_m}


def verdict(summary: dict) -> Verdict:
    """The :class:`Verdict` of a run summary (:func:`repro.core.analysis.summarize`, ``meta.json["summary"]``)."""
    return Verdict(
        collision_pairs=int(summary.get("n_collision_pairs", 0)),
        collision_obstacles=int(summary.get("n_collision_obstacles", 0)),
        collision_samples_uav=int(summary["collisions_uav"]),
        collision_samples_obstacle=int(summary["collisions_obstacle"]),
        failed_qps=int(summary["failed_solves"]),
        fallback_qps=int(summary["fallback_solves"]),
        solves=int(summary["solves"]),
        slack_steps=int(summary["slack_steps"]),
        max_slack=float(summary["max_slack"]),
        box_violation_m=float(summary["box_violation_m"]),
        aborted=bool(summary.get("aborted", False)),
        abort_reason=summary.get("abort_reason"),
    )
