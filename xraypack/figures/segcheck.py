"""The segmentation check figure: slices of the scan, label boundaries, rod axes.

Orthogonal slices of the CT volume (``xy`` at a few heights, ``xz`` and
``yz`` through the container axis) with the boundaries of the segmented labels
drawn on (:func:`skimage.segmentation.find_boundaries`) and the axis of every
rod of the found rod table that passes through the slice. A reader sees at a
glance whether each rod was found, split or merged.

Coordinates are mm in the container frame. Voxel ``(k, j, i)`` of a volume
has its centre at ``(z0 + (k + 0.5) dz, y0 + (j + 0.5) dy, x0 + (i + 0.5) dx)``,
where ``origin_mm = (z0, y0, x0)`` is the outer corner of voxel ``(0, 0, 0)``
and ``voxel_size = (dz, dy, dx)``. The segmentation stage reports this origin
with its result; a volume whose first voxel corner sits at the container
origin has ``origin_mm = (0, 0, 0)``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..outputs import atomic_file

if TYPE_CHECKING:
    from ..rodtable import RodTable

__all__ = ["segmentation_check_figure", "slice_segments", "SLICE_AXES"]

#: For each slice plane: the normal axis (index into (x, y, z)) and the two in-plane axes (horizontal, vertical).
SLICE_AXES = {"xy": (2, 0, 1), "xz": (1, 0, 2), "yz": (0, 1, 2)}
_ARRAY_AXIS = {0: 2, 1: 1, 2: 0}  # world axis (x, y, z) -> volume array axis (z, y, x)


def _interval(alpha, beta, gamma):
    """Where ``|alpha + beta s| <= gamma`` holds, as ``(lo, hi)`` arrays (``lo > hi``: nowhere)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (-gamma - alpha) / beta
        b = (gamma - alpha) / beta
    flat = beta == 0
    inside = np.abs(alpha) <= gamma
    lo = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(a, b))
    hi = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(a, b))
    return lo, hi


def slice_segments(table: RodTable, plane: str, value: float) -> tuple[np.ndarray, np.ndarray]:
    """The axis of every rod that a slice cuts, projected into the slice.

    A point ``p(s) = c + s u`` of a rod's axis is kept when its projection into
    the slice lies inside the rod: its distance ``delta`` from the plane is at
    most ``a sqrt(1 - u_n^2)`` (the slice still cuts the rod's body there) and
    the projected point is within the rod's length (``|s - delta u_n| <= L/2``),
    ``u_n`` being the axis component along the slice normal and ``a`` the rod
    radius. A rod along the normal thus shows as a point, a rod in the plane
    as its whole axis. Exact for cylinders; a capsule's caps are treated as
    flat ends.

    Parameters
    ----------
    table : RodTable
        The rods, in the container frame (mm).
    plane : {'xy', 'xz', 'yz'}
        The slice's plane.
    value : float
        Position of the slice along its normal (z for ``'xy'``), in mm.

    Returns
    -------
    segments : (M, 2, 2) ndarray
        Start and end of each kept axis part, as (horizontal, vertical)
        coordinates of the slice: ``x, y`` for ``'xy'``, ``x, z`` for
        ``'xz'``, ``y, z`` for ``'yz'``.
    rows : (M,) ndarray of int
        The table row of each segment.
    """
    if plane not in SLICE_AXES:
        raise InputError(f"plane: unknown slice {plane!r} (expected one of {', '.join(SLICE_AXES)})")
    normal, h_ax, v_ax = SLICE_AXES[plane]
    un = table.axes[:, normal]
    e = table.centers[:, normal] - float(value)  # delta(s) = e + s un
    half = 0.5 * table.lengths
    w = 0.5 * table.diameters * np.sqrt(np.clip(1.0 - un**2, 0.0, None))
    lo1, hi1 = _interval(e, un, w)  # |delta| <= w
    lo2, hi2 = _interval(-e * un, 1.0 - un**2, half)  # |s - delta un| <= L/2
    lo = np.maximum.reduce([lo1, lo2, -half])
    hi = np.minimum.reduce([hi1, hi2, half])
    keep = np.flatnonzero(hi >= lo)
    c, u = table.centers[keep], table.axes[keep]
    ends = [c + lo[keep, None] * u, c + hi[keep, None] * u]
    segs = np.stack([p[:, [h_ax, v_ax]] for p in ends], axis=1)
    return segs, keep


