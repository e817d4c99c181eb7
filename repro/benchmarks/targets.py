"""The solver-comparison targets: our RTI against IPOPT, full SQP's cost, and the p95 / median ratio, each
*reported* as measured, goal, met and by how much (never asserted)."""

from __future__ import annotations

__all__ = ["TARGETS", "evaluate_targets"]

#: the issue's targets (ratios measured in the same run)
TARGETS = {
    "rti_speedup_vs_ipopt": 20.0,  # our batched RTI per-UAV step at least this many times faster than IPOPT
    "sqp_cost_rel": 0.005,  # full SQP's closed-loop cost within 0.5 % of IPOPT's
    "p95_over_median": 3.0,  # p95 <= 3 x median per-step time
}


def _rel(a: float, b: float) -> float:
    return float(a / b - 1.0)


def evaluate_targets(comparison: dict) -> list[dict]:
    """The issue's targets against the solver comparison: value, target, met, and by how much."""
    out = []
    s, hx = comparison["single"], comparison["hexagon"]
    ip_hex = hx.get("ipopt")
    ip_single = s.get("ipopt")
    if ip_hex or ip_single:
        ipopt_ms = (ip_hex or ip_single)["median_ms"]
        where = "hexagon" if ip_hex else "single"
        x = ipopt_ms / hx["rti_batched"]["median_ms"]
        goal = TARGETS["rti_speedup_vs_ipopt"]
        out.append({"id": "rti_speedup", "what": f"batched RTI per-UAV step vs IPOPT per UAV ({where})",
                    "value": x, "target": f">= {goal:.0f}x", "met": bool(x >= goal),
                    "by": f"{x:.1f}x measured, "
                          + (f"{goal / x:.1f}x short" if x < goal else f"{x / goal:.1f}x margin")})
        if ip_single:
            x1 = ip_single["median_ms"] / s["rti"]["median_ms"]
            out.append({"id": "rti_speedup_single", "what": "per-UAV RTI vs IPOPT on single (B = 1)",
                        "value": x1, "target": f">= {goal:.0f}x (same target, one UAV)",
                        "met": bool(x1 >= goal),
                        "by": f"{x1:.1f}x measured"})
            for case, rows, key in (("single", s, "rti"), ("hexagon", hx, "rti_batched")):
                if "ipopt" in rows:
                    d = _rel(rows[key]["cost"], rows["ipopt"]["cost"])
                    out.append({"id": f"rti_cost_{case}", "what": f"RTI closed-loop cost vs IPOPT ({case})",
                                "value": d, "target": "reported (one QP per step: the RTI is not converged by design)", "met": None,
                                "by": f"{100 * d:+.2f} %"})
            for case, rows in (("single", s), ("hexagon", hx)):
                if "ipopt" in rows:
                    d = _rel(rows["full_sqp"]["cost"], rows["ipopt"]["cost"])
                    out.append({"id": f"sqp_cost_{case}",
                                "what": f"full SQP closed-loop cost vs IPOPT ({case})", "value": d,
                                "target": f"within {100 * TARGETS['sqp_cost_rel']:.1f} %",
                                "met": bool(abs(d) <= TARGETS["sqp_cost_rel"]), "by": f"{100 * d:+.3f} %"})
                    r = rows["full_sqp"]["median_ms"] / rows["ipopt"]["median_ms"]
                    out.append({"id": f"sqp_speed_{case}", "what": f"full SQP median step vs IPOPT ({case})",
                                "value": r, "target": "faster than IPOPT (< 1)", "met": bool(r < 1.0),
                                "by": f"{r:.2f}x IPOPT's time" + ("" if r < 1 else f" ({r:.1f}x slower)")})
    for case, rows in (("single", s), ("hexagon", hx)):
        for key, r in rows.items():
            if key.startswith("ipopt"):
                continue
            ratio = r["p95_ms"] / r["median_ms"]
            out.append({"id": f"p95_{case}_{key}", "what": f"p95 / median, {case} {key}", "value": ratio,
                        "target": f"<= {TARGETS['p95_over_median']:.0f}",
                        "met": bool(ratio <= TARGETS["p95_over_median"]),
                        "by": f"{ratio:.1f}" + ("" if ratio <= TARGETS["p95_over_median"]
                                                 else f" ({ratio / TARGETS['p95_over_median']:.1f}x over)")})
    return out
