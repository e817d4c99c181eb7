"""The paper-check report (paper_check/REPORT.md): every claim "paper says / code gives / holds", the errata with
their demonstrations, and the flight claims on a third-party vehicle model, rendered as Markdown.

:func:`write_report` evaluates the claims (:mod:`repro.experiments.claims`) and errata
(:mod:`repro.experiments.errata`) on the saved runs and writes the file atomically; :func:`render_report` and
:func:`render_vehicle_table` only render results handed in. Tables go through :func:`repro.io.tables.table`.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable, Mapping
from pathlib import Path

from repro.experiments import claims, errata
from repro.experiments.claims import ClaimResult
from repro.experiments.errata import ErratumResult
from repro.io.tables import table

__all__ = ["VEHICLE_CLAIMS", "VEHICLE_RESULTS", "outcome_sentence", "render_report", "render_vehicle_table",
           "write_report"]

VEHICLE_CLAIMS = ("C6", "C7", "C8", "C9", "C10", "C11", "C15")
"""Claims evaluated a second time on flights of a third-party vehicle model (saved runs under
``<results>/vehicle/``, written by ``make vehicle``)."""

VEHICLE_RESULTS = "vehicle"
"""Sub-directory of the results root holding the third-party vehicle runs (hexagon, letters, ...)."""

_CLAIM_HEADERS = ["claim", "where", "paper says", "code gives", "holds"]


def _holds(value: bool | None) -> str:
    return {True: "yes", False: "**no**", None: "not evaluated"}[value]


def _claim_rows(results: Iterable[ClaimResult]) -> list[list[str]]:
    return [[r.id, r.where, r.paper_says, r.code_gives, _holds(r.holds)] for r in results]


# pragma: no mutate start  (rendering and file plumbing; the rows are _claim_rows; docs/mutation.md)
def render_vehicle_table(results: Iterable[ClaimResult]) -> str:
    """Markdown section: the flight claims on RotorPy's Crazyflie (a vehicle model this toolkit did not write)."""
    lines = ["", "## The same claims on a third-party vehicle model (RotorPy Crazyflie, simulated)", "",
             "The hexagon, letters and hardware flights of `configs/vehicle/` (`make vehicle`): RotorPy 3's Crazyflie with "
             "motor dynamics, aerodynamics and its own attitude loop as the plant, the NMPC with a model identified "
             "from it (`repro steptest`, `repro identify`: dead time, speed, obstacle and pair margins, input-rate weight) and "
             "the reference model's anti-windup leash. "
             "Measured on the plant's positions.", ""]
    results = list(results)
    if all(r.holds is None for r in results):
        lines += ["Not evaluated here: there are no saved vehicle runs. Run `make vehicle` (minutes of CPU: RotorPy "
                  "steps at 0.01 s), then `make figures` again.", ""]
    lines.append(table(_CLAIM_HEADERS, _claim_rows(results), escape=True))
    return "\n".join(lines) + "\n"
# pragma: no mutate end


def _errata_of(r: ClaimResult) -> list[str]:
    """The errata a claim's location cites (``where = "... erratum E5 ..."``): there the paper is known wrong."""
    return re.findall(r"\berratum (E\d+)", r.where)


def outcome_sentence(results: Iterable[ClaimResult]) -> str:
    """Which "no" verdicts are expected (the claim cites an erratum: the paper is wrong there) and which are not,
    from the verdicts themselves; also a cited erratum whose claim holds, which contradicts the erratum."""
    results = list(results)
    expected = [r for r in results if r.holds is False and _errata_of(r)]
    unexpected = [r for r in results if r.holds is False and not _errata_of(r)]
    contradicted = [r for r in results if r.holds is True and _errata_of(r)]
    parts = []
    if expected:
        parts.append("\"holds = **no**\" on " + ", ".join(
            f"{r.id} (erratum {', '.join(_errata_of(r))})" for r in expected)
            + (" is the expected outcome: the paper's statement there is wrong." if len(expected) == 1
               else " are expected outcomes: the paper's statements there are wrong."))
    if unexpected:
        parts.append(f"{', '.join(r.id for r in unexpected)} {'does' if len(unexpected) == 1 else 'do'} not hold "
                     "on this code and no erratum explains it: see the rows.")
    if contradicted:
        parts.append(f"{', '.join(r.id for r in contradicted)} {'holds' if len(contradicted) == 1 else 'hold'} "
                     "although the cited erratum says the paper is wrong there: check the erratum's demonstration.")
    return " ".join(parts)


def render_report(results: Iterable[ClaimResult], errata_results: Iterable[ErratumResult]) -> str:
    """Markdown: the claims table (claim / where / paper says / code gives / holds), then the errata table."""
    results, errata_results = list(results), list(errata_results)
    n_eval = sum(r.holds is not None for r in results)
    n_false = sum(r.holds is False for r in results)
    lines = [
        "# Paper check: what the paper says and what the code gives",
        "",
        f"{len(results)} claims (docs/claims.md), {n_eval} evaluated: {sum(r.holds is True for r in results)} hold, "
        f"{n_false} {'does' if n_false == 1 else 'do'} not. " + outcome_sentence(results),
        "",
        table(_CLAIM_HEADERS, _claim_rows(results), escape=True),
        "", "## Errata (docs/errata.md)", "",
        table(["erratum", "where", "severity", "correction", "numeric demonstration"],
              [[e.id, e.where, e.severity, e.correction, e.demonstration or "text only"] for e in errata_results],
              escape=True),
    ]
    return "\n".join(lines) + "\n"


# pragma: no mutate start  (rendering and file plumbing; the rows are _claim_rows; docs/mutation.md)
def write_report(path: str | Path, runs: Mapping, *, config_root: str | Path, results_root: str | Path,
                 claims_path: str | Path) -> Path:
    """Evaluate every claim and erratum and write the Markdown report atomically; returns its path.

    ``runs`` maps run names to loaded runs (:class:`repro.io.saved_run.LoadedRun`); they are handed to the
    claims as ``name -> (Scenario, SimResult, RunMetrics, meta)`` when :class:`~repro.experiments.claims.ClaimContext`
    has a ``runs`` field, otherwise the claims read the same runs from ``results_root/<name>``. The vehicle
    table reads ``results_root/vehicle``.
    """
    from repro.io.results import atomic_write_text

    fields = {f.name for f in dataclasses.fields(claims.ClaimContext)}
    kwargs = {"config_root": config_root, "results_root": results_root, "claims_path": claims_path}
    if "runs" in fields:
        kwargs["runs"] = {name: (r.scenario, r.result, r.metrics, r.meta) for name, r in runs.items()
                          if r.result is not None}
    ctx = claims.ClaimContext(**kwargs)
    text = render_report(claims.evaluate(None, ctx), errata.evaluate_errata(ctx))
    vehicle = claims.ClaimContext(config_root=config_root, claims_path=claims_path,
                                  results_root=Path(results_root) / VEHICLE_RESULTS)
    text += render_vehicle_table(claims.evaluate(VEHICLE_CLAIMS, vehicle))
    atomic_write_text(path, text)
    return Path(path)
# pragma: no mutate end
