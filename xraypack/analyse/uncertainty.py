"""Uncertainties of the analyser's numbers: the bootstrap over rods, and bin statistics.

What an error means
-------------------
Every ``*_err`` the analyser reports is **one standard error (1 sigma)** of
the value beside it: the standard deviation its estimate would have over
repeated draws of the same number of rods from the same population. It is a
statistical error only: a bias of the segmentation (rods found too thin, a
misplaced floor) is not in it.

How it is computed
------------------
- **Bootstrap over rods** (phi(z), phi(r), phi_inf, phi/phi_inf against
  each wall, and the boundary-layer ``delta_L``, ``delta_phi/phi_inf``, ``C``,
  ``C_excess``): `n_boot` resamples (:data:`DEFAULT_N_BOOT` = 200), each of
  ``N`` rods drawn with replacement from the table's ``N``
  (``numpy.random.default_rng(seed)``, :data:`DEFAULT_SEED` = 0: one seed and
  table always give the same resamples). Each resample is analysed again
  from its rods (a rod drawn ``k`` times counts ``k`` times,
  :class:`~xraypack.analyse.geometry.WeightedSlicer`): its own ``phi_inf``,
  profiles, stretched-exponential fits, choice of ``delta_L`` and layer
  region. The error is the standard deviation (``ddof = 1``) of the resample
  values; resamples where a value is undefined (no material in the bulk)
  are left out, and with fewer than two left it is ``nan``. Held fixed: the
  bins and regions, the container and ``L`` (the table's median length).
  With 200 resamples an error is itself known to about 5 % (``1/sqrt(2 B)``).
- **Bin statistics** (S and every bin of S(z), S(r), S against the wall):
  S is a mean over rods, so its standard error is exact and cheaper: the
  sample standard deviation of the rods' ``(3 cos^2 theta - 1)/2`` over
  ``sqrt(n)`` (``nan`` for ``n < 2``; exactly 0 when all rods are parallel).
- **The global phi**, the sum of the rod volumes ``v_i`` over the
  container's ``V``: ``sqrt(N var(v)) / V``, the exact limit of the bootstrap
  (0 when every rod has one volume: the number of rods is fixed).

For phi in a region the bootstrap estimates a known quantity: with rod ``i``
putting ``c_i`` into the region's phi (its volume there over the region's),
``phi = sum c_i`` and the variance of ``phi`` over draws of ``N`` independent
rods is ``N var(c)`` (population variance over the table's rods); the tests
check the bootstrap against it.

What it does not include
------------------------
The rods of a packing are not independent: they do not overlap, and a jammed
packing fills space far more evenly than independent rods would, so the
material in a region fluctuates less from packing to packing than the phi
errors say; they are the errors of an estimate from this many rods, read as
if they were independent. On 11 jammed packings of 500 spherocylinders
(alpha 4, R = 1, H = 3) the scatter of phi_inf between packings was 0.0050
against a bootstrap error of 0.027, and a phi(z) bin's about a fifth of its
error; the S errors matched the scatter (``docs/rod-table.md``).
``phi_inf_err_slabs`` (the scatter over slabs of height L in the bulk,
0.0044 there) keeps the packing's correlations within a slab, where there
are three slabs or more; repeated packings measure the rest.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

from ..errors import InputError

__all__ = ["DEFAULT_N_BOOT", "DEFAULT_SEED", "resample_weights", "bootstrap", "standard_errors"]

#: Bootstrap resamples unless asked otherwise.
DEFAULT_N_BOOT = 200
#: Seed of the resamples unless asked otherwise.
DEFAULT_SEED = 0


def check_n_boot(n_boot: int | float) -> int:
    """`n_boot` as an int >= 0 (0: no bootstrap), or :class:`InputError`.

    Parameters
    ----------
    n_boot : int or float
        Requested number of bootstrap resamples (a whole number).

    Returns
    -------
    n_boot : int
        The number, 0 or at least 2.

    Raises
    ------
    InputError
        If `n_boot` is a bool, not whole, negative, or 1.
    """
    if isinstance(n_boot, bool) or not float(n_boot).is_integer() or n_boot < 0:
        raise InputError(f"bootstrap resamples must be a whole number >= 0 (0 for none), got {n_boot!r}")
    n_boot = int(n_boot)
    if n_boot == 1:
        raise InputError("bootstrap resamples: one resample gives no spread; use 0 (none) or 2 or more")
    return n_boot


def resample_weights(n: int, n_boot: int, seed: int = DEFAULT_SEED) -> Iterator[np.ndarray]:
    """The bootstrap resamples of `n` rods, as counts.

    Parameters
    ----------
    n : int
        Number of rods.
    n_boot : int
        Number of resamples.
    seed : int, optional
        Seed of the random draws (the same seed gives the same resamples).

    Yields
    ------
    (n,) ndarray of float64
        How many times each rod is drawn in ``n`` draws with replacement (they sum to ``n``).
    """
    rng = np.random.default_rng(seed)
    for _ in range(n_boot):
        yield np.bincount(rng.integers(0, n, n), minlength=n).astype(np.float64)


def bootstrap(statistic: Callable[[np.ndarray], dict | None], n: int, n_boot: int = DEFAULT_N_BOOT,
              seed: int = DEFAULT_SEED) -> dict[str, np.ndarray]:
    """Values of `statistic` over the bootstrap resamples of `n` rods.

    Parameters
    ----------
    statistic : callable
        ``statistic(weights)`` -> dict of name to a number or an array (the same
        shapes every time), or ``None`` when the resample has no value.
    n, n_boot, seed : int
        Rods, resamples and seed (:func:`resample_weights`).

    Returns
    -------
    dict of str to ndarray
        Each name's values stacked along a first axis of the resamples that had
        one (an empty dict if none had).
    """
    rows = [r for r in (statistic(w) for w in resample_weights(n, n_boot, seed)) if r is not None]
    if not rows:
        return {}
    return {k: np.array([np.asarray(r[k], dtype=np.float64) for r in rows]) for k in rows[0]}


def standard_errors(values: dict[str, np.ndarray]) -> dict[str, np.ndarray | float]:
    """The bootstrap standard error of each name: standard deviation over the resamples (``ddof = 1``).

    Non-finite resample values are left out; with fewer than two left the
    error is ``nan``.

    Parameters
    ----------
    values : dict of str to ndarray
        Each name's resample values stacked along the first axis (:func:`bootstrap`).

    Returns
    -------
    dict of str to float or ndarray
        Each name's standard error: a float for scalars, an array of the value's shape for arrays.
    """
    out = {}
    for k, v in values.items():
        ok = np.isfinite(v)
        cnt = ok.sum(axis=0)
        mean = np.where(cnt > 0, np.where(ok, v, 0.0).sum(axis=0) / np.maximum(cnt, 1), 0.0)
        ss = np.where(ok, (v - mean) ** 2, 0.0).sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            err = np.where(cnt > 1, np.sqrt(ss / np.maximum(cnt - 1, 1)), np.nan)
        out[k] = float(err) if np.ndim(err) == 0 else err
    return out

