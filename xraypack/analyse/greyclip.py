"""Grey values clipped at the range of an integer dtype, made unbiased again.

A uint8 or uint16 scan stores ``clip(round(mu + noise), lo, hi)``: where the
air level sits a few noise widths above 0 (or the material a few below the
top of the range), the stored mean of a voxel is not its level plus its
share of material, and the mean over a region is biased (towards the rod
level in air, the other way near the top). This module measures the noise
of the two pure classes by censored (Tobit) regression and adds to every
voxel the expected clipping bias at its local mean, so that the corrected
voxels average to ``mu`` again.

For Gaussian noise of standard deviation ``s``, clipped below at ``lo``
(values under ``c_lo = lo + 1/2`` stored as ``lo``) and above at ``hi``
(``c_hi = hi - 1/2``), the stored mean is

``h(mu) = lo P(alpha) + hi (1 - P(beta)) + mu [P(beta) - P(alpha)] + s [p(alpha) - p(beta)]``

with ``alpha = (c_lo - mu)/s``, ``beta = (c_hi - mu)/s`` and ``P``, ``p`` the
standard normal distribution and density. The local mean ``mu`` of a voxel
is ``h^-1`` of the volume smoothed over about a voxel; the correction is
``mu - h(mu)``, with the air class's noise at the bottom of the range and the
rod class's at the top.
"""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage, optimize, special

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, DTypeLike

__all__ = ["clip_range", "clipped_fraction", "censored_fit", "declip"]

#: Clipped fraction of a class's voxels below which nothing is corrected.
MIN_CLIPPED = 1e-4


def clip_range(dtype: DTypeLike) -> tuple[float, float] | None:
    """``(lo, hi)`` of an integer dtype, or ``None`` for floats (never clipped).

    Parameters
    ----------
    dtype : dtype_like
        The dtype of the stored grey values.

    Returns
    -------
    range : (float, float) or None
        Smallest and largest value of an integer dtype; None for any other dtype.
    """
    dt = np.dtype(dtype)
    if not np.issubdtype(dt, np.integer):
        return None
    info = np.iinfo(dt)
    return float(info.min), float(info.max)


def clipped_fraction(values: ArrayLike, rng: tuple[float, float] | None) -> tuple[float, float]:
    """Fractions of `values` at the bottom and the top of the range `rng`.

    Parameters
    ----------
    values : array_like
        Grey values (any shape).
    rng : (float, float) or None
        The dtype's range (:func:`clip_range`); None for unclipped data.

    Returns
    -------
    low, high : float
        Shares of `values` at or below ``rng[0]`` and at or above ``rng[1]``
        (both 0 for None or no values).
    """
    v = np.asarray(values)
    if rng is None or not v.size:
        return 0.0, 0.0
    return float(np.mean(v <= rng[0])), float(np.mean(v >= rng[1]))


def _ncdf(x):
    return special.ndtr(x)


def _logcdf(x):
    return special.log_ndtr(x)


def censored_fit(values: ArrayLike, X: ArrayLike, rng: tuple[float, float]) -> tuple[np.ndarray, float]:
    """Tobit regression ``values = X @ coef + N(0, s^2)``, censored at the range `rng`.

    Values at or below ``rng[0]`` (above ``rng[1]``) count as censored below
    ``rng[0] + 1/2`` (above ``rng[1] - 1/2``).

    Parameters
    ----------
    values : (K,) array_like
        Stored grey values.
    X : (K, P) array_like
        Design matrix of the uncensored level.
    rng : (float, float)
        The dtype's range (:func:`clip_range`).

    Returns
    -------
    coef : (P,) ndarray of float64
        The uncensored level's coefficients (maximum likelihood).
    s : float
        The noise standard deviation (grey units).
    """
    y = np.asarray(values, dtype=np.float64)
    X = np.asarray(X, dtype=np.float64)
    lo, hi = rng
    c_lo, c_hi = lo + 0.5, hi - 0.5
    at_lo, at_hi = y <= lo, y >= hi
    mid = ~(at_lo | at_hi)
    coef0, *_ = np.linalg.lstsq(X, y, rcond=None)
    s0 = max(float(np.std(y - X @ coef0)), 1e-6)

    def nll(p):
        coef, ls = p[:-1], p[-1]
        s = math.exp(ls)
        mu = X @ coef
        a = (c_lo - mu[at_lo]) / s
        b = (mu[at_hi] - c_hi) / s
        z = (y[mid] - mu[mid]) / s
        val = -np.sum(_logcdf(a)) - np.sum(_logcdf(b)) + np.sum(0.5 * z * z) + mid.sum() * ls
        la, lb = _mills(a), _mills(b)
        dmu = np.zeros_like(mu)
        dmu[at_lo], dmu[at_hi], dmu[mid] = la / s, -lb / s, -z / s
        dls = np.sum(la * a) + np.sum(lb * b) + np.sum(1.0 - z * z)
        return val, np.append(X.T @ dmu, dls)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = optimize.minimize(nll, np.append(coef0, math.log(s0)), jac=True, method="L-BFGS-B")
    return res.x[:-1], float(math.exp(res.x[-1]))


