"""Profiles of a rod table: phi(z), phi(r), S(z), S(r), and against wall distance.

Definitions are those of ``docs/rod-table.md`` (profiles). Bins start at 0 (``z``
from the floor, ``r`` from the axis, ``d`` from a wall) and have width `bin`,
the last one cut at the end of the range. ``phi`` is the rod material inside
each bin's region (exact rod shapes, :class:`~xraypack.analyse.geometry.RodSlicer`)
over the region's volume. ``S = <(3 cos^2 theta - 1)/2>`` is over rods whose
centre lies in the bin; an empty bin has ``n = 0`` and ``S = nan``.

Uncertainties (``Profile.err``, one standard error, 1 sigma): for S the bin
statistics, the standard error of a mean over the bin's rods (sample standard
deviation, ``ddof = 1``, over ``sqrt(n)``; ``nan`` for ``n < 2``), exact for
rods drawn independently and 0 when they all have one orientation. The phi
profiles get theirs from the bootstrap over rods of
:mod:`xraypack.analyse.uncertainty` (:func:`~xraypack.analyse.analyse`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..rodtable import RodTable
from .geometry import RodSlicer

__all__ = [
    "Profile", "bin_edges", "nematic", "phi_z", "phi_r", "S_z", "S_r", "S_wall", "phi_wall",
    "default_bin", "default_r_max", "default_z_range", "wall_distances", "LAYERS", "standard_error",
]

#: Wall distances: to the side wall (R - r), the floor (z), the top (H - z), the nearest.
LAYERS = ("side", "bottom", "top")


@dataclass(frozen=True)
class Profile:
    """One profile on bins of a coordinate.

    Attributes
    ----------
    name : str
        What it is (``'phi_z'``, ``'S_r'``, ``'phi_side'``...).
    coord : str
        The binned coordinate (``'z'``, ``'r'`` or ``'d'``, distance to a wall).
    edges : (K+1,) ndarray
        Bin edges, in the table's units.
    value : (K,) ndarray
        The profile (phi, S or phi/phi_inf).
    n : (K,) ndarray of int, optional
        Rods whose centre is in each bin (S profiles).
    volume : (K,) ndarray, optional
        Volume of each bin's region (phi profiles).
    err : (K,) ndarray, optional
        One standard error (1 sigma) of each bin's value: the bin statistics
        for S, the bootstrap over rods for phi and phi/phi_inf (``None``
        when not computed).
    """

    name: str
    coord: str
    edges: np.ndarray
    value: np.ndarray
    n: np.ndarray | None = None
    volume: np.ndarray | None = None
    err: np.ndarray | None = None

    @property
    def centers(self) -> np.ndarray:
        """Bin centres."""
        return 0.5 * (self.edges[1:] + self.edges[:-1])


def default_bin(table: RodTable) -> float:
    """L/10, L the median rod length.

    Parameters
    ----------
    table : RodTable
        The rods.

    Returns
    -------
    float
        Bin width, table units.
    """
    return table.median_length / 10.0


def default_r_max(table: RodTable) -> float:
    """``R - 0.3 L``: the radial limit of the phi(z) region.

    Parameters
    ----------
    table : RodTable
        The rods (``R`` its container radius, ``L`` the median rod length).

    Returns
    -------
    float
        Table units.
    """
    return table.container_radius - 0.3 * table.median_length


def default_z_range(table: RodTable) -> tuple[float, float]:
    """``(L/2, H - L/2)``: the height limits of the phi(r) region.

    Parameters
    ----------
    table : RodTable
        The rods (``H`` its container height, ``L`` the median rod length).

    Returns
    -------
    (float, float)
        Above the floor, table units.
    """
    L = table.median_length
    return 0.5 * L, table.container_height - 0.5 * L


def bin_edges(extent: float, width: float) -> np.ndarray:
    """Edges ``0, w, 2w, ...`` with the last bin cut at `extent`.

    Parameters
    ----------
    extent : float
        End of the range (any unit: the edges are in it).
    width : float
        Bin width, in the unit of `extent`.

    Returns
    -------
    (K+1,) float64 ndarray
        ``K = ceil(extent / width)`` bins, in the unit of `extent`.

    Raises
    ------
    InputError
        When `width` or `extent` is not a positive finite number, or they give
        more than 100 000 bins.
    """
    if not (math.isfinite(width) and width > 0):
        raise InputError(f"bin width must be a positive number, got {width!r}")
    if not (math.isfinite(extent) and extent > 0):
        raise InputError(f"profile range must be positive, got {extent!r}")
    k = max(1, math.ceil(extent / width - 1e-9))
    if k > 100_000:
        raise InputError(f"bin width {width!r} gives {k} bins over {extent!r}; choose a wider bin")
    return np.append(width * np.arange(k), extent)


def nematic(cos_theta: float | np.ndarray) -> np.ndarray:
    """``(3 cos^2 theta - 1) / 2`` for each rod.

    Parameters
    ----------
    cos_theta : float or (n,) array_like
        Cosine of each rod's angle to the director.

    Returns
    -------
    (n,) float64 ndarray
        -1/2 to 1.
    """
    c = np.asarray(cos_theta, dtype=np.float64)
    return 1.5 * c * c - 0.5


def standard_error(values: np.ndarray) -> float:
    """Standard error of the mean of `values`: ``std(ddof=1) / sqrt(n)``, ``nan`` for ``n < 2``.

    One sigma for independent draws; exactly 0 when all values are equal.

    Parameters
    ----------
    values : (n,) array_like
        The draws.

    Returns
    -------
    float
        In the units of `values`.
    """
    v = np.asarray(values, dtype=np.float64)
    if v.size < 2:
        return math.nan
    return float(np.std(v, ddof=1) / math.sqrt(v.size))


def _binned_mean(x, values, edges):
    """Mean of `values` over the points with ``edges[k] <= x < edges[k+1]`` (last bin closed).

    Returns the means, the counts and the standard errors of the means
    (:func:`standard_error` of each bin's values).
    """
    k = np.searchsorted(edges, x, side="right") - 1
    k[x == edges[-1]] = len(edges) - 2
    ok = (k >= 0) & (k < len(edges) - 1)
    n = np.bincount(k[ok], minlength=len(edges) - 1)
    tot = np.bincount(k[ok], weights=values[ok], minlength=len(edges) - 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, tot / np.maximum(n, 1), np.nan)
        # Sum of squared deviations about each bin's own mean (two-pass: exact 0 for equal values).
        dev = values[ok] - mean[k[ok]]
        ss = np.bincount(k[ok], weights=dev * dev, minlength=len(edges) - 1)
        sem = np.where(n > 1, np.sqrt(ss / np.maximum(n - 1, 1) / np.maximum(n, 1)), np.nan)
    return mean, n, sem


def _slicer(table, slicer):
    return slicer if slicer is not None else RodSlicer(table)


def _ratio(v, vol) -> np.ndarray:
    """``v / vol``, nan where a region has no volume (a bin outside the analysed window)."""
    vol = np.asarray(vol, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(vol > 0, np.asarray(v, dtype=np.float64) / np.where(vol > 0, vol, 1.0), np.nan)


def _check_walls(table: RodTable, what: str):
    if table.is_periodic:
        raise InputError(f"{what}: a periodic box has no walls; only the global phi and S are defined")
    if table.n == 0:
        raise InputError(f"{what}: the rod table has no rods")


def phi_z(table: RodTable, *, bin: float | None = None, r_max: float | None = None,
          slicer: RodSlicer | None = None) -> Profile:
    """phi in slabs of height `bin` from the floor, over ``r < r_max``.

    Parameters
    ----------
    table : RodTable
        The rods, in a container.
    bin : float, optional
        Slab height, table units (default L/10).
    r_max : float, optional
        Radial limit of the region, table units (default ``R - 0.3 L``).
    slicer : RodSlicer, optional
        A slicer of `table` (reuse it, or set its accuracy).

    Returns
    -------
    Profile
        ``'phi_z'`` on ``z`` bins over the container height, with ``volume``
        (table units cubed); nan where a bin's region has no volume.

    Raises
    ------
    InputError
        For a periodic table, one with no rods, `r_max` outside ``(0, R]``, or a bad `bin`.
    """
    _check_walls(table, "phi(z)")
    bin = default_bin(table) if bin is None else float(bin)
    r_max = default_r_max(table) if r_max is None else float(r_max)
    if not 0 < r_max <= table.container_radius:
        raise InputError(f"r_max {r_max!r} must be in (0, R = {table.container_radius!r}]")
    e = bin_edges(table.container_height, bin)
    sl = _slicer(table, slicer)
    vol = sl.region_volume(np.full(len(e) - 1, r_max), e[:-1], e[1:])
    v = sl.total(np.full(len(e) - 1, r_max), e[:-1], e[1:])
    return Profile("phi_z", "z", e, _ratio(v, vol), volume=vol)


def phi_r(table: RodTable, *, bin: float | None = None, z_range: tuple[float, float] | None = None,
          slicer: RodSlicer | None = None) -> Profile:
    """phi in annuli of width `bin` from the axis, over ``z0 < z < z1``.

    Parameters
    ----------
    table : RodTable
        The rods, in a container.
    bin : float, optional
        Annulus width, table units (default L/10).
    z_range : (float, float), optional
        Height limits of the region, table units (default ``(L/2, H - L/2)``).
    slicer : RodSlicer, optional
        A slicer of `table` (reuse it, or set its accuracy).

    Returns
    -------
    Profile
        ``'phi_r'`` on ``r`` bins over the container radius, with ``volume``
        (table units cubed); nan where a bin's region has no volume.

    Raises
    ------
    InputError
        For a periodic table, one with no rods, `z_range` outside
        ``0 <= z0 < z1 <= H``, or a bad `bin`.
    """
    _check_walls(table, "phi(r)")
    bin = default_bin(table) if bin is None else float(bin)
    z0, z1 = default_z_range(table) if z_range is None else map(float, z_range)
    if not (0 <= z0 < z1 <= table.container_height):
        raise InputError(f"z_range ({z0!r}, {z1!r}) must satisfy 0 <= z0 < z1 <= H = {table.container_height!r}")
    e = bin_edges(table.container_radius, bin)
    sl = _slicer(table, slicer)
    cum = sl.total(e, np.full(len(e), z0), np.full(len(e), z1))
    vol = np.diff(sl.region_volume(e, np.full(len(e), z0), np.full(len(e), z1)))
    return Profile("phi_r", "r", e, _ratio(np.diff(cum), vol), volume=vol)


def _S_profile(name, coord, x, cos_t, edges):
    mean, n, sem = _binned_mean(x, nematic(cos_t), edges)
    return Profile(name, coord, edges, mean, n=n, err=sem)


def S_z(table: RodTable, *, bin: float | None = None) -> Profile:
    """Nematic order against the vertical, over rods whose centre is in each slab.

    ``err`` is the standard error of each slab's mean (bin statistics, see
    the module notes).

    Parameters
    ----------
    table : RodTable
        The rods, in a container.
    bin : float, optional
        Slab height, table units (default L/10).

    Returns
    -------
    Profile
        ``'S_z'`` on ``z`` bins over the container height, with ``n`` and ``err``.

    Raises
    ------
    InputError
        For a periodic table, one with no rods, or a bad `bin`.
    """
    _check_walls(table, "S(z)")
    bin = default_bin(table) if bin is None else float(bin)
    e = bin_edges(table.container_height, bin)
    return _S_profile("S_z", "z", table.centers[:, 2], table.axes[:, 2], e)


def S_r(table: RodTable, *, bin: float | None = None) -> Profile:
    """Nematic order against the vertical, over rods whose centre is in each annulus.

    ``err`` as for :func:`S_z`.

    Parameters
    ----------
    table : RodTable
        The rods, in a container.
    bin : float, optional
        Annulus width, table units (default L/10).

    Returns
    -------
    Profile
        ``'S_r'`` on ``r`` bins over the container radius, with ``n`` and ``err``.

    Raises
    ------
    InputError
        For a periodic table, one with no rods, or a bad `bin`.
    """
    _check_walls(table, "S(r)")
    bin = default_bin(table) if bin is None else float(bin)
    e = bin_edges(table.container_radius, bin)
    r = np.hypot(table.centers[:, 0], table.centers[:, 1])
    return _S_profile("S_r", "r", r, table.axes[:, 2], e)


def wall_distances(table: RodTable) -> dict[str, np.ndarray]:
    """Distance of each rod centre to the side wall, the floor and the top.

    Parameters
    ----------
    table : RodTable
        The rods, in a container.

    Returns
    -------
    dict of str to (n,) float64 ndarray
        ``'side'`` (``R - r``), ``'bottom'`` (``z``), ``'top'`` (``H - z``), table units;
        negative for a centre outside the container.
    """
    r = np.hypot(table.centers[:, 0], table.centers[:, 1])
    z = table.centers[:, 2]
    return {"side": table.container_radius - r, "bottom": z, "top": table.container_height - z}


def S_wall(table: RodTable, *, bin: float | None = None) -> Profile:
    """Nematic order relative to the nearest wall's normal, against the distance to it.

    For each rod the nearest wall (side, floor or top, from its centre) gives
    the normal ``n`` (radial at the centre, or vertical) and
    ``S = <(3 (u.n)^2 - 1)/2>`` per bin of distance: ``-1/2`` for rods lying
    along the wall, ``1`` for rods pointing at it.

    Parameters
    ----------
    table : RodTable
        The rods, in a container.
    bin : float, optional
        Bin width of the distance, table units (default L/10), over ``min(R, H/2)``.

    Returns
    -------
    Profile
        ``'S_wall'`` on ``d`` bins, with ``n`` and ``err``.

    Raises
    ------
    InputError
        For a periodic table, one with no rods, or a bad `bin`.
    """
    _check_walls(table, "S(wall)")
    bin = default_bin(table) if bin is None else float(bin)
    d = wall_distances(table)
    stack = np.stack([d[k] for k in LAYERS])
    which = np.argmin(stack, axis=0)
    dist = stack[which, np.arange(table.n)]
    cxy = table.centers[:, :2]
    r = np.hypot(cxy[:, 0], cxy[:, 1])
    radial = np.where(r[:, None] > 0, cxy / np.maximum(r, 1e-300)[:, None], [1.0, 0.0])
    cos_side = np.abs(np.einsum("ij,ij->i", table.axes[:, :2], radial))
    cos_n = np.where(which == 0, cos_side, np.abs(table.axes[:, 2]))
    e = bin_edges(min(table.container_radius, 0.5 * table.container_height), bin)
    return _S_profile("S_wall", "d", dist, cos_n, e)


def phi_wall(table: RodTable, layer: str, *, bin: float | None = None, r_max: float | None = None,
             z_range: tuple[float, float] | None = None, slicer: RodSlicer | None = None) -> Profile:
    """phi against the distance ``d`` to a wall.

    Parameters
    ----------
    table : RodTable
        The rods, in a container.
    layer : {'side', 'bottom', 'top', 'nearest'}
        ``side``: ``d = R - r`` over `z_range` (as phi(r)); ``bottom``: ``d = z``
        and ``top``: ``d = H - z``, over ``r < r_max`` (as phi(z));
        ``nearest``: ``d = min(R - r, z, H - z)``, the whole container.
    bin, r_max, z_range, slicer
        As for :func:`phi_z` and :func:`phi_r` (table units).

    Returns
    -------
    Profile
        ``'phi_<layer>'`` on ``d`` bins, with ``volume`` (table units cubed); nan where a
        bin's region has no volume.

    Raises
    ------
    InputError
        For a periodic table, one with no rods, an unknown `layer`, or a bad `bin`.
    """
    _check_walls(table, f"phi({layer})")
    bin = default_bin(table) if bin is None else float(bin)
    R, H = table.container_radius, table.container_height
    sl = _slicer(table, slicer)
    if layer in ("bottom", "top"):
        r_max = default_r_max(table) if r_max is None else float(r_max)
        e = bin_edges(H, bin)
        lo, hi = (e[:-1], e[1:]) if layer == "bottom" else (H - e[1:], H - e[:-1])
        vol = sl.region_volume(np.full(len(lo), r_max), lo, hi)
        v = sl.total(np.full(len(lo), r_max), lo, hi)
    elif layer == "side":
        z0, z1 = default_z_range(table) if z_range is None else map(float, z_range)
        e = bin_edges(R, bin)
        rho = R - e
        cum = sl.total(rho, np.full(len(e), z0), np.full(len(e), z1))
        cvol = sl.region_volume(rho, np.full(len(e), z0), np.full(len(e), z1))
        vol = cvol[:-1] - cvol[1:]
        v = cum[:-1] - cum[1:]
    elif layer == "nearest":
        e = bin_edges(min(R, 0.5 * H), bin)
        cum = sl.total(R - e, e, H - e)
        cvol = sl.region_volume(R - e, e, H - e)
        v, vol = cum[:-1] - cum[1:], cvol[:-1] - cvol[1:]
    else:
        raise InputError(f"layer must be one of side, bottom, top, nearest; got {layer!r}")
    return Profile(f"phi_{layer}", "d", e, _ratio(v, vol), volume=vol)
