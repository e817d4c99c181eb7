"""Stored summary numbers of the paper runs, and the tolerances the slow regression test holds them to.

    python paper_check/regression.py --results results          # simulate missing runs, print the numbers
    python paper_check/regression.py --results results --write  # ... and store them in expected_summaries.json

The runs are the ``[[runs]]`` of ``configs/figures.toml`` (what ``make figures`` simulates); a finished run
of the same resolved config under ``--results`` is reused, so after ``make figures`` this only reads. Run it
again (with ``--write``) whenever a change is *meant* to move the numbers (a new QP formulation, new solver
settings), and say in the commit which numbers moved and why: ``paper_check/test_paper_runs.py`` fails on
any other move beyond the tolerances below.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = ROOT / "configs" / "figures.toml"
EXPECTED = Path(__file__).resolve().parent / "expected_summaries.json"

#: summary key -> (absolute tolerance, reason). The closed loop is deterministic for one code revision and
#: one set of library builds; across numpy/OSQP builds, solver rounding (1e-8 level in the iterates) can be
#: amplified by active constraints, so each tolerance is a small fraction of the margin the number is judged
#: against, large enough for rounding drift and far below any change of behaviour.
TOLERANCES: dict[str, tuple[float, str]] = {
    "min_dij": (0.01, "1 % of the collision threshold d_ij = 1"),
    "min_dim": (0.003, "a fifth of the smallest obstacle margin (+0.015 m) [m]"),
    "final_eps_f_per_edge": (0.002, "4 % of the 0.05 m convergence threshold of C8 [m]"),
    "final_max_eps_v": (0.005, "10 % of the 0.05 m/s threshold of C9 [m/s]"),
    "final_max_pair_offset_error": (0.005, "5 % of the 0.1 m threshold of C10 [m]"),
    "final_max_track_p": (0.005, "10 % of the 0.05 m threshold of C15 [m]"),
    "final_max_track_v": (0.005, "10 % of the 0.05 m/s threshold of C15 [m/s]"),
    "max_speed": (0.02, "the speed margin the QP keeps below v_max [m/s]"),
    "box_violation_m": (0.001, "the 1 mm the verdict tolerates (repro.core.verdict.BOX_TOL_M) [m]"),
    "input_box_violation": (0.0, "applied inputs inside their box exactly (C11)"),
    "max_slack": (0.01, "1 cm of slack: a constraint the plan gave up on is a change of behaviour [m or m/s]"),
    "collisions_uav": (0, "a count: any new collision sample is a regression"),
    "collisions_obstacle": (0, "a count: any new obstacle contact is a regression"),
    "failed_solves": (0, "a count: every failed QP is a regression"),
}

#: runs that are *meant* to collide (the paper's first-collision check on the crossing swap and the letters, C6
#: and C12): how deep they collide moves with any benign change of rounding, so they are held to what matters:
#: whether they collide (yes/no) and how deep, within a band, instead of the sample counts and 1 % of d_ij
COLLIDING_TOLERANCES: dict[str, tuple[float, str]] = {
    "min_dij": (0.05, "a band of 5 % of the threshold around the stored depth of the collision"),
    "collisions_uav": (None, "collides yes/no (the number of samples in contact is not judged)"),
}


def _colliding(numbers: dict) -> bool:
    return numbers.get("collisions_uav", 0) > 0


def manifest_runs() -> dict:
    """``name -> (config path, overrides)`` of the figure runs."""
    from repro.io.manifest import load_manifest

    return {name: (spec.config, list(spec.overrides)) for name, spec in load_manifest(MANIFEST).runs.items()}


def simulate_runs(results: Path, names=None) -> dict[str, Path]:
    """Simulate every figure run (or ``names``) into ``results/<name>``, reusing finished ones."""
    from repro.io.config import load_scenario
    from repro.io.runner import run_scenario

    runs = manifest_runs()
    out = {}
    for name in names or runs:
        config, overrides = runs[name]
        out[name], _ = run_scenario(load_scenario(config, overrides=overrides), results / name, progress=False)
    return out


def summary_numbers(run_dirs: dict[str, Path]) -> dict[str, dict[str, float]]:
    """The :data:`TOLERANCES` keys of each run's stored summary (``meta.json``)."""
    from repro.io.results import read_meta

    return {name: {k: read_meta(d)["summary"][k] for k in TOLERANCES} for name, d in sorted(run_dirs.items())}


def compare(stored: dict[str, dict], now: dict[str, dict]) -> list[str]:
    """One line per number that moved beyond its tolerance (or run that appeared or vanished); [] if none.

    A run stored as colliding is held to :data:`COLLIDING_TOLERANCES` where they differ from :data:`TOLERANCES`.
    """
    moved = [f"run {name!r} is {'new' if name in now else 'gone'}: regenerate with --write"
             for name in sorted(set(stored) ^ set(now))]
    for name in sorted(set(stored) & set(now)):
        tolerances = TOLERANCES | (COLLIDING_TOLERANCES if _colliding(stored[name]) else {})
        for key, (tol, why) in tolerances.items():
            was, is_ = stored[name].get(key), now[name].get(key)
            if was is None or is_ is None:
                if was != is_:
                    moved.append(f"{name}.{key}: stored {was}, now {is_}")
            elif tol is None:
                if (was > 0) != (is_ > 0):
                    moved.append(f"{name}.{key}: stored {was}, now {is_} ({why})")
            elif abs(is_ - was) > tol:
                moved.append(f"{name}.{key}: stored {was}, now {is_} (tolerance {tol}: {why})")
    return moved


def provenance(rev: str | None = None) -> dict:
    from repro.io.results import code_digest, git_revision, versions

    return {"git_revision": git_revision(ROOT) if rev is None else rev, "versions": versions(),
            "code_digest": code_digest(),
            "command": "python paper_check/regression.py --results RESULTS --write"}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, required=True, help="run directories (reused when complete)")
    parser.add_argument("--write", action="store_true", help=f"store the numbers in {EXPECTED.name}")
    args = parser.parse_args(argv)
    from repro.errors import ReproError
    from repro.io.atomic import atomic_write_text
    from repro.io.results import git_revision

    existing = next(p for p in (args.results, *args.results.parents) if p.exists())
    if not existing.is_dir():  # checked before minutes of simulation, not after
        print(f"regression: error: --results {args.results}: {existing} is not a directory", file=sys.stderr)
        return 2
    rev = git_revision(ROOT)
    if args.write and (rev.endswith("+dirty") or rev == "unknown"):  # checked before minutes of simulation
        print(f"regression: error: --write needs a clean tree (the stored numbers name the commit that made them); "
              f"the git revision is {rev}: commit first", file=sys.stderr)
        return 2
    try:
        numbers = summary_numbers(simulate_runs(args.results))
    except ReproError as exc:
        print(f"regression: error: {exc}", file=sys.stderr)
        return 2
    text = json.dumps({"provenance": provenance(rev), "runs": numbers}, indent=2, sort_keys=True) + "\n"
    if args.write:
        atomic_write_text(EXPECTED, text)
        print(f"wrote {EXPECTED.relative_to(ROOT)}")
    else:
        print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
