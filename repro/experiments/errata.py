"""The paper's errata (docs/errata.md): the table of corrections and each one's one-line numeric demonstration.

A demonstration is a function ``(ctx: ClaimContext) -> str`` registered with :func:`erratum_demo`; the ones of
the reference model are here, those that need saved runs in :mod:`repro.experiments.claims_sim`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from repro.core import convergence, error_dynamics
from repro.core.metrics import formation_error
from repro.core.reference import formation_input, simulate_reference_model
from repro.experiments.claims import EXTENSION_MODULES, SETTLE_TIME_S, ClaimContext
from repro.experiments.claims_theory import pair_errors, reference_run
from repro.io.tables import fmt

__all__ = ["Erratum", "ErratumResult", "ERRATA", "erratum_demo", "evaluate_errata"]


@dataclass(frozen=True)
class Erratum:
    """One erratum of docs/errata.md."""

    id: str
    where: str
    severity: str
    correction: str


@dataclass(frozen=True)
class ErratumResult:
    """An erratum with its one-line numeric demonstration ("" when text only)."""

    id: str
    where: str
    severity: str
    correction: str
    demonstration: str = ""


ERRATA: tuple[Erratum, ...] = (
    Erratum("E5", "formation law (4)", "major (it produces the mirrored formation)",
            "+delta*_ij (or -a_ij (p_i - p_j - delta*_ij))"),
    Erratum("E15", "Kurzhanski ellipsoid (13)", "major (inflates the safety ellipsoid about 3x)",
            "(1+1/beta) on r^2 I and (1+beta) on Theta^2, tr of shape matrices, r = 0 => Theta~ = Theta"),
    Erratum("E6", "error decomposition (6)", "medium", "drop delta*_ij and v* from the e-terms"),
    Erratum("E7", "z~ definition", "medium",
            "z~ = z - delta - k h v* (otherwise an affine term h (1 (x) v*))"),
    Erratum("E3", "N_i definition", "medium", "N_i = {j : (xi_j, xi_i) in E} = {j : a_ij > 0}"),
    Erratum("E4", "self-loops vs L = D - A", "medium", "a_ii = 0"),
    Erratum("E16", "L_o dimensions (12)", "minor", "L_o = [I_2 0]"),
    Erratum("E17", "OCP sum to N (18)", "minor", "stage sum to N-1 plus a terminal state cost"),
    Erratum("E18", "Assumption 3.3", "minor", "sigma^l"),
    Erratum("E14", "'T_max is max acceleration'", "minor",
            "it is the thrust bound; r_hat bounds the error only for l <= M_r"),
    Erratum("E11", "Theorem 3.1 proof, lim Xi^m", "cosmetic", "lim Xi^m = 1_{2n} w^T (not 1_n); I_p = I_3"),
    Erratum("E8-E13", "theta typo, xi~, dimensions, z_v dot, psi_ref/psi_rate, psi reference, l_g wording",
            "cosmetic", "as in docs/model.md, docs/errata.md"),
)

_DEMOS: dict[str, Callable[[ClaimContext], str]] = {}


def erratum_demo(erratum_id: str):
    """Register a one-line numeric demonstration ``(ctx) -> str`` for an erratum."""

    def deco(fn):
        _DEMOS[erratum_id] = fn
        return fn

    return deco


def evaluate_errata(ctx: ClaimContext | None = None) -> list[ErratumResult]:
    """Every erratum of :data:`ERRATA`, with its demonstration where one is registered."""
    ctx = ClaimContext() if ctx is None else ctx
    for module in EXTENSION_MODULES:
        importlib.import_module(module)
    return [
        ErratumResult(e.id, e.where, e.severity, e.correction, _DEMOS[e.id](ctx) if e.id in _DEMOS else "")
        for e in ERRATA
    ]


@erratum_demo("E5")
def _e5(ctx: ClaimContext) -> str:
    c = ctx.case("hexagon")
    z, _ = reference_run(c, law="printed")
    a = c.graph.adjacency
    eps_f = float(formation_error(z[-1:], c.offsets, a)[0])
    expected = float(np.sum(a * 2.0 * np.linalg.norm(c.offsets[:, None] - c.offsets[None], axis=-1)))
    mirrored = pair_errors(z, c.offsets, -1)[-1]
    return (f"hexagon, printed law, {SETTLE_TIME_S:g} s: max||z_i-z_j+d*_ij|| = {fmt(mirrored)}, "
            f"max||z_i-z_j-d*_ij|| = {pair_errors(z, c.offsets)[-1]:.3f} m, eps_f = {eps_f:.3f} "
            f"(sum a_ij 2||d*_ij|| = {expected:.3f})")


@erratum_demo("E3")
def _e3(ctx: ClaimContext) -> str:
    g = ctx.case("hexagon").graph
    printed = sorted(d for s, d in g.edges if s == 1)
    correct = sorted(int(j) + 1 for j in g.neighbours(0))
    return (f"hexagon UAV 1: printed N_1 = {{j : (1, j) in E}} = {set(printed)} (its children); "
            f"it hears {set(correct)}")


@erratum_demo("E4")
def _e4(ctx: ClaimContext) -> str:
    c = ctx.case("hexagon")
    a = c.graph.adjacency.copy()
    a[0, 0] = 1.0
    lap = np.diag(a.sum(axis=1) - np.diag(a)) - a  # d_i = sum_{j != i} a_ij, L = D - A keeps a_ii
    a2, b2, _, _ = error_dynamics.paper_blocks(c.gamma, c.h)
    xi = np.kron(np.eye(a.shape[0]), a2) - np.kron(lap, b2)
    return (f"hexagon with a_11 = 1 kept in L = D - A: max|L 1| = {np.abs(lap.sum(axis=1)).max():g}, "
            f"max|Xi 1 - 1| = {np.abs(xi.sum(axis=1) - 1).max():.3g} (= h/gamma), so Xi is not stochastic")


@erratum_demo("E6")
def _e6(ctx: ClaimContext) -> str:
    c = ctx.case("hexagon")
    rng = ctx.rng(6)
    z, z_v, e, e_v = (rng.normal(size=c.p0.shape) for _ in range(4))
    a = c.graph.adjacency
    args = (c.offsets, a, c.gamma, c.v_star, "printed")
    # eq. (6) as printed = [law on (z, z_v)] + [the same expression on (e, e_v)]; eq. (4) is the law on (p, v)
    printed6 = formation_input(z, z_v, *args) + formation_input(e, e_v, *args)
    true4 = formation_input(z + e, z_v + e_v, *args)
    lap = c.graph.laplacian
    predicted = (lap @ c.offsets) * -1.0 + 2 * c.gamma * c.v_star  # -sum_j a_ij delta*_ij + 2 gamma v*
    resid = float(np.abs(printed6 - true4 - predicted).max())
    return (f"hexagon, random z, e: eq.(6) - eq.(4) = -sum_j a_ij d*_ij + 2 gamma v* to {fmt(resid)} "
            f"(size {np.abs(predicted).max():.3g} m/s^2)")


@erratum_demo("E7")
def _e7(ctx: ClaimContext) -> str:
    c = ctx.case("hexagon")
    steps = 100
    z, z_v = simulate_reference_model(c.graph, c.offsets, c.p0, np.zeros_like(c.p0), c.gamma, c.h, c.v_star,
                                      steps)
    xi3 = np.kron(error_dynamics.build_xi(c.graph, c.gamma, c.h), np.eye(3))
    k = np.arange(steps + 1)[:, None, None]

    def stacked(zt):
        y = zt + (z_v - c.v_star) / c.gamma
        return np.stack([zt, y], axis=2).reshape(steps + 1, -1)  # [z~^1, y~^1, ..., z~^n, y~^n]

    res = {}
    variants = (("paper z~ = z - delta", z - c.offsets),
                ("z~ = z - delta - k h v*", z - c.offsets - k * c.h * c.v_star))
    for label, zt in variants:
        s = stacked(zt)
        res[label] = float(np.abs(s[1:] - s[:-1] @ xi3.T).max())
    return "; ".join(f"{k_}: max|xi[k+1] - (Xi (x) I3) xi[k]| = {fmt(v)}" for k_, v in res.items()) + \
        f" (h |v*| = {c.h * np.linalg.norm(c.v_star):g})"


@erratum_demo("E11")
def _e11(ctx: ClaimContext) -> str:
    c = ctx.case("hexagon")
    w = convergence.xi_left_eigenvector(c.graph, c.gamma, c.h)
    support = sorted({int(i) // 2 + 1 for i in np.flatnonzero(np.abs(w) > 1e-12)})
    return (f"hexagon: ||Xi^4000 - 1_14 w^T||_inf = {fmt(convergence.xi_limit_error(c.graph, c.gamma, c.h))}; "
            f"w is supported on UAV(s) {support} (the root SCC); Xi^m is 14x14, so '1_n' cannot be its limit")