def _check_inputs(volume_data, labels, voxel_size, origin_mm):
    from ..volume import check_voxel_size

    if getattr(volume_data, "ndim", None) != 3:
        raise InputError(f"volume_data: expected a 3D array (z, y, x), got shape {np.shape(volume_data)}")
    if labels is not None:
        if np.shape(labels) != volume_data.shape:
            raise InputError(f"labels: shape {np.shape(labels)} differs from the volume's {volume_data.shape}")
        if np.asarray(labels[:1, :1, :1]).dtype.kind not in "iub":
            raise InputError(f"labels: expected integer labels, got dtype {np.asarray(labels[:1, :1, :1]).dtype}")
    spacing = np.array(check_voxel_size(voxel_size))
    origin = np.asarray(origin_mm, dtype=float).reshape(-1)
    if origin.shape != (3,) or not np.all(np.isfinite(origin)):
        raise InputError(f"origin_mm: expected three finite numbers (z0, y0, x0), got {origin_mm!r}")
    return spacing, origin


def _index(value: float, origin: float, spacing: float, n: int, name: str) -> int:
    """The voxel index whose centre is nearest `value` (mm); InputError outside the volume."""
    k = int(np.floor((value - origin) / spacing))
    if not 0 <= k < n:
        raise InputError(f"{name}: {value!r} mm is outside the volume ({origin:g} to {origin + n * spacing:g} mm)")
    return k


def _build_figure(volume_data, labels, table, spacing, origin, *, z_mm, y_mm, x_mm, title):
    from matplotlib.figure import Figure
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle
    from skimage.segmentation import find_boundaries

    nz, ny, nx = volume_data.shape
    (dz, dy, dx), (z0, y0, x0) = spacing, origin
    extent_mm = {0: (x0, x0 + nx * dx), 1: (y0, y0 + ny * dy), 2: (z0, z0 + nz * dz)}  # by world axis

    def mid(world_axis):
        lo, hi = extent_mm[world_axis]
        return 0.0 if lo < 0 < hi else 0.5 * (lo + hi)  # the container axis if in view

    if z_mm is None:
        z_mm = [z0 + f * nz * dz for f in (0.25, 0.5, 0.75)]
    z_mm = list(np.atleast_1d(np.asarray(z_mm, dtype=float)))
    y_mm = mid(1) if y_mm is None else float(y_mm)
    x_mm = mid(0) if x_mm is None else float(x_mm)
    planes = [("xy", z) for z in z_mm] + [("xz", y_mm), ("yz", x_mm)]

    # Grey scale from a sparse sample of the whole volume, the same for every panel.
    step = max(1, int(round((volume_data.size / 2e6) ** (1 / 3))))
    sample = np.asarray(volume_data[::step, ::step, ::step], dtype=np.float32)
    vmin, vmax = (float(v) for v in np.percentile(sample, [0.5, 99.5]))
    if vmax <= vmin:
        vmax = vmin + 1.0

    ncols = max(len(z_mm), 2)
    fig = Figure(figsize=(4.0 * ncols, 8.4), layout="constrained")
    grid = fig.add_gridspec(2, 2 * ncols)
    axes = [fig.add_subplot(grid[0, 2 * i:2 * i + 2]) for i in range(len(z_mm))]
    axes += [fig.add_subplot(grid[1, :ncols]), fig.add_subplot(grid[1, ncols:])]
    names = "xyz"
    for ax, (plane, value) in zip(axes, planes):
        normal, h_ax, v_ax = SLICE_AXES[plane]
        arr_axis = _ARRAY_AXIS[normal]
        sp, org, n = spacing[arr_axis], origin[arr_axis], volume_data.shape[arr_axis]
        k = _index(value, org, sp, n, f"{names[normal]}_mm")
        centre = org + (k + 0.5) * sp  # the slice shown is this voxel layer
        index = [slice(None)] * 3
        index[arr_axis] = k
        img = np.asarray(volume_data[tuple(index)], dtype=np.float32)
        lab = None if labels is None else np.asarray(labels[tuple(index)])
        extent = (*extent_mm[h_ax], *extent_mm[v_ax])
        ax.imshow(img, cmap="gray", vmin=vmin, vmax=vmax, origin="lower", extent=extent,
                  interpolation="nearest")
        if lab is not None:
            edge = find_boundaries(lab, mode="inner") & (lab > 0)
            overlay = np.zeros(edge.shape + (4,), dtype=np.float32)
            overlay[edge] = (1.0, 0.85, 0.0, 0.9)
            ax.imshow(overlay, origin="lower", extent=extent, interpolation="nearest")
        if table.n:
            segs, _ = slice_segments(table, plane, centre)
            ax.add_collection(LineCollection(segs, colors="#ff2a2a", linewidths=1.3))
            mids = segs.mean(axis=1)
            ax.plot(mids[:, 0], mids[:, 1], ".", color="#ff2a2a", ms=3)
        if plane == "xy":
            ax.add_patch(Circle((0, 0), table.container_radius, fill=False, ls="--", lw=0.8, color="#4fa3ff"))
        ax.set_xlim(extent[:2])
        ax.set_ylim(extent[2:])
        ax.set_aspect("equal")
        ax.set_xlabel(f"{names[h_ax]} ({table.units})")
        ax.set_ylabel(f"{names[v_ax]} ({table.units})")
        ax.set_title(f"{plane} at {names[normal]} = {centre:.2f} {table.units}", fontsize=10)
    fig.suptitle(title or f"segmentation check: {table.n} rods (yellow: label boundaries, red: rod axes)",
                 fontsize=11)
    return fig


