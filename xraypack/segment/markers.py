"""Rod cores as watershed markers, and estimates of the rod radius and length.

Inside a rod of radius ``a`` the distance to the background is ``a - r`` at
distance ``r`` from the axis, whatever touches the rod: the background reaches
into the wedge around every contact line or point, so the *core*
``distance > c a`` of a rod (a thin rod of radius ``(1 - c) a`` and length
``L - 2 c a``, for flat and round ends alike) stays separate from the cores of
its neighbours. Only where blur fills the wedge does the distance at the
contact rise to about ``a / 2``; ``c = 0.6`` keeps such necks out (the
pipeline takes the distance map of the binary at 3/4 contrast, where the
wedges are emptier still), and :mod:`.repair` splits the cores that still join.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from ..errors import InputError

__all__ = ["CORE_LEVEL", "FACES", "core_markers", "estimate_radius", "estimate_length", "core_length_spread",
           "relative_spread"]

#: Core threshold as a fraction of the rod radius.
CORE_LEVEL = 0.6
#: Fewest single cores the spread of the core lengths is measured on.
MIN_SPREAD_CORES = 20
#: Face connectivity (6 neighbours) of cores and their pieces.
FACES = ndimage.generate_binary_structure(3, 1)


def core_markers(distance: np.ndarray, radius: float, *,
                 level: float = CORE_LEVEL) -> tuple[np.ndarray, int]:
    """Label the cores ``distance > level * radius`` (face connectivity).

    Parameters
    ----------
    distance : (nz, ny, nx) float ndarray
        Distance to the background, in mm.
    radius : float
        Rod radius, in mm.
    level : float
        Core threshold as a fraction of `radius`.

    Returns
    -------
    labels : (nz, ny, nx) int32 ndarray
        Core labels 1..n, 0 elsewhere.
    n : int
        Number of cores.
    """
    labels = np.zeros(distance.shape, dtype=np.int32)
    n = ndimage.label(distance > level * radius, structure=FACES, output=labels)
    return labels, int(n)


def estimate_radius(distance: np.ndarray, *, crop: int = 160) -> float:
    """Rod radius (mm) from the distance map: the most common value on its ridges.

    Ridge voxels are local maxima of the distance in their 3 x 3 x 3
    neighbourhood; along each rod's axis their value is the radius. Measured on
    a central crop of at most ``crop`` voxels a side (the whole map when the
    crop holds no material).

    Parameters
    ----------
    distance : (nz, ny, nx) float array_like
        Distance to the background, in mm.
    crop : int
        Side of the central crop, in voxels.

    Returns
    -------
    float
        Centre of the fullest of 64 histogram bins of the ridge values at or
        above half their 99.5th percentile, in mm.

    Raises
    ------
    InputError
        When `distance` holds no material (no positive value).
    """
    sl = tuple(slice(max(0, (s - crop) // 2), max(0, (s - crop) // 2) + min(s, crop)) for s in distance.shape)
    d = np.asarray(distance[sl], dtype=np.float32)
    if not (d > 0).any():
        d = np.asarray(distance, dtype=np.float32)
    ridge = (d > 0) & (d >= ndimage.maximum_filter(d, size=3))
    vals = d[ridge]
    if vals.size == 0:
        raise InputError("volume: no rod material found to estimate the rod diameter from")
    hi = float(np.percentile(vals, 99.5))
    # The median ridge value over the upper half of the ridge values is robust to
    # end caps (low values) and necks (few high values).
    upper = vals[vals >= 0.5 * hi]
    hist, edges = np.histogram(upper, bins=64)
    k = int(np.argmax(hist))
    return float(0.5 * (edges[k] + edges[k + 1]))


def estimate_length(core_length: np.ndarray, core_width: np.ndarray, radius: float,
                    level: float = CORE_LEVEL, voxel: float = 0.0, quantile: float = 50.0) -> float:
    """Rod length (mm) from core extents: a quantile over cores as thin as a single rod's.

    A single rod's core has length ``L - 2 c a`` and mean squared radius
    ``((1 - c) a)^2 / 2``; cores much wider are joined rods and are left out.
    With pieces of split cores, some are parts of rods (a rod broken where
    noise dims its axis): a high `quantile` then finds the whole rods.

    Parameters
    ----------
    core_length, core_width : (n,) float ndarray
        Length and width of each core, in mm (cores with width at most
        ``1.5 rc`` and length over ``2 rc``, ``rc = (1 - level) radius + voxel``,
        count as single rods; all cores of positive length when there are none).
    radius : float
        Rod radius, in mm.
    level : float
        Core threshold as a fraction of `radius`.
    voxel : float
        Allowance added to the core radius, in mm.
    quantile : float
        Percentile (0 to 100) of the single cores' lengths.

    Returns
    -------
    float
        The `quantile` of the single cores' lengths plus ``2 level radius``, in mm.

    Raises
    ------
    InputError
        When no core has a positive length.
    """
    single = _single_cores(core_length, core_width, radius, level, voxel)
    if not single.any():
        single = core_length > 0
    if not single.any():
        raise InputError("volume: no rod cores found to estimate the rod length from")
    return float(np.percentile(core_length[single], quantile) + 2 * level * radius)


def _single_cores(core_length, core_width, radius, level, voxel) -> np.ndarray:
    """Cores as thin as a single rod's and longer than two core radii (:func:`estimate_length`)."""
    rc = (1 - level) * radius + voxel
    return (core_width <= 1.5 * rc) & (core_length > 2 * rc)


def core_length_spread(core_length: np.ndarray, core_width: np.ndarray, radius: float,
                       level: float = CORE_LEVEL, voxel: float = 0.0) -> float:
    """Relative spread of the single rods' core lengths: 1.4826 times their median absolute deviation over the median.

    Parameters
    ----------
    core_length, core_width, radius, level, voxel
        As :func:`estimate_length`.

    Returns
    -------
    float
        0 with fewer than :data:`MIN_SPREAD_CORES` single cores.
    """
    s = relative_spread(core_length[_single_cores(core_length, core_width, radius, level, voxel)])
    return s if math.isfinite(s) else 0.0


def relative_spread(values: np.ndarray, *, least: int = MIN_SPREAD_CORES) -> float:
    """Robust relative standard deviation of the finite positive `values`: 1.4826 times their median absolute
    deviation over their median.

    Parameters
    ----------
    values : (n,) ndarray
    least : int
        Fewest values the spread is measured on.

    Returns
    -------
    float
        NaN with fewer than `least` values.
    """
    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x) & (x > 0)]
    if x.size < least:
        return math.nan
    m = float(np.median(x))
    return 1.4826 * float(np.median(np.abs(x - m))) / m
