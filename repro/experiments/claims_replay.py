"""Claim C19 (docs/claims.md): the hardware flight, checked on a replayed log.

Registers the evaluator of "C19" with :func:`repro.experiments.claims.claim`. It replays the shipped log
``data/simulated_hardware_tracker.csv`` (a *simulated* flight of the hardware-like scenario,
docs/scenarios.md#hardware-like: there is no public 7-Crazyflie Vicon log) with ``configs/replay/hardware.toml``
through the same reader, resampling and metrics as any real log (:mod:`repro.replays.pipeline`), and
applies C19's tolerances: eps_f(28 s)/|E| < 0.05 m, every eps_v^i(28 s) < 0.02 m/s, every UAV
inside the position box over the whole flight, and d_im > 0 (the pole is cleared).

Import this module where the claims are evaluated (add ``"repro.experiments.claims_replay"`` to
:data:`repro.experiments.claims.EXTENSION_MODULES`). It reads files (edge module); it writes nothing.
"""

from __future__ import annotations

from pathlib import Path

from repro.experiments.claims import ClaimContext, ClaimResult, claim

__all__ = ["HARDWARE_LOG", "REPLAY_CONFIG", "hardware_replay", "evaluate_c19"]

HARDWARE_LOG = Path("data") / "simulated_hardware_tracker.csv"
"""The shipped log, relative to the repository root (the parent of ``ctx.config_root``)."""
REPLAY_CONFIG = Path("replay") / "hardware.toml"
"""The replay config, relative to ``ctx.config_root``."""


# pragma: no mutate start  (a helper: the evidence, not the verdict; docs/mutation.md)
def _paths(ctx: ClaimContext) -> tuple[Path, Path]:
    config_root = Path(ctx.config_root)
    return config_root.resolve().parent / HARDWARE_LOG, config_root / REPLAY_CONFIG
# pragma: no mutate end


# pragma: no mutate start  (a helper: the evidence, not the verdict; docs/mutation.md)
def hardware_replay(ctx: ClaimContext):
    """The replay (no controller replay) of the shipped log, cached in ``ctx``."""
    from repro.replays.pipeline import replay

    key = ("replay", "hardware")
    if key not in ctx._cache:
        log, cfg = _paths(ctx)
        ctx._cache[key] = replay(log, cfg, controller=False)
    return ctx._cache[key]
# pragma: no mutate end


def evaluate_c19(ctx: ClaimContext) -> ClaimResult:
    """C19 on the replayed hardware-like log (module docstring)."""
    spec = ctx.spec("C19")
    paper = ("by 28 s the 7 UAVs fly the hexagon at v* inside the room and clear the pole "
             "(fig:formation_error_real, fig:formation_traj_real, fig:formation_scenario)")
    log, cfg = _paths(ctx)
    if not log.is_file():
        return ClaimResult(spec.id, spec.where, spec.statement, paper,
                           f"not evaluated: {log} is missing (make it with `repro export-vicon`, "
                           "see data/README.md)",
                           None, {"log": str(log)})
    r = hardware_replay(ctx)
    c = r.summary["c19"]
    if c["evaluated_at_s"] is None:  # a log that ends early cannot decide (None); a gap at the check time fails
        gives = c["note"] if c["holds"] is None else f"fails: {c['note']}"
        return ClaimResult(spec.id, spec.where, spec.statement, paper, gives, c["holds"], dict(c))
    tol = c["tolerances"]
    min_dim = c["min_dim_m"]
    gives = (f"replay of {log.name} (simulated, start {r.states.t_start:.2f} s into the log): at "
             f"{c['evaluated_at_s']:g} s eps_f/|E| = {c['eps_f_per_edge_m']:.4f} m "
             f"(< {tol['eps_f_per_edge_m']:g}), "
             f"max eps_v^i = {c['max_eps_v_mps']:.4f} m/s (< {tol['eps_v_mps']:g}); "
             f"outside the box by {c['box_excursion_m']:.3g} m; min d_im = "
             + ("none (no obstacle)" if min_dim is None else f"{min_dim:.4f} m (> 0)")
             + f"; min d_ij = {c['min_dij']:.3f}")
    details = {k: v for k, v in c.items() if k != "tolerances"}
    details.update(log=str(log), config=str(cfg), simulated=True, alignment=r.states.start_rule)
    return ClaimResult(spec.id, spec.where, spec.statement, paper, gives, bool(c["holds"]), details)


# Registered here, not by decorator: mutation testing (`make mutation`, docs/mutation.md) mutates undecorated
# functions only, and the registry must hold the functions it mutates.
for _claim_id, _evaluator in (("C19", evaluate_c19),):
    claim(_claim_id)(_evaluator)
