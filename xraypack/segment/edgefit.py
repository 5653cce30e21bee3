"""Sub-voxel positions of blurred steps: the container's wall and floor surfaces.

A surface seen through a Gaussian PSF of width ``sigma`` is a grey-value step
``g(s) = lo + (hi - lo) Phi((s - e) / sigma)`` along its normal ``s``. A wall
or floor of a few voxels is two such steps (its inner and outer faces); the
PSF width is the scan's (:func:`.material.fit_blur`), so only the edge
positions and the levels are free. The levels enter linearly and are solved
for at every trial position (variable projection), the positions by a
bounded Levenberg-Marquardt search.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy import special

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import ArrayLike

__all__ = ["EdgeFit", "fit_steps", "fit_steps_batch"]


class EdgeFit:
    """A fitted profile of steps.

    Attributes
    ----------
    edges : (n,) ndarray
        Step positions, in the profile's units, increasing.
    levels : (n + 1,) ndarray
        Grey level before, between and after the steps.
    residual : float
        RMS of the profile about the model over the contrast of the first step.

    Parameters
    ----------
    edges, levels, residual
        As the attributes (converted to float64).
    """

    def __init__(self, edges: ArrayLike, levels: ArrayLike, residual: float) -> None:
        self.edges = np.asarray(edges, dtype=np.float64)
        self.levels = np.asarray(levels, dtype=np.float64)
        self.residual = float(residual)

    @property
    def contrast(self) -> float:
        """Level change at the first step."""
        return float(self.levels[1] - self.levels[0])


def _design(x, edges, sigma, slope):
    """(P, m, k) columns per profile: a constant, one step per edge, a slope between the first two edges."""
    X = x if x.ndim == 2 else x[None, :]
    steps = special.ndtr((X[..., None] - edges[:, None, :]) / sigma)  # (P, m, n)
    cols = [np.ones(steps.shape[:2] + (1,)), steps]
    if slope:
        inside = steps[..., 0] - (steps[..., 1] if edges.shape[1] > 1 else 0.0)
        cols.append(((X - edges[:, :1]) * inside)[..., None])
    return np.concatenate(cols, axis=2)


def _solve(x, Y, W, edges, sigma, slope):
    """Levels (P, k) by weighted least squares at the step positions `edges`, and the weighted residuals."""
    A = _design(x, edges, sigma, slope) * W[..., None]
    b = Y * W
    AtA = np.einsum("pmi,pmj->pij", A, A) + 1e-12 * np.eye(A.shape[2])
    coef = np.linalg.solve(AtA, np.einsum("pmi,pm->pi", A, b)[..., None])[..., 0]
    return coef, np.einsum("pmi,pi->pm", A, coef) - b


def _descend(f, e, lo, hi, scale, iters: int = 40):
    """Bounded Levenberg-Marquardt on the step positions of every profile at once."""
    r = f(e)
    cost = np.einsum("pm,pm->p", r, r)
    n = e.shape[1]
    lam = np.full(e.shape[0], 1e-3)
    h = 1e-4 * scale
    for _ in range(iters):
        J = np.stack([(f(e + h * (np.arange(n) == i)) - r) / h for i in range(n)], axis=2)  # (P, m, n)
        JtJ = np.einsum("pmi,pmj->pij", J, J)
        g = np.einsum("pmi,pm->pi", J, r)
        diag = np.einsum("pii->pi", JtJ) + 1e-12
        M = JtJ + (lam[:, None] * diag)[:, :, None] * np.eye(n)
        step = -np.linalg.solve(M, g[..., None])[..., 0]
        e_new = np.clip(e + step, lo, hi)
        r_new = f(e_new)
        c_new = np.einsum("pm,pm->p", r_new, r_new)
        better = c_new <= cost
        moved = np.where(better, np.max(np.abs(e_new - e), axis=1), 0.0)
        e = np.where(better[:, None], e_new, e)
        r = np.where(better[:, None], r_new, r)
        cost = np.where(better, c_new, cost)
        lam = np.where(better, np.maximum(lam / 3.0, 1e-9), lam * 4.0)
        if np.all((better & (moved < 1e-5 * scale)) | (lam > 1e8)):
            break
    return e


def fit_steps_batch(x: ArrayLike, Y: ArrayLike, W: ArrayLike, guesses: ArrayLike, sigma: float, *,
                    slope: bool = False, reach: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`fit_steps` of many profiles on one grid `x` at once.

    Parameters
    ----------
    x : (m,) or (P, m) array_like
        Positions: one grid, or one per profile.
    Y, W : (P, m) array_like
        Profiles and weights (0 where a profile has no value).
    guesses : (P, n) array_like
        First positions of the n steps of each profile, increasing.
    sigma, slope, reach
        As :func:`fit_steps`.

    Returns
    -------
    edges : (P, n) ndarray
    levels : (P, n + 1) ndarray
    residual : (P,) ndarray
        RMS about the model over the first step's contrast (NaN without contrast).
    """
    x = np.nan_to_num(np.asarray(x, dtype=np.float64))
    Y = np.nan_to_num(np.asarray(Y, dtype=np.float64))
    W = np.asarray(W, dtype=np.float64)
    g = np.sort(np.atleast_2d(np.asarray(guesses, dtype=np.float64)), axis=1)
    reach = 3.0 * sigma if reach is None else float(reach)
    lo_b, hi_b = g - reach, g + reach
    if g.shape[1] > 1:  # the steps keep their order
        mid = 0.5 * (g[:, 1:] + g[:, :-1])
        hi_b[:, :-1] = np.minimum(hi_b[:, :-1], mid)
        lo_b[:, 1:] = np.maximum(lo_b[:, 1:], mid)
    seen = W > 0
    x_lo = np.where(seen, x, np.inf).min(axis=1, initial=np.inf)[:, None]
    x_hi = np.where(seen, x, -np.inf).max(axis=1, initial=-np.inf)[:, None]
    lo_b, hi_b = np.maximum(lo_b, x_lo), np.minimum(hi_b, x_hi)
    hi_b = np.maximum(hi_b, lo_b)
    e = _descend(lambda e: _solve(x, Y, W, e, sigma, slope)[1], np.clip(g, lo_b, hi_b), lo_b, hi_b, sigma)
    coef, res = _solve(x, Y, W, e, sigma, slope)
    levels = np.cumsum(coef[:, : 1 + g.shape[1]], axis=1)
    contrast = levels[:, 1] - levels[:, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(np.sum(res ** 2, axis=1) / np.maximum(np.sum(W ** 2, axis=1), 1e-300)) / np.abs(contrast)
    rms = np.where(np.isfinite(rms) & (contrast != 0), rms, np.nan)
    return e, levels, rms


def fit_steps(x: ArrayLike, y: ArrayLike, guesses: Sequence[float], sigma: float, *,
              weights: ArrayLike | None = None, slope: bool = False, reach: float | None = None) -> EdgeFit | None:
    """Least-squares steps through a profile.

    Parameters
    ----------
    x, y : (m,) array_like
        Positions and grey values (e.g. bin centres and bin means).
    guesses : sequence of float
        First positions of the steps, increasing.
    sigma : float
        PSF width, in the units of `x`.
    weights : (m,) array_like, optional
        Per-point weights (e.g. the square root of the bin counts).
    slope : bool
        Let the level between the first two steps (or after a single step)
        vary linearly (cupping across a wall).
    reach : float, optional
        How far each step may move from its guess (default ``3 sigma``).

    Returns
    -------
    EdgeFit or None
        None when there are too few points or a step has no contrast.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    w = np.ones_like(x) if weights is None else np.asarray(weights, dtype=np.float64)
    g = np.sort(np.asarray(guesses, dtype=np.float64))
    if x.size < 2 * g.size + (1 if slope else 0) + 4 or not sigma > 0:
        return None
    e, levels, rms = fit_steps_batch(x, y[None], w[None], g[None], sigma, slope=slope, reach=reach)
    if not np.isfinite(rms[0]):
        return None
    return EdgeFit(e[0], levels[0], rms[0])
