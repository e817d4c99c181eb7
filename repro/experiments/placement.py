"""Seeded placement: start positions of the UAVs and fields of cylinders, each meeting a minimum spacing.

- :func:`line_positions` (a line along y with a minimum spacing) and :func:`box_positions` (random sequential
  addition in a box); both raise :class:`~repro.errors.ConfigError` when the request cannot be met;
- :func:`obstacle_field`, vertical cylinders of a given density with a guaranteed free gap between inflated
  cylinders (and to the corridor walls), none before the field starts; :func:`free_gaps` measures those gaps.

Every generator takes a :class:`numpy.random.Generator` (never the global RNG), so a seed fixes the result.
Numerical core: numpy and scipy; no files, no prints.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.distance import pdist

from repro.errors import ConfigError

__all__ = ["line_positions", "box_positions", "obstacle_field", "free_gaps", "check_count", "check_positive"]


def check_count(n, where: str) -> int:
    """``n`` as the number of UAVs (an integer >= 1), or a ConfigError naming ``where``."""
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ConfigError(f"{where}: expected the number of UAVs n >= 1 (an integer), got {n!r}")
    return int(n)


def check_positive(x, name: str, where: str, allow_zero: bool = False) -> float:
    """``x`` as a finite number > 0 (>= 0 with ``allow_zero``), or a ConfigError naming ``where`` and ``name``."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: {name} expected a number, got {x!r}") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ConfigError(f"{where}: {name} expected a finite number {'>=' if allow_zero else '>'} 0, got "
                          f"{x!r}")
    return v



# --------------------------------------------------------------------------------------------------
# Start positions


def line_positions(rng: np.random.Generator, n: int, min_spacing: float = 1.5, *, length: float | None = None,
                   x: float = 0.0, z: float = 1.5, y_center: float = 0.0, jitter: float = 0.0) -> np.ndarray:
    """n start positions on a line along y with consecutive gaps >= ``min_spacing``, uniformly at random.

    The y values are ``y_lo + u_(k) + k min_spacing`` with ``u_(k)`` sorted uniforms on
    ``[0, length - (n - 1) min_spacing]``: the uniform distribution over all admissible lines. UAV 1
    gets the largest y (as in the paper's start lines). ``jitter`` adds independent uniform offsets
    in ``[-jitter, jitter]`` to x and z, which never brings two UAVs closer than their y gap.

    Parameters
    ----------
    n : int
    min_spacing : float
        Minimum y gap [m].
    length : float, optional
        Length of the line [m]; default ``(n - 1) min_spacing`` (an evenly spaced line).
    x, z, y_center : float
        Where the line lies [m].
    jitter : float
        Half-width of the x and z jitter [m].

    Returns
    -------
    ndarray, shape (n, 3)
    """
    where = "line_positions"
    n = check_count(n, where)
    s = check_positive(min_spacing, "min_spacing", where)
    need = (n - 1) * s
    length = need if length is None else check_positive(length, "length", where, allow_zero=True)
    slack = length - need
    if slack < -1e-9 * max(1.0, need):
        raise ConfigError(f"{where}: {n} UAVs at a minimum spacing of {s:g} m need a line of at least "
                          f"{need:g} m, got length = {length:g} m; lengthen the line or lower min_spacing")
    jitter = check_positive(jitter, "jitter", where, allow_zero=True)
    u = np.sort(rng.uniform(0.0, max(slack, 0.0), n))
    y = (y_center - length / 2.0) + u + s * np.arange(n)
    p = np.column_stack([np.full(n, float(x)), y[::-1], np.full(n, float(z))])
    if jitter:
        p[:, [0, 2]] += rng.uniform(-jitter, jitter, (n, 2))
    return p


_PACKING_DENSITY = {1: 1.0, 2: math.pi / (2.0 * math.sqrt(3.0)), 3: math.pi / math.sqrt(18.0)}


def box_positions(rng: np.random.Generator, n: int, lo, hi, min_spacing: float, *,
                  max_attempts: int | None = None) -> np.ndarray:
    """n random positions in the box ``[lo, hi]`` (3,) with every pair at least ``min_spacing`` [m] apart.

    Random sequential addition: uniform candidates, each kept when it is far enough from those kept
    before. A flat box (``lo[k] == hi[k]``) places the points in a plane or on a line.

    Raises
    ------
    ConfigError
        If the box cannot hold n such points (a sphere-packing bound) or none was found after
        ``max_attempts`` candidates (default ``2000 n``).
    """
    where = "box_positions"
    n = check_count(n, where)
    s = check_positive(min_spacing, "min_spacing", where)
    lo, hi = np.asarray(lo, dtype=float).reshape(-1), np.asarray(hi, dtype=float).reshape(-1)
    if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ConfigError(f"{where}: lo and hi expected 3 finite numbers each, got {lo.tolist()} / "
                          f"{hi.tolist()}")
    if np.any(hi < lo):
        raise ConfigError(f"{where}: expected lo <= hi on every axis, got lo = {lo.tolist()}, hi = "
                          f"{hi.tolist()}")
    ext = hi - lo
    dims = int(np.sum(ext > 0))
    if dims == 0 and n > 1:
        raise ConfigError(f"{where}: a single point (lo == hi) cannot hold {n} UAVs {s:g} m apart")
    if dims:
        # balls of radius s/2 around the points lie in the box grown by s/2 and cannot overlap
        volume = float(np.prod(ext[ext > 0] + s))
        ball = math.pi ** (dims / 2) / math.gamma(dims / 2 + 1) * (s / 2) ** dims
        capacity = _PACKING_DENSITY[dims] * volume / ball
        if n > capacity:
            raise ConfigError(f"{where}: a box of extent {ext.tolist()} m holds at most {int(capacity)} "
                              f"points {s:g} m apart (sphere-packing bound), but {n} were asked; enlarge the "
                              f"box or lower min_spacing")
    max_attempts = 2000 * n if max_attempts is None else int(max_attempts)
    pts = np.empty((n, 3))
    m, tried = 0, 0
    while m < n and tried < max_attempts:
        for c in rng.uniform(lo, hi, (min(256, max_attempts - tried), 3)):
            tried += 1
            if m == 0 or np.min(np.sum((pts[:m] - c) ** 2, axis=1)) >= s * s:
                pts[m] = c
                m += 1
                if m == n:
                    break
    if m < n:
        raise ConfigError(f"{where}: placed only {m} of {n} UAVs {s:g} m apart in the box {lo.tolist()} .. "
                          f"{hi.tolist()} after {tried} random candidates; the box is too crowded for random "
                          "placement: enlarge it or lower min_spacing")
    return pts


