"""Grey values clipped at the range of an integer dtype, made unbiased again.

A uint8 or uint16 scan stores ``clip(round(mu + noise), lo, hi)``: where the
air level sits a few noise widths above 0 (or the material a few below the
top of the range), the stored mean of a voxel is not its level plus its
share of material, and the mean over a region is biased (towards the rod
level in air, the other way near the top).

An unclipped voxel's value is already unbiased; only the clipped ones are
replaced, each by the mean of its value's distribution beyond the clip. That
distribution is measured, not modelled voxel by voxel: the voxels are put in
:data:`GROUPS` groups of equal count by the mean of their neighbours (a
Gaussian of :data:`NEIGHBOUR_SMOOTHING` voxels without its centre, so that a
voxel's own noise does not choose its group), and in each group the stored
values are fitted by a normal censored at both ends (maximum likelihood, by
EM on the group's counts and sums). A clipped voxel is given its group's
conditional mean beyond the clip,

``E[x | x < c_lo] = m - v p(a) / P(a)``, ``E[x | x > c_hi] = m + v p(b) / (1 - P(b))``,

with ``m``, ``v`` the group's mean and width, ``a = (c_lo - m)/v``,
``b = (c_hi - m)/v``, ``c_lo = lo + 1/2``, ``c_hi = hi - 1/2`` and ``P``,
``p`` the standard normal distribution and density. At the fit's optimum a
group's corrected values average to ``m`` exactly. A group holds voxels of
nearly one grey level, noise and blur included (its mean width folds the
spread of the levels into ``v``), so no local mean is inverted and no
curvature of the clipping bias across an edge is lost.
"""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage, optimize, special

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, DTypeLike

__all__ = ["clip_range", "clipped_fraction", "censored_fit", "censored_moments", "declip", "GROUPS",
           "NEIGHBOUR_SMOOTHING"]

#: Clipped fraction of a class's voxels below which nothing is corrected.
MIN_CLIPPED = 1e-4
#: Groups of voxels, of equal count by their neighbours' mean, each fitted by its own censored normal.
GROUPS = 256
#: Gaussian sigma (voxels) of the neighbours' mean the voxels are grouped by.
NEIGHBOUR_SMOOTHING = 0.7
#: Voxels sampled for the groups' bounds.
SAMPLE = 1_000_000
#: Voxels per slab of the grouping passes (bounds the index arrays' memory).
SLAB_VOXELS = 4_000_000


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


def _tails(m, v, c_lo, c_hi):
    """Means and second moments of ``N(m, v^2)`` below `c_lo` and above `c_hi`."""
    a, b = (c_lo - m) / v, (c_hi - m) / v
    la = _mills(a)
    kb = _mills(-b)
    e_lo, e_hi = m - v * la, m + v * kb
    return (e_lo, v * v * (1.0 - a * la - la * la) + e_lo**2,
            e_hi, v * v * (1.0 + b * kb - kb * kb) + e_hi**2)


