"""The container: its axis, inner radius and floor, found from the scan.

The acrylic wall and floor are as bright as the rods. Averaged over a slab of
slices, the binarised wall is a ring that is foreground in every slice, while
rods fill only a fraction of each pixel column. Per slab, the inner edge of
that ring (the innermost ring pixel in each of 180 angular sectors) is fitted
with a circle (algebraic least squares, outliers beyond 2 voxels dropped and
refitted); the RMS distance of the edge points from the circle is the
reported residual. The axis is the line through the slab centres; the floor
is where the foreground fraction inside the wall falls from 1 to half way to
its value in the packing.

Positions here are in mm, image order, with the volume's corner at 0: voxel
``k`` spans ``[k, k+1] * dz``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from ..errors import InputError

__all__ = ["Container", "find_container", "fit_circle"]


@dataclass
class Container:
    """Container geometry in the volume's own coordinates (mm, corner at 0).

    Attributes
    ----------
    center : (cy, cx)
        Axis position.
    radius : float
        Inner radius.
    floor : float
        z of the inner floor (0: the bottom of the volume).
    wall_found, floor_found : bool
        Whether the wall and floor were seen in the scan (else: options or defaults).
    residual : float
        RMS distance (mm) of the wall's inner edge points from the fitted circle.
    tilt : float
        Axis tilt from the vertical, degrees (from the slab centres).
    source : dict
        How each of center, radius, floor was obtained.
    """

    center: tuple
    radius: float
    floor: float
    wall_found: bool = False
    floor_found: bool = False
    residual: float = float("nan")
    tilt: float = 0.0
    source: dict = field(default_factory=dict)

    def disk(self, shape, spacing) -> np.ndarray:
        """(ny, nx) bool: pixel centres inside the inner radius."""
        _, dy, dx = spacing
        y = (np.arange(shape[1]) + 0.5) * dy - self.center[0]
        x = (np.arange(shape[2]) + 0.5) * dx - self.center[1]
        return (y[:, None] ** 2 + x[None, :] ** 2) < self.radius**2

    def mask(self, shape, spacing) -> np.ndarray:
        """(nz, ny, nx) bool: voxel centres inside the container (above the floor, inside the wall)."""
        z = (np.arange(shape[0]) + 0.5) * spacing[0]
        return (z > self.floor)[:, None, None] & self.disk(shape, spacing)[None]

    def as_dict(self) -> dict:
        return {
            "center_y": self.center[0], "center_x": self.center[1], "radius": self.radius,
            "floor": self.floor, "wall_found": self.wall_found, "floor_found": self.floor_found,
            "wall_fit_residual": self.residual, "axis_tilt_deg": self.tilt, **{f"{k}_from": v for k, v in self.source.items()},
        }


def fit_circle(y, x):
    """Least-squares circle through points: ``(cy, cx, r, rms residual)`` (Kasa fit)."""
    y = np.asarray(y, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    A = np.column_stack([2 * y, 2 * x, np.ones_like(x)])
    b = y * y + x * x
    (cy, cx, c), *_ = np.linalg.lstsq(A, b, rcond=None)
    r = math.sqrt(max(c + cy * cy + cx * cx, 0.0))
    res = np.hypot(y - cy, x - cx) - r
    return cy, cx, r, float(np.sqrt(np.mean(res**2)))


def _ring_fit(frac, spacing_yx):
    """Fit the inner edge of the wall ring in a foreground-fraction image; None if no ring."""
    ring = frac >= 0.85  # noise flips a few per cent of the wall voxels
    if ring.sum() < 50:
        return None
    lab, n = ndimage.label(ring, structure=np.ones((3, 3)))
    if n == 0:
        return None
    sizes = np.bincount(lab.ravel())[1:]
    big = int(np.argmax(sizes)) + 1
    jj, ii = np.nonzero(lab == big)
    ny, nx = frac.shape
    # A wall ring spans most of the field of view.
    if (jj.max() - jj.min()) < 0.5 * ny and (ii.max() - ii.min()) < 0.5 * nx:
        return None
    dy, dx = spacing_yx
    y, x = (jj + 0.5) * dy, (ii + 0.5) * dx
    cy, cx, r, _ = fit_circle(y, x)
    ang = np.arctan2(y - cy, x - cx)
    rad = np.hypot(y - cy, x - cx)
    sector = ((ang + np.pi) / (2 * np.pi) * 180).astype(int) % 180
    order = np.lexsort((rad, sector))
    first = np.ones(order.size, dtype=bool)
    first[1:] = sector[order][1:] != sector[order][:-1]
    pick = order[first]
    if pick.size < 60:  # the ring must close around the axis
        return None
    py, px = y[pick], x[pick]
    cy, cx, r, rms = fit_circle(py, px)
    for _ in range(2):
        res = np.abs(np.hypot(py - cy, px - cx) - r)
        keep = res < max(2.0 * max(dy, dx), 2.5 * rms)
        if keep.sum() < 30:
            break
        cy, cx, r, rms = fit_circle(py[keep], px[keep])
    # A wall: a closed thin ring around an interior that is not itself solid.
    pix = 0.5 * (dy + dx)
    on_circle = np.abs(np.hypot(py - cy, px - cx) - r) < 2.0 * pix
    if rms > 1.5 * pix or on_circle.mean() < 0.7 or r < 0.25 * min(ny * dy, nx * dx):
        return None
    yy = (np.arange(ny) + 0.5)[:, None] * dy - cy
    xx = (np.arange(nx) + 0.5)[None, :] * dx - cx
    inside = (yy**2 + xx**2) < (0.85 * r) ** 2
    if not inside.any() or ring[inside].mean() > 0.2:
        return None
    # The edge points are ring pixel centres: the edge is half a pixel further in.
    return cy, cx, r - 0.5 * pix, rms


def find_container(data, spacing, threshold, *, radius=None, center=None, n_slabs: int = 8) -> Container:
    """Find (or take) the container axis, inner radius and floor.

    Parameters
    ----------
    data : (nz, ny, nx) ndarray
    spacing : (dz, dy, dx) mm
    threshold : float
        Grey value separating material from air.
    radius : float, optional
        Inner radius (mm), wins over the scan.
    center : (cy, cx), optional
        Axis position (mm from the volume corner, image order), wins over the scan.

    Returns
    -------
    Container
        With ``radius`` NaN when neither given nor seen (the caller estimates it).
    """
    nz, ny, nx = data.shape
    dz, dy, dx = spacing
    n_slabs = max(1, min(n_slabs, nz // 8))
    bounds = np.linspace(0, nz, n_slabs + 1).astype(int)
    fits = []
    for k0, k1 in zip(bounds[:-1], bounds[1:]):
        frac = np.zeros((ny, nx))
        for k in range(k0, k1):
            frac += np.asarray(data[k]) > threshold
        frac /= max(k1 - k0, 1)
        f = _ring_fit(frac, (dy, dx))
        if f is not None:
            fits.append(((k0 + k1) / 2 * dz,) + f)
    # Slabs inside the floor are foreground everywhere: no ring there.
    wall = len(fits) >= max(1, n_slabs // 2)
    source = {}
    c = Container(center=(ny * dy / 2, nx * dx / 2), radius=float("nan"), floor=0.0)
    if wall:
        f = np.array(fits)
        c.wall_found = True
        c.center = (float(np.median(f[:, 1])), float(np.median(f[:, 2])))
        c.radius = float(np.median(f[:, 3]))
        c.residual = float(np.sqrt(np.mean(f[:, 4] ** 2)))
        if len(f) >= 2 and np.ptp(f[:, 0]) > 0:
            sy = np.polyfit(f[:, 0], f[:, 1], 1)[0]
            sx = np.polyfit(f[:, 0], f[:, 2], 1)[0]
            c.tilt = float(np.degrees(np.arctan(np.hypot(sy, sx))))
        source.update(center="wall", radius="wall")
    else:
        source.update(center="volume centre", radius="none")
    if center is not None:
        cen = np.asarray(center, dtype=np.float64).reshape(-1)
        if cen.size != 2 or not np.all(np.isfinite(cen)):
            raise InputError(f"container_center: expected two finite numbers (y, x), got {center!r}")
        c.center = (float(cen[0]), float(cen[1]))
        source["center"] = "option"
    if radius is not None:
        if not (math.isfinite(radius) and radius > 0):
            raise InputError(f"container_radius: must be a positive number, got {radius!r}")
        c.radius = float(radius)
        source["radius"] = "option"
    # Floor: foreground fraction per slice inside the wall.
    r_in = c.radius if math.isfinite(c.radius) else 0.5 * min(ny * dy, nx * dx)
    probe = Container(center=c.center, radius=0.8 * r_in, floor=0.0)
    disk = probe.disk(data.shape, spacing)
    if disk.any():
        step = max(1, nz // 400)
        ks = np.arange(0, nz, step)
        prof = np.empty(ks.size)
        grey = np.empty(ks.size)
        for i, k in enumerate(ks):
            v = np.asarray(data[k])[disk]
            prof[i] = (v > threshold).mean()
            grey[i] = v.mean(dtype=np.float64)
        if prof[0] >= 0.85 and (prof < 0.8).any():
            # Sub-voxel: the grey-value mean crosses half way between the floor's
            # and the packing's plateaus where the blurred floor surface is.
            g_floor = np.median(grey[prof >= 0.85])
            g_pack = np.median(grey[prof < 0.8])
            level = 0.5 * (g_floor + g_pack)
            j = int(np.argmax(grey < level))
            if j > 0:
                g0, g1 = grey[j - 1], grey[j]
                t = (g0 - level) / (g0 - g1) if g0 != g1 else 0.5
                c.floor = float((ks[j - 1] + 0.5 + t * (ks[j] - ks[j - 1])) * dz)
                c.floor_found = True
                source["floor"] = "floor"
    source.setdefault("floor", "volume bottom")
    c.source = source
    return c
