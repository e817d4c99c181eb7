"""Filters and resampling of logged samples with missing entries: derivatives, averages, interpolation.

Velocities come from a Savitzky-Golay derivative (``deriv=1``) of the *raw* log-rate positions,
before any resampling (:func:`savgol_derivative`). Window 0.25 s (25 samples at 100 Hz), order 2, by
default. Why: for white position noise sigma, the centre-point derivative of an order-2
(equivalently order-1) fit over N samples has standard deviation ``sigma sqrt(12 / (N (N^2 - 1))) rate``
per axis: 2.8 mm/s for sigma = 1 mm, N = 25, against ``sqrt(2) sigma rate`` = 141 mm/s for a finite
difference of raw samples. Its bias is about ``w^2 / 40 |jerk|`` for a window of w seconds (1.6 mm/s
per m/s^3). On the hardware-like run (docs/scenarios.md#hardware-like) with 1 mm noise, 0.25 s gave an
RMS velocity error of 4.9 mm/s (3-D) after the first second and at most 12 mm/s during the start-up
transient; 0.15 s doubles the noise, 0.35 s triples the start-up bias. C19's velocity tolerance is
0.02 m/s, four times that noise.

Resampling to the control grid is linear and keeps gaps (:func:`resample`); velocities are first
averaged over one control period (:func:`interval_average`). Every function here is pure
numpy/scipy; NaN marks a missing sample.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import savgol_filter

from repro.errors import ConfigError, ShapeError

__all__ = ["savgol_window_samples", "savgol_derivative", "interval_average", "resample", "bridge_gaps"]


def savgol_window_samples(window_s: float, rate_hz: float, order: int) -> int:
    """Odd number of samples of a Savitzky-Golay window of about ``window_s`` seconds.

    ``round(window_s * rate_hz)``, made odd by adding one; 25 for 0.25 s at 100 Hz.

    Raises
    ------
    ConfigError
        If that is not more than ``order + 1`` samples (the fit would interpolate the noise).
    """
    w = int(round(window_s * rate_hz))
    w += 1 - w % 2
    if w < order + 2:
        raise ConfigError(f"replay.savgol_window_s: {window_s:g} s at {rate_hz:g} Hz is {w} samples; "
                          f"expected at least savgol_order + 2 = {order + 2}")
    return w


def savgol_derivative(values, rate_hz: float, window_s: float, order: int, deriv: int = 1) -> np.ndarray:
    """Savitzky-Golay derivative along time of uniformly sampled data with missing samples.

    Parameters
    ----------
    values : array_like, shape (T, ...)
        Samples at ``rate_hz`` (e.g. positions (T, S, 3) [m]); NaN marks a missing sample. A time
        step is taken as missing for a column group when any entry of its last axis is NaN.
    rate_hz : float
        Sample rate [Hz].
    window_s : float
        Window length [s] (:func:`savgol_window_samples`).
    order : int
        Polynomial order.
    deriv : int
        1 for velocities, 2 for accelerations.

    Returns
    -------
    ndarray, shape (T, ...)
        Derivative [unit / s^deriv]; NaN at missing samples and in runs too short to fit.
    """
    a = np.asarray(values, dtype=float)
    if a.ndim < 2:
        raise ShapeError(f"savgol_derivative: expected values of shape (T, ..., d), got {a.shape}")
    w = savgol_window_samples(window_s, rate_hz, order)
    T = a.shape[0]
    flat = a.reshape(T, -1, a.shape[-1])  # (T, G, d): groups share one missing mask
    out = np.full_like(flat, np.nan)
    present = np.isfinite(flat).all(axis=-1)
    for g in range(flat.shape[1]):
        edges = np.diff(np.concatenate([[0], present[:, g].astype(np.int8), [0]]))
        for s0, s1 in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
            length = s1 - s0
            win = min(w, length - (1 - length % 2))  # the longest odd window the run holds
            if win < order + 2:
                continue
            out[s0:s1, g] = savgol_filter(flat[s0:s1, g], win, order, deriv=deriv, delta=1.0 / rate_hz,
                                          axis=0, mode="interp")
    return out.reshape(a.shape)


def interval_average(values, width: int) -> np.ndarray:
    """Centred moving average over ``width`` samples along axis 0, ignoring NaN (NaN only where all are).

    An odd ``width`` is a boxcar; an even one the trapezoid [1/2, 1, ..., 1, 1/2] / width. Either
    has zeros at multiples of rate / width, i.e. of 1/h when ``width = h * rate``: decimating the
    result to the control grid cannot alias noise near those frequencies to zero frequency.

    Parameters
    ----------
    values : array_like, shape (T, ...)
    width : int
        Samples per control period, >= 1 (1 returns a copy).
    """
    a = np.asarray(values, dtype=float)
    if width <= 1:
        return a.copy()
    kernel = np.ones(width) if width % 2 else np.concatenate([[0.5], np.ones(width - 1), [0.5]])
    half = kernel.size // 2
    ok = np.isfinite(a)
    filled = np.where(ok, a, 0.0)
    num = np.zeros_like(a)
    den = np.zeros_like(a)
    T = a.shape[0]
    for j, w in enumerate(kernel):
        shift = j - half  # output k averages inputs k + shift
        lo, hi = max(0, -shift), min(T, T - shift)
        num[lo:hi] += w * filled[lo + shift:hi + shift]
        den[lo:hi] += w * ok[lo + shift:hi + shift]
    out = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
    out[~ok] = np.nan  # a missing sample stays missing
    return out


def resample(t, values, t_grid) -> np.ndarray:
    """Linear interpolation along time that keeps gaps: NaN wherever a bracketing sample is NaN.

    Parameters
    ----------
    t : array_like, shape (T,)
        Increasing sample times [s].
    values : array_like, shape (T, ...)
    t_grid : array_like, shape (K,)
        Query times [s]; outside [t[0], t[-1]] the result is NaN.

    Returns
    -------
    ndarray, shape (K, ...)
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(values, dtype=float)
    tg = np.asarray(t_grid, dtype=float)
    if t.ndim != 1 or v.shape[:1] != t.shape or t.size < 2:
        raise ShapeError(f"resample: expected t (T,), T >= 2, and values (T, ...), got {t.shape} and "
                         f"{v.shape}")
    span = 1e-9 * max(1.0, abs(t[-1]))  # grid times computed as t0 + k h may miss t[-1] by rounding
    j = np.clip(np.searchsorted(t, tg, side="right") - 1, 0, t.size - 2)
    frac = (tg - t[j]) / (t[j + 1] - t[j])
    frac = np.where(np.abs(frac) < 1e-9, 0.0, np.where(np.abs(frac - 1) < 1e-9, 1.0, frac))
    shape = (-1,) + (1,) * (v.ndim - 1)
    f = frac.reshape(shape)
    lo, hi = v[j], v[j + 1]
    out = np.where(f == 0.0, lo, np.where(f == 1.0, hi, (1 - f) * lo + f * hi))
    outside = (tg < t[0] - span) | (tg > t[-1] + span)
    out[outside] = np.nan
    return out


def bridge_gaps(t, x) -> np.ndarray:
    """States with every interior gap of each UAV filled by linear interpolation in time.

    Only the reference models of the controller replay use these (they need u_f at every step);
    metrics and figures keep the gaps. Gaps at either end stay NaN.

    Parameters
    ----------
    t : array_like, shape (K+1,)
    x : array_like, shape (K+1, n, d)
    """
    out = np.array(x, dtype=float, copy=True)
    for i in range(out.shape[1]):
        ok = np.isfinite(out[:, i]).all(axis=-1)
        if ok.all() or ok.sum() < 2:
            continue
        idx = np.flatnonzero(ok)
        inner = ~ok & (np.arange(ok.size) > idx[0]) & (np.arange(ok.size) < idx[-1])
        for c in range(out.shape[2]):
            out[inner, i, c] = np.interp(t[inner], t[idx], out[idx, i, c])
    return out