def censored_moments(n_lo: ArrayLike, n_hi: ArrayLike, n_mid: ArrayLike, s1: ArrayLike, s2: ArrayLike,
                     rng: tuple[float, float], *, tol: float = 1e-6,
                     max_iter: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """Mean and width of normals censored at `rng`, from each group's counts and sums (EM).

    Values at or below ``rng[0]`` (above ``rng[1]``) count as censored below
    ``rng[0] + 1/2`` (above ``rng[1] - 1/2``).

    Parameters
    ----------
    n_lo, n_hi : (G,) array_like
        Censored values of each group at the bottom and the top.
    n_mid : (G,) array_like
        Uncensored values of each group.
    s1, s2 : (G,) array_like
        Sums of the uncensored values and of their squares.
    rng : (float, float)
        The dtype's range (:func:`clip_range`).
    tol : float
        Change of the means and widths (grey units) at which the iteration stops.
    max_iter : int
        Iterations at most.

    Returns
    -------
    m, v : (G,) ndarray of float64
        Each group's maximum-likelihood mean and width; NaN for a group with
        fewer than two uncensored values.
    """
    n_lo, n_hi, n_mid, s1, s2 = (np.asarray(x, dtype=np.float64) for x in (n_lo, n_hi, n_mid, s1, s2))
    c_lo, c_hi = rng[0] + 0.5, rng[1] - 0.5
    ok = n_mid >= 2
    n = n_lo + n_hi + n_mid
    m = np.where(ok, s1 / np.maximum(n_mid, 1), np.nan)
    v = np.sqrt(np.maximum(s2 / np.maximum(n_mid, 1) - m * m, 1.0 / 12.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        for _ in range(max_iter):
            e_lo, q_lo, e_hi, q_hi = _tails(m, v, c_lo, c_hi)
            m_new = (s1 + n_lo * e_lo + n_hi * e_hi) / n
            v_new = np.sqrt(np.maximum((s2 + n_lo * q_lo + n_hi * q_hi) / n - m_new * m_new, 1.0 / 12.0))
            step = np.nanmax(np.abs(np.concatenate([m_new - m, v_new - v])), initial=0.0)
            m, v = m_new, v_new
            if step < tol:
                break
    return np.where(ok, m, np.nan), np.where(ok, v, np.nan)


def declip(g: ArrayLike, rng: tuple[float, float], *, smoothing: float | None = None,
           groups: int | None = None) -> np.ndarray:
    """`g` (float32) with every clipped voxel given its group's mean beyond the clip (see the module notes).

    Parameters
    ----------
    g : (nz, ny, nx) ndarray
        Stored grey values.
    rng : (lo, hi)
        The dtype's range.
    smoothing : float, optional
        Gaussian sigma (voxels) of the neighbours' mean (default :data:`NEIGHBOUR_SMOOTHING`).
    groups : int, optional
        Groups of voxels (default :data:`GROUPS`).

    Returns
    -------
    (nz, ny, nx) ndarray of float32
        The corrected grey values (a new array); a group with fewer than two
        unclipped voxels is left as stored.
    """
    smoothing = NEIGHBOUR_SMOOTHING if smoothing is None else float(smoothing)
    groups = GROUPS if groups is None else int(groups)
    lo, hi = rng
    out = np.asarray(g, dtype=np.float32).copy()
    # the neighbours' mean: the Gaussian mean less the voxel's own share
    k1 = ndimage.gaussian_filter1d(np.eye(1, 41, 20)[0], smoothing)
    w0 = np.float32(float(k1[20]) ** 3)
    nb = ndimage.gaussian_filter(out, smoothing)
    slab = max(1, SLAB_VOXELS // max(1, out[0].size))
    for k0 in range(0, out.shape[0], slab):
        part = nb[k0:k0 + slab]
        part -= w0 * out[k0:k0 + slab]
        part /= np.float32(1.0 - w0)
    flat = nb.reshape(-1)
    sample = flat[:: max(1, flat.size // SAMPLE)]
    edges = np.unique(np.quantile(sample, np.linspace(0.0, 1.0, groups + 1)[1:-1]))
    ng = edges.size + 1
    stats = np.zeros((5, ng))
    for k0 in range(0, out.shape[0], slab):
        y = out[k0:k0 + slab].reshape(-1)
        grp = np.searchsorted(edges, nb[k0:k0 + slab].reshape(-1))
        at_lo, at_hi = y <= lo, y >= hi
        mid = ~(at_lo | at_hi)
        ym = y[mid].astype(np.float64)
        stats += [np.bincount(grp[at_lo], minlength=ng), np.bincount(grp[at_hi], minlength=ng),
                  np.bincount(grp[mid], minlength=ng), np.bincount(grp[mid], weights=ym, minlength=ng),
                  np.bincount(grp[mid], weights=ym * ym, minlength=ng)]
    m, v = censored_moments(*stats, rng)
    e_lo, _, e_hi, _ = _tails(m, v, lo + 0.5, hi - 0.5)
    keep = ~np.isfinite(m)
    e_lo[keep], e_hi[keep] = lo, hi
    for k0 in range(0, out.shape[0], slab):
        y = out[k0:k0 + slab]
        grp = np.searchsorted(edges, nb[k0:k0 + slab])
        at_lo, at_hi = y <= lo, y >= hi
        y[at_lo] = e_lo[grp[at_lo]]
        y[at_hi] = e_hi[grp[at_hi]]
    return out