def _mills(x):
    """``p(x) / P(x)``, computed in logs (no overflow for very negative x)."""
    return np.exp(-0.5 * x * x - 0.5 * math.log(2 * math.pi) - _logcdf(x))


def _h(mu, s, c, bound, upper: bool):
    """Stored mean of ``mu + N(0, s^2)`` clipped at one end (`bound`, threshold `c`)."""
    a = (c - mu) / s
    if upper:  # values above c stored as bound
        return bound * (1 - _ncdf(a)) + mu * _ncdf(a) - s * np.exp(-0.5 * a * a) / math.sqrt(2 * math.pi)
    return bound * _ncdf(a) + mu * (1 - _ncdf(a)) + s * np.exp(-0.5 * a * a) / math.sqrt(2 * math.pi)


def declip(g: ArrayLike, rng: tuple[float, float], s_lo: float, s_hi: float, *,
           smoothing: float = 1.0) -> np.ndarray:
    """`g` (float32) plus the expected clipping bias at every voxel's local mean.

    Parameters
    ----------
    g : (nz, ny, nx) ndarray
        Stored grey values.
    rng : (lo, hi)
        The dtype's range.
    s_lo, s_hi : float
        Noise standard deviation at the bottom and the top of the range.
    smoothing : float
        Gaussian sigma (voxels) of the local mean.

    Returns
    -------
    (nz, ny, nx) ndarray of float32
        The corrected grey values (a new array); an end whose noise is not
        positive and finite is left uncorrected.
    """
    lo, hi = rng
    s = ndimage.gaussian_filter(np.asarray(g, dtype=np.float32), smoothing)
    # Noise left in the local means: one voxel's noise times the kernel's L2 norm (per axis).
    k1 = ndimage.gaussian_filter1d(np.eye(1, 41, 20)[0], smoothing)
    knorm = float(np.sqrt(np.sum(k1 * k1))) ** 3
    out = np.asarray(g, dtype=np.float32).copy()
    for bound, c, sd, upper in ((lo, lo + 0.5, s_lo, False), (hi, hi - 0.5, s_hi, True)):
        if not (sd > 0 and math.isfinite(sd)):
            continue
        # h is monotone: tabulate it where it differs from mu and invert by interpolation. The
        # correction q(s) = mu - h(mu) at s = h(mu) is taken less tau^2/2 q''(s), so that its mean
        # over the noise tau of the local means is q (to second order).
        mu = np.sort(c + sd * np.linspace(-4.0, 6.0, 401) * (-1 if upper else 1))
        hv = _h(mu, sd, c, bound, upper)
        frac = _ncdf((mu - c) / sd) if not upper else _ncdf((c - mu) / sd)
        tau2 = (sd * knorm) ** 2 * frac
        q = mu - hv
        q2 = np.gradient(np.gradient(q, hv), hv)
        qs = q - 0.5 * tau2 * q2
        near = (s < c + 6 * sd) if not upper else (s > c - 6 * sd)
        if not near.any():
            continue
        out[near] += np.interp(s[near], hv, qs).astype(np.float32)
    return out
