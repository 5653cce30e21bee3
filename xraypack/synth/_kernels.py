"""Numba kernels of the renderer: signed distances and partial-volume coverage.

Everything here works in mm with voxel edge lengths ``(hz, hy, hx)``; the
callers in :mod:`xraypack.synth.rasterise` convert tables and grids to arrays.

Coverage of a voxel by a rod is computed as follows. The signed distance ``s``
from the voxel centre to the rod surface (negative inside) is exact for both
shapes, so a voxel with ``|s|`` at least half its diagonal is fully outside or
fully inside. A voxel cut by the surface is split into ``m**3`` sub-voxels;
each sub-voxel cut by the surface gets the exact volume fraction of the
sub-voxel on the inner side of the tangent plane at its centre (the plane with
the distance's gradient as normal), the rest count 0 or 1. The error of a
sub-voxel is the gap between the surface and its tangent plane, of order
``(h/m)**2 / a`` of its volume, so about ``1/m**2`` of the plain tangent-plane
error: at 6 voxels per diameter and ``m = 4`` a rod's volume is right to about
1e-3 and a voxel's fraction to about 1% of its volume.

A bent rod (:func:`bent_sdf`) is a circular arc of centre-line radius ``R``
swept by a disc of radius ``a``: the intersection of a torus with the wedge
between its two end planes (flat ends), or the points within ``a`` of the arc
(spherocylinder). Its signed distance ``max(d_torus, d_planes)`` is a lower
bound of the true distance in magnitude (exact inside and next to one
surface), so the test for voxels fully inside or outside stays safe, and a
voxel cut by the surface is sub-sampled as for a straight rod.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

#: A component of the box's extent along the normal below this fraction of the
#: largest is dropped (lower-dimensional formula; error below this fraction).
_DEGENERATE = 1e-4


@njit(cache=True)
def box_halfspace_fraction(s: float, n0: float, n1: float, n2: float, e0: float, e1: float, e2: float) -> float:
    """Fraction of a box inside the half-space ``n . (x - centre) <= -s``.

    The box has edge lengths ``(e0, e1, e2)`` and is centred at a point whose
    signed distance to the plane is ``s`` (positive outside); ``n`` is the unit
    normal pointing outwards. Exact (piecewise cubic in ``s``).

    Parameters
    ----------
    s : float
        Signed distance of the box centre to the plane, mm.
    n0, n1, n2 : float
        Unit outward normal.
    e0, e1, e2 : float
        Box edges along the same axes, mm.

    Returns
    -------
    float
        0 to 1.
    """
    a0 = abs(n0) * e0
    a1 = abs(n1) * e1
    a2 = abs(n2) * e2
    # sort descending: a0 >= a1 >= a2
    if a0 < a1:
        a0, a1 = a1, a0
    if a1 < a2:
        a1, a2 = a2, a1
    if a0 < a1:
        a0, a1 = a1, a0
    total = a0 + a1 + a2
    c = 0.5 * total - s
    if c <= 0.0:
        return 0.0
    if c >= total:
        return 1.0
    flip = False
    if c > 0.5 * total:
        c = total - c
        flip = True
    tol = _DEGENERATE * a0
    if a1 <= tol:
        f = c / total
    elif a2 <= tol:
        f = c * c
        t = c - a0
        if t > 0.0:
            f -= t * t
        t = c - a1
        if t > 0.0:
            f -= t * t
        t = c - a0 - a1
        if t > 0.0:
            f += t * t
        f /= 2.0 * a0 * a1
    else:
        f = c * c * c
        t = c - a0
        if t > 0.0:
            f -= t * t * t
        t = c - a1
        if t > 0.0:
            f -= t * t * t
        t = c - a2
        if t > 0.0:
            f -= t * t * t
        t = c - a0 - a1
        if t > 0.0:
            f += t * t * t
        t = c - a0 - a2
        if t > 0.0:
            f += t * t * t
        t = c - a1 - a2
        if t > 0.0:
            f += t * t * t
        f /= 6.0 * a0 * a1 * a2
    if f < 0.0:
        f = 0.0
    elif f > 1.0:
        f = 1.0
    return 1.0 - f if flip else f


@njit(cache=True)
def _perpendicular(ux, uy, uz):
    """Some unit vector perpendicular to the unit vector u."""
    if abs(ux) < 0.9:
        # u x e_x
        px, py, pz = 0.0, uz, -uy
    else:
        # u x e_y
        px, py, pz = -uz, 0.0, ux
    norm = math.sqrt(px * px + py * py + pz * pz)
    return px / norm, py / norm, pz / norm


@njit(cache=True)
def rod_sdf(px: float, py: float, pz: float, cx: float, cy: float, cz: float, ux: float, uy: float, uz: float,
            h: float, a: float, capsule: bool) -> tuple[float, float, float, float]:
    """Signed distance from a point to a rod, and its gradient (outward normal).

    Parameters
    ----------
    px, py, pz : float
        The point, mm.
    cx, cy, cz, ux, uy, uz : float
        Rod centre (mm) and unit axis.
    h : float
        Half length of the axis segment, mm (``L/2`` for a flat-ended cylinder,
        ``L/2 - a`` for a spherocylinder).
    a : float
        Radius, mm.
    capsule : bool
        Spherocylinder (True) or flat-ended cylinder (False).

    Returns
    -------
    s, gx, gy, gz : float
        Exact Euclidean signed distance (mm, negative inside) and unit gradient.
    """
    dx = px - cx
    dy = py - cy
    dz = pz - cz
    t = dx * ux + dy * uy + dz * uz
    if capsule:
        tc = min(max(t, -h), h)
        qx = dx - tc * ux
        qy = dy - tc * uy
        qz = dz - tc * uz
        d = math.sqrt(qx * qx + qy * qy + qz * qz)
        if d > 1e-300:
            return d - a, qx / d, qy / d, qz / d
        gx, gy, gz = _perpendicular(ux, uy, uz)
        return -a, gx, gy, gz
    rx = dx - t * ux
    ry = dy - t * uy
    rz = dz - t * uz
    r = math.sqrt(rx * rx + ry * ry + rz * rz)
    if r > 1e-300:
        rhx, rhy, rhz = rx / r, ry / r, rz / r
    else:
        rhx, rhy, rhz = _perpendicular(ux, uy, uz)
    sg = 1.0 if t >= 0.0 else -1.0
    dr = r - a
    dl = abs(t) - h
    if dr <= 0.0 and dl <= 0.0:
        if dr > dl:
            return dr, rhx, rhy, rhz
        return dl, sg * ux, sg * uy, sg * uz
    if dr > 0.0 and dl > 0.0:
        d = math.sqrt(dr * dr + dl * dl)
        return (d, (dr * rhx + dl * sg * ux) / d, (dr * rhy + dl * sg * uy) / d,
                (dr * rhz + dl * sg * uz) / d)
    if dr > 0.0:
        return dr, rhx, rhy, rhz
    return dl, sg * ux, sg * uy, sg * uz


@njit(cache=True)
def _arc_frame(px, py, pz, cx, cy, cz, ux, uy, uz, nx, ny, nz, rb, alpha):
    """In-plane coordinates of a point about a bent rod's bend axis.

    The arc is ``O + R (cos(phi) n + sin(phi) u)``, ``|phi| <= alpha``, with
    ``O = c - R cos(alpha) n`` (``c`` the chord's midpoint). Returns
    ``x = d . u``, ``y = d . n`` and the out-of-plane part ``w`` of ``d = p - O``.
    """
    ox = cx - rb * math.cos(alpha) * nx
    oy = cy - rb * math.cos(alpha) * ny
    oz = cz - rb * math.cos(alpha) * nz
    dx = px - ox
    dy = py - oy
    dz = pz - oz
    x = dx * ux + dy * uy + dz * uz
    y = dx * nx + dy * ny + dz * nz
    wx = dx - x * ux - y * nx
    wy = dy - x * uy - y * ny
    wz = dz - x * uz - y * nz
    return x, y, wx, wy, wz


@njit(cache=True)
def _torus_distance(x, y, wx, wy, wz, ux, uy, uz, nx, ny, nz, rb, clamp, alpha):
    """Distance from a point to the bend circle (``clamp``: to the arc ``|phi| <= alpha``) and its unit gradient."""
    rho = math.sqrt(x * x + y * y)
    if rho > 1e-300:
        cphi, sphi = y / rho, x / rho
    else:
        cphi, sphi = 1.0, 0.0
    if clamp:
        phi = math.atan2(x, y)
        if phi > alpha:
            cphi, sphi = math.cos(alpha), math.sin(alpha)
        elif phi < -alpha:
            cphi, sphi = math.cos(alpha), -math.sin(alpha)
    # the nearest point q of the circle (or arc) minus the point, in (u, n, w) parts
    qx = x - rb * sphi
    qy = y - rb * cphi
    gx = qx * ux + qy * nx + wx
    gy = qx * uy + qy * ny + wy
    gz = qx * uz + qy * nz + wz
    d = math.sqrt(gx * gx + gy * gy + gz * gz)
    if d > 1e-300:
        return d, gx / d, gy / d, gz / d
    # on the centre line: any direction across it
    px_, py_, pz_ = _perpendicular(-sphi * nx + cphi * ux, -sphi * ny + cphi * uy, -sphi * nz + cphi * uz)
    return 0.0, px_, py_, pz_


@njit(cache=True)
def _end_planes(x, y, ux, uy, uz, nx, ny, nz, rb, alpha):
    """Signed distance to the nearer-outside end plane of a bent rod, and that plane's outward normal.

    Both end planes hold the bend axis; the rod lies in the wedge between
    them (``|phi| <= alpha``).
    """
    ca, sa = math.cos(alpha), math.sin(alpha)
    # + end: outward tangent t+ = cos(a) u - sin(a) n; - end: t- = -cos(a) u - sin(a) n
    dp = x * ca - y * sa
    dm = -x * ca - y * sa
    if dp >= dm:
        return dp, ca * ux - sa * nx, ca * uy - sa * ny, ca * uz - sa * nz
    return dm, -ca * ux - sa * nx, -ca * uy - sa * ny, -ca * uz - sa * nz


@njit(cache=True)
def bent_sdf(px: float, py: float, pz: float, cx: float, cy: float, cz: float, ux: float, uy: float, uz: float,
             nx: float, ny: float, nz: float, rb: float, alpha: float, a: float,
             capsule: bool) -> tuple[float, float, float, float]:
    """Signed distance (a lower bound of its magnitude) from a point to a bent rod, and a unit gradient.

    Parameters
    ----------
    px, py, pz : float
        The point, mm.
    cx, cy, cz : float
        Midpoint of the chord between the centre line's ends, mm.
    ux, uy, uz, nx, ny, nz : float
        Unit chord direction, and the unit direction from the chord to the
        arc (perpendicular to u).
    rb, alpha : float
        Radius of the centre line's arc (mm) and its half angle (radians; half
        arc length ``rb * alpha``).
    a : float
        Rod radius, mm.
    capsule : bool
        Spherocylinder (hemispherical caps on the arc's ends) or flat ends.

    Returns
    -------
    s, gx, gy, gz : float
        Signed distance (mm, negative inside; ``max(d_torus, d_planes)`` for
        flat ends) and the unit gradient of the surface it is measured to.
    """
    x, y, wx, wy, wz = _arc_frame(px, py, pz, cx, cy, cz, ux, uy, uz, nx, ny, nz, rb, alpha)
    d, gx, gy, gz = _torus_distance(x, y, wx, wy, wz, ux, uy, uz, nx, ny, nz, rb, capsule, alpha)
    if capsule:
        return d - a, gx, gy, gz
    dr = d - a
    dl, lx, ly, lz = _end_planes(x, y, ux, uy, uz, nx, ny, nz, rb, alpha)
    if dr >= dl:
        return dr, gx, gy, gz
    return dl, lx, ly, lz


@njit(cache=True)
def _bent_subvoxel(qx, qy, qz, sx, sy, sz, sub_half, cx, cy, cz, ux, uy, uz, nx, ny, nz, rb, alpha, a):
    """Fraction of a small box inside a flat-ended bent rod: tube fraction times end-wedge fraction."""
    x, y, wx, wy, wz = _arc_frame(qx, qy, qz, cx, cy, cz, ux, uy, uz, nx, ny, nz, rb, alpha)
    dl, lx, ly, lz = _end_planes(x, y, ux, uy, uz, nx, ny, nz, rb, alpha)
    if dl >= sub_half:
        return 0.0
    d, gx, gy, gz = _torus_distance(x, y, wx, wy, wz, ux, uy, uz, nx, ny, nz, rb, False, alpha)
    dr = d - a
    if dr >= sub_half:
        return 0.0
    fr = 1.0 if dr <= -sub_half else box_halfspace_fraction(dr, gx, gy, gz, sx, sy, sz)
    if dl <= -sub_half:
        return fr
    return fr * box_halfspace_fraction(dl, lx, ly, lz, sx, sy, sz)


@njit(cache=True)
def bent_coverage(px: float, py: float, pz: float, ex: float, ey: float, ez: float, cx: float, cy: float,
                  cz: float, ux: float, uy: float, uz: float, nx: float, ny: float, nz: float, rb: float,
                  alpha: float, a: float, capsule: bool, m: int) -> tuple[float, float]:
    """Fraction of the voxel centred at ``p`` with edges ``e`` inside one bent rod (:func:`bent_sdf`).

    Parameters
    ----------
    px, py, pz, ex, ey, ez : float
        Voxel centre and edges, mm.
    cx, cy, cz, ux, uy, uz, nx, ny, nz, rb, alpha, a, capsule
        The bent rod, as for :func:`bent_sdf`.
    m : int
        Sub-voxels per edge for a voxel cut by the surface.

    Returns
    -------
    fraction, s : float
        The fraction (0 to 1) and the signed distance of the centre (mm).
    """
    s, gx, gy, gz = bent_sdf(px, py, pz, cx, cy, cz, ux, uy, uz, nx, ny, nz, rb, alpha, a, capsule)
    half_diag = 0.5 * math.sqrt(ex * ex + ey * ey + ez * ez)
    if s >= half_diag:
        return 0.0, s
    if s <= -half_diag:
        return 1.0, s
    mm = max(m, 1)
    sx = ex / mm
    sy = ey / mm
    sz = ez / mm
    sub_half = half_diag / mm
    acc = 0.0
    for kz in range(mm):
        qz = pz + (kz + 0.5) * sz - 0.5 * ez
        for ky in range(mm):
            qy = py + (ky + 0.5) * sy - 0.5 * ey
            for kx in range(mm):
                qx = px + (kx + 0.5) * sx - 0.5 * ex
                if capsule:
                    s2, g2x, g2y, g2z = bent_sdf(qx, qy, qz, cx, cy, cz, ux, uy, uz, nx, ny, nz, rb, alpha, a, True)
                    if s2 >= sub_half:
                        continue
                    if s2 <= -sub_half:
                        acc += 1.0
                        continue
                    acc += box_halfspace_fraction(s2, g2x, g2y, g2z, sx, sy, sz)
                else:
                    acc += _bent_subvoxel(qx, qy, qz, sx, sy, sz, sub_half, cx, cy, cz, ux, uy, uz, nx, ny, nz,
                                          rb, alpha, a)
    return acc / (mm * mm * mm), s


@njit(cache=True)
def voxel_coverage(px: float, py: float, pz: float, ex: float, ey: float, ez: float, cx: float, cy: float,
                   cz: float, ux: float, uy: float, uz: float, h: float, a: float, capsule: bool,
                   m: int) -> tuple[float, float]:
    """Fraction of the voxel centred at ``p`` with edges ``e`` inside one rod.

    Parameters
    ----------
    px, py, pz, ex, ey, ez : float
        Voxel centre and edges, mm.
    cx, cy, cz, ux, uy, uz, h, a, capsule
        The rod, as for :func:`rod_sdf`.
    m : int
        Sub-voxels per edge for a voxel cut by the surface.

    Returns
    -------
    fraction, s : float
        The fraction (0 to 1) and the signed distance of the centre (mm).
    """
    s, gx, gy, gz = rod_sdf(px, py, pz, cx, cy, cz, ux, uy, uz, h, a, capsule)
    half_diag = 0.5 * math.sqrt(ex * ex + ey * ey + ez * ez)
    if s >= half_diag:
        return 0.0, s
    if s <= -half_diag:
        return 1.0, s
    if m <= 1:
        if capsule:
            return box_halfspace_fraction(s, gx, gy, gz, ex, ey, ez), s
        return _cylinder_subvoxel(px, py, pz, ex, ey, ez, half_diag, cx, cy, cz, ux, uy, uz, h, a), s
    sx = ex / m
    sy = ey / m
    sz = ez / m
    sub_half = half_diag / m
    acc = 0.0
    for kz in range(m):
        qz = pz + (kz + 0.5) * sz - 0.5 * ez
        for ky in range(m):
            qy = py + (ky + 0.5) * sy - 0.5 * ey
            for kx in range(m):
                qx = px + (kx + 0.5) * sx - 0.5 * ex
                if capsule:
                    s2, g2x, g2y, g2z = rod_sdf(qx, qy, qz, cx, cy, cz, ux, uy, uz, h, a, capsule)
                    if s2 >= sub_half:
                        continue
                    if s2 <= -sub_half:
                        acc += 1.0
                        continue
                    acc += box_halfspace_fraction(s2, g2x, g2y, g2z, sx, sy, sz)
                else:
                    acc += _cylinder_subvoxel(qx, qy, qz, sx, sy, sz, sub_half, cx, cy, cz,
                                              ux, uy, uz, h, a)
    return acc / (m * m * m), s


@njit(cache=True)
def _cylinder_subvoxel(qx, qy, qz, sx, sy, sz, sub_half, cx, cy, cz, ux, uy, uz, h, a):
    """Fraction of a small box inside a flat-ended cylinder.

    The cylinder is the intersection of the infinite tube ``r <= a`` and the
    slab ``|t| <= h``; the box's fraction is the product of its fractions
    inside each (tangent-plane coverage for each surface), which is exact when
    the box is cut by one surface only, and at a rim whose two faces are
    aligned with the box.
    """
    dx = qx - cx
    dy = qy - cy
    dz = qz - cz
    t = dx * ux + dy * uy + dz * uz
    dl = abs(t) - h
    if dl >= sub_half:
        return 0.0
    rx = dx - t * ux
    ry = dy - t * uy
    rz = dz - t * uz
    r = math.sqrt(rx * rx + ry * ry + rz * rz)
    dr = r - a
    if dr >= sub_half:
        return 0.0
    if dr <= -sub_half:
        fr = 1.0
    else:
        if r > 1e-300:
            fr = box_halfspace_fraction(dr, rx / r, ry / r, rz / r, sx, sy, sz)
        else:
            px, py, pz = _perpendicular(ux, uy, uz)
            fr = box_halfspace_fraction(dr, px, py, pz, sx, sy, sz)
    if dl <= -sub_half:
        return fr
    sg = 1.0 if t >= 0.0 else -1.0
    return fr * box_halfspace_fraction(dl, sg * ux, sg * uy, sg * uz, sx, sy, sz)


@njit(parallel=True, cache=True)
def render_planes(out: np.ndarray, labels: np.ndarray, depth: np.ndarray, k_start: int, origin: np.ndarray,
                  voxel: np.ndarray, centers: np.ndarray, axes: np.ndarray, half: np.ndarray, radius: np.ndarray,
                  capsule: bool, plane_ptr: np.ndarray, plane_rods: np.ndarray, m: int, want_labels: bool,
                  bend_dirs: np.ndarray, bend_radius: np.ndarray, bend_sag: np.ndarray) -> None:
    """Add the partial-volume fraction of every rod to the planes of `out`.

    Parameters
    ----------
    out : (nk, ny, nx) float32
        Planes ``k_start .. k_start + nk - 1`` of the volume; fractions are added.
    labels : (nk, ny, nx) int32, or (1, 1, 1) when `want_labels` is False
        Set to ``rod + 1`` where the voxel centre is inside the rod and deeper
        (more negative distance) than any rod seen before; `depth` keeps that depth.
    depth : float32 ndarray, the shape of `labels`
        Signed distance (mm) of the deepest rod at each voxel centre so far.
    k_start : int
        Index of the first plane of `out` in the volume.
    origin, voxel : (3,) float64
        ``(z0, y0, x0)`` corner of voxel (0, 0, 0) and ``(dz, dy, dx)``, mm.
    centers, axes : (N, 3) float64, (x, y, z) order
        Rod centres (mm) and unit axes.
    half, radius : (N,) float64
        Segment half length and radius of every rod, mm.
    capsule : bool
        Spherocylinders (True) or flat-ended cylinders.
    plane_ptr, plane_rods : int64 arrays
        CSR list of the rods that may touch each plane ``kk`` of `out`:
        ``plane_rods[plane_ptr[kk]:plane_ptr[kk + 1]]``.
    m : int
        Sub-voxels per edge for voxels cut by a surface.
    want_labels : bool
        Write `labels` and `depth`.
    bend_dirs : (N, 3) float64
        Unit direction from each rod's chord to its arc (:func:`bent_sdf`).
    bend_radius, bend_sag : (N,) float64
        Radius of each rod's centre-line arc and its sagitta, mm; a sagitta of 0
        is a straight rod. A bent rod's ``centers`` entry is its chord's
        midpoint, its ``axes`` entry the chord's direction, its ``half`` half
        the centre line's arc length.
    """
    nk, ny, nx = out.shape
    z0, y0, x0 = origin[0], origin[1], origin[2]
    dz, dy, dx = voxel[0], voxel[1], voxel[2]
    half_diag = 0.5 * math.sqrt(dz * dz + dy * dy + dx * dx)
    for kk in prange(nk):
        zc = z0 + (k_start + kk + 0.5) * dz
        for p in range(plane_ptr[kk], plane_ptr[kk + 1]):
            r = plane_rods[p]
            cx, cy, cz = centers[r, 0], centers[r, 1], centers[r, 2]
            ux, uy, uz = axes[r, 0], axes[r, 1], axes[r, 2]
            h = half[r]
            a = radius[r]
            sag = bend_sag[r]
            bent = sag > 0.0
            # a bent rod lies within sag of its chord's straight rod
            ext = a + half_diag + sag
            # Part of the axis segment within ext of this plane (in z).
            if abs(uz) > 1e-12:
                t1 = (zc - cz - ext) / uz
                t2 = (zc - cz + ext) / uz
                tlo = max(min(t1, t2), -h)
                thi = min(max(t1, t2), h)
                if tlo > thi:
                    continue
            else:
                if abs(zc - cz) > ext:
                    continue
                tlo = -h
                thi = h
            xlo = cx + min(tlo * ux, thi * ux) - ext
            xhi = cx + max(tlo * ux, thi * ux) + ext
            ylo = cy + min(tlo * uy, thi * uy) - ext
            yhi = cy + max(tlo * uy, thi * uy) + ext
            i_lo = max(0, int(math.ceil((xlo - x0) / dx - 0.5)))
            i_hi = min(nx - 1, int(math.floor((xhi - x0) / dx - 0.5)))
            j_lo = max(0, int(math.ceil((ylo - y0) / dy - 0.5)))
            j_hi = min(ny - 1, int(math.floor((yhi - y0) / dy - 0.5)))
            for j in range(j_lo, j_hi + 1):
                yc = y0 + (j + 0.5) * dy
                # the part of that within ext of this row (in y) too: a voxel beyond it is beyond ext of the rod
                if abs(uy) > 1e-12:
                    s1 = (yc - cy - ext) / uy
                    s2 = (yc - cy + ext) / uy
                    rlo = max(min(s1, s2), tlo)
                    rhi = min(max(s1, s2), thi)
                    if rlo > rhi:
                        continue
                else:
                    rlo = tlo
                    rhi = thi
                row_lo = max(i_lo, int(math.ceil((cx + min(rlo * ux, rhi * ux) - ext - x0) / dx - 0.5)))
                row_hi = min(i_hi, int(math.floor((cx + max(rlo * ux, rhi * ux) + ext - x0) / dx - 0.5)))
                for i in range(row_lo, row_hi + 1):
                    xc = x0 + (i + 0.5) * dx
                    if bent:
                        rb = bend_radius[r]
                        f, s = bent_coverage(xc, yc, zc, dx, dy, dz, cx, cy, cz, ux, uy, uz, bend_dirs[r, 0],
                                             bend_dirs[r, 1], bend_dirs[r, 2], rb, h / rb, a, capsule, m)
                    else:
                        f, s = voxel_coverage(xc, yc, zc, dx, dy, dz, cx, cy, cz, ux, uy, uz,
                                              h, a, capsule, m)
                    if f > 0.0:
                        out[kk, j, i] += f
                    if want_labels and s < 0.0 and s < depth[kk, j, i]:
                        depth[kk, j, i] = s
                        labels[kk, j, i] = r + 1


@njit(parallel=True, cache=True)
def disk_image(ny: int, nx: int, y0: float, x0: float, dy: float, dx: float, rho: float, m: int) -> np.ndarray:
    """(ny, nx) image of the area fraction of each pixel inside the disk r <= rho.

    A pixel's fraction is its voxel's coverage by an endless vertical cylinder.

    Parameters
    ----------
    ny, nx : int
        Image shape, pixels.
    y0, x0, dy, dx : float
        Corner of pixel (0, 0) and pixel edges, mm (the disk is centred at 0).
    rho : float
        Disk radius, mm.
    m : int
        Sub-pixels per edge.

    Returns
    -------
    (ny, nx) float64 ndarray
        0 to 1.
    """
    img = np.zeros((ny, nx), dtype=np.float64)
    ez = min(dx, dy)
    for j in prange(ny):
        yc = y0 + (j + 0.5) * dy
        for i in range(nx):
            img[j, i] = voxel_coverage(x0 + (i + 0.5) * dx, yc, 0.0, dx, dy, ez, 0.0, 0.0, 0.0,
                                       0.0, 0.0, 1.0, 1e30, rho, False, m)[0]
    return img