# --------------------------------------------------------------------------------------------------
# Obstacle fields


def free_gaps(obstacles, inflation: float) -> np.ndarray:
    """Pairwise free gaps ``||c_a - c_b|| - (R_a + r) - (R_b + r)`` [m] of cylinders (m, 3) inflated by r."""
    obs = np.asarray(obstacles, dtype=float).reshape(-1, 3)
    if obs.shape[0] < 2:
        return np.zeros(0)
    centre = pdist(obs[:, :2])
    r = obs[:, 2] + inflation
    ra, rb = np.triu_indices(obs.shape[0], 1)
    return centre - r[ra] - r[rb]


def obstacle_field(rng: np.random.Generator, density: float, x_range, y_range, *,
                   radius_range=(0.35, 0.5), inflation: float = 0.30, gap: float = 1.5,
                   max_attempts: int = 20000) -> np.ndarray:
    """Random vertical cylinders (x, y, R_cyl) with guaranteed free gaps (docs/scenarios.md#obstacles design rules).

    ``round(density * area)`` cylinders with radii uniform in ``radius_range`` are placed by random
    sequential addition inside the field ``x_range`` x ``y_range``. Every cylinder, inflated by
    ``inflation`` (the UAV radius r_UAV, A7), lies inside the field's x range, so the corridor
    before ``x_range[0]`` is clear, and keeps a free gap of at least ``gap`` to every other
    inflated cylinder and to the walls ``y_range``, so a UAV can pass between any two of them.

    Parameters
    ----------
    density : float
        Cylinders per square metre of the field (the paper-like hexagon field has about 0.05).
    x_range, y_range : (2,)
        The field [m]; ``y_range`` is the corridor between its walls.
    radius_range : (2,)
        Physical radii R_cyl [m].
    inflation : float
        Radius added to each cylinder for the gap rule [m].
    gap : float
        Minimum free gap [m].

    Returns
    -------
    ndarray, shape (m, 3)
        Sorted by x.

    Raises
    ------
    ConfigError
        On bad ranges, or when the field cannot hold that many cylinders with those gaps.
    """
    where = "obstacle_field"
    density = check_positive(density, "density", where, allow_zero=True)
    gap = check_positive(gap, "gap", where, allow_zero=True)
    inflation = check_positive(inflation, "inflation", where, allow_zero=True)
    (x0, x1), (y0, y1), (r0, r1) = (tuple(float(v) for v in np.asarray(a, dtype=float).reshape(2))
                                    for a in (x_range, y_range, radius_range))
    if not (x0 < x1 and y0 < y1 and 0 < r0 <= r1):
        raise ConfigError(f"{where}: expected x_range, y_range increasing and 0 < radius_range[0] <= [1], "
                          f"got {[x0, x1]}, {[y0, y1]}, {[r0, r1]}")
    count = int(round(density * (x1 - x0) * (y1 - y0)))
    ro_max = r1 + inflation
    if count and (x1 - x0 < 2 * ro_max or y1 - y0 < 2 * (ro_max + gap)):
        raise ConfigError(f"{where}: the field {[x0, x1]} x {[y0, y1]} is too small for one inflated "
                          f"cylinder of radius {ro_max:g} m with a {gap:g} m gap to the walls")
    placed: list[tuple[float, float, float]] = []
    tried = 0
    while len(placed) < count and tried < max_attempts:
        tried += 1
        r = rng.uniform(r0, r1)
        ro = r + inflation
        c = np.array([rng.uniform(x0 + ro, x1 - ro), rng.uniform(y0 + ro + gap, y1 - ro - gap)])
        if all(math.hypot(c[0] - px, c[1] - py) - ro - (pr + inflation) >= gap for px, py, pr in placed):
            placed.append((float(c[0]), float(c[1]), float(r)))
    if len(placed) < count:
        raise ConfigError(f"{where}: placed only {len(placed)} of {count} cylinders (density {density:g} per "
                          f"m^2) with free gaps >= {gap:g} m after {tried} attempts; lower the density or "
                          f"the gap")
    out = np.array(sorted(placed), dtype=float).reshape(-1, 3)
    return out