def segmentation_check_figure(volume_data: np.ndarray, labels: np.ndarray | None, table: RodTable, *,
                              voxel_size: float | tuple[float, float, float],
                              origin_mm: tuple[float, float, float] = (0.0, 0.0, 0.0), path: str | os.PathLike,
                              z_mm: Sequence[float] | None = None, y_mm: float | None = None,
                              x_mm: float | None = None, title: str | None = None, dpi: int = 110) -> Path:
    """Write the segmentation check figure (PNG) for a scan, its labels and its rod table.

    Parameters
    ----------
    volume_data : (nz, ny, nx) array
        The CT volume (may be a memory map: only the slices shown are read).
    labels : (nz, ny, nx) array of int or None
        The segmentation's labels (0 background); None draws no boundaries.
    table : RodTable
        The rods found, in the container frame.
    voxel_size : float or (dz, dy, dx)
        In mm.
    origin_mm : (z0, y0, x0), optional
        The container-frame position of the outer corner of voxel (0, 0, 0):
        voxel ``(k, j, i)`` has its centre at ``(z0 + (k + 0.5) dz, ...)``.
    path : path-like
        PNG file to write (atomically).
    z_mm : sequence of float, optional
        Heights of the xy slices (default: a quarter, half and three quarters up the volume).
    y_mm, x_mm : float, optional
        Where the xz and yz slices cut (default: through the container axis,
        or the middle of the volume when the axis is outside it).
    title : str, optional
        Heading of the figure.
    dpi : int, optional
        Resolution of the PNG (dots per inch).

    Returns
    -------
    Path
        `path`.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    spacing, origin = _check_inputs(volume_data, labels, voxel_size, origin_mm)
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise InputError(f"figure {path}: expected a .png file name")
    fig = _build_figure(volume_data, labels, table, spacing, origin, z_mm=z_mm, y_mm=y_mm, x_mm=x_mm,
                        title=title)
    FigureCanvasAgg(fig)
    with atomic_file(path, what="figure") as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return path
