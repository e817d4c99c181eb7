"""The *single* DAQP path with DAQP's C routine called from compiled code against the ``daqp.solve`` wrapper.

``python -m repro.benchmarks.daqp_call [--rounds R]`` runs the yardstick probe and the *single* closed loop
both ways, interleaved over R rounds (:func:`repro.benchmarks.rounds.probe_rounds`), and prints, as JSON,
each path's median per-round ratio to the probe with its spread, the median per-round ratio of the two
paths, and whether the two closed loops agree (cost, clearance, slack: they must be identical).
Benchmark instrumentation only: measured, never asserted. The yardstick probe is optional and found as by
:func:`repro.benchmarks.nmpc.run_probe` (``$REPRO_PROBE``, see docs/benchmarks.md); without it the ratios are
reported as not measured.
"""

from __future__ import annotations

import argparse
import json
import sys
from unittest import mock

import numpy as np

from repro.benchmarks import nmpc, rounds
from repro.solvers import daqp_native

__all__ = ["compare"]

#: the closed-loop numbers both paths must give identically
SAME = ("cost", "max_slack", "min_clearance_m", "min_dij", "max_speed", "failed_solves")


def _single(native: bool):
    def run():
        with mock.patch.object(daqp_native, "AVAILABLE", native and daqp_native.AVAILABLE):
            return nmpc.run_single(solver=nmpc.with_backend(None, "daqp"))
    return run


def compare(n_rounds: int = 9) -> dict:
    """The interleaved rounds ``probe, wrapper, native`` and their summary (see the module docstring)."""
    nmpc.warm_kernels()
    out = rounds.probe_rounds({"wrapper": _single(False), "native": _single(True)}, nmpc.run_probe, n_rounds)
    paths = out["paths"]
    summary = {"native_available": daqp_native.AVAILABLE, "reason": daqp_native.REASON, "rounds": n_rounds,
               "probe_median_ms": out["probe"].get("median_ms"), "probe_drift": out["probe"].get("drift"),
               "noisy": out["probe"].get("noisy"),
               "identical": all(paths["wrapper"][k] == paths["native"][k] for k in SAME)}
    for k, v in paths.items():
        summary[k] = {"median_ms": v["median_ms"], "p95_over_median": v["p95_over_median"],
                      "ratio_to_probe": v.get("ratio_to_probe"), "ratio_spread": v.get("ratio_spread")}
    if "round_ratio" in paths["native"]:
        per = np.array(paths["native"]["round_ratio"]) / np.array(paths["wrapper"]["round_ratio"])
        summary["native_over_wrapper"] = {"median": float(np.median(per)), "spread": [float(per.min()),
                                                                                     float(per.max())]}
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m repro.benchmarks.daqp_call", description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=9, help="interleaved rounds (default 9)")
    args = parser.parse_args(argv)
    json.dump(compare(args.rounds), sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
