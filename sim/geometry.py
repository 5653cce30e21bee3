"""Closest distance between two line segments, robust for every relative pose.

A segment is its centre ``c``, unit axis ``u`` and half length ``h``: the
points ``c + s u`` for ``-h <= s <= h``. The squared distance between two such
segments is a convex quadratic in ``(s, t)`` over a rectangle, so its minimum
is either the interior stationary point or lies on an edge of the rectangle,
where it is the distance from an endpoint to the other segment. This module
takes the minimum over the interior solution (when it lies inside) and the
four clamped endpoint projections, which is exact for parallel, nearly parallel
and zero-length segments alike.

The interior solution is computed with ``n = u1 x (u2 - u1)`` in place of
``u1 x u2``: for nearly parallel axes ``u2 - u1`` is formed without rounding
(Sterbenz), so ``|n|`` keeps full relative precision down to angles of 1e-14
and below, and the distance error stays at rounding level of the rod length.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["segment_distance", "point_segment_distance", "segment_distances", "closest_approach"]


@njit(cache=True, inline="always")
def _point_segment(px, py, pz, cx, cy, cz, ux, uy, uz, h):
    """Squared distance from point p to segment (c, u, h) and the parameter t."""
    dx = px - cx
    dy = py - cy
    dz = pz - cz
    t = dx * ux + dy * uy + dz * uz
    if t > h:
        t = h
    elif t < -h:
        t = -h
    ex = dx - t * ux
    ey = dy - t * uy
    ez = dz - t * uz
    return ex * ex + ey * ey + ez * ez, t


@njit(cache=True)
def closest_approach(rx: float, ry: float, rz: float, u1x: float, u1y: float, u1z: float, h1: float,
                     u2x: float, u2y: float, u2z: float, h2: float) -> tuple[float, float, float]:
    """Closest approach of segment 1 centred at the origin and segment 2 centred at r.

    The scalar form of :func:`segment_distance`, for the compiled pair loops.

    Parameters
    ----------
    rx, ry, rz : float
        Centre of segment 2 relative to the centre of segment 1.
    u1x, u1y, u1z, u2x, u2y, u2z : float
        Unit axes of segments 1 and 2.
    h1, h2 : float
        Half lengths (zero for a point).

    Returns
    -------
    d2 : float
        Squared closest distance.
    s, t : float
        Parameters of the closest points ``s u1`` and ``r + t u2`` (``t``
        along the given ``u2``).
    """
    # Work with u2 pointing the same way as u1 (the segment is unchanged).
    flip = 1.0
    if u1x * u2x + u1y * u2y + u1z * u2z < 0.0:
        flip = -1.0
    vx = flip * u2x
    vy = flip * u2y
    vz = flip * u2z
    # Interior stationary point first, with n = u1 x (v - u1) = u1 x v computed
    # accurately: if it lies inside, it is the minimum (the squared distance is
    # convex in (s, t)) and the edges need not be looked at.
    wx = vx - u1x
    wy = vy - u1y
    wz = vz - u1z
    nx = u1y * wz - u1z * wy
    ny = u1z * wx - u1x * wz
    nz = u1x * wy - u1y * wx
    nn = nx * nx + ny * ny + nz * nz
    if nn > 0.0:
        # s = ((r x v) . n) / |n|^2 for the closest point s u1 of line 1. The
        # partner t is then the projection of that point on line 2 (not the
        # twin formula): for nearly parallel lines s and t are each uncertain
        # along the valley, but a consistent pair keeps the distance exact.
        ax = ry * vz - rz * vy
        ay = rz * vx - rx * vz
        az = rx * vy - ry * vx
        s = (ax * nx + ay * ny + az * nz) / nn
        if -h1 < s < h1:
            t = (s * u1x - rx) * vx + (s * u1y - ry) * vy + (s * u1z - rz) * vz
            if -h2 < t < h2:
                ex = rx + t * vx - s * u1x
                ey = ry + t * vy - s * u1y
                ez = rz + t * vz - s * u1z
                return ex * ex + ey * ey + ez * ez, s, flip * t
    # Four endpoint projections (the edges of the (s, t) rectangle).
    best, tb = _point_segment(u1x * h1, u1y * h1, u1z * h1, rx, ry, rz, vx, vy, vz, h2)
    sb = h1
    d2, t = _point_segment(-u1x * h1, -u1y * h1, -u1z * h1, rx, ry, rz, vx, vy, vz, h2)
    if d2 < best:
        best, sb, tb = d2, -h1, t
    d2, s = _point_segment(rx + vx * h2, ry + vy * h2, rz + vz * h2, 0.0, 0.0, 0.0, u1x, u1y, u1z, h1)
    if d2 < best:
        best, sb, tb = d2, s, h2
    d2, s = _point_segment(rx - vx * h2, ry - vy * h2, rz - vz * h2, 0.0, 0.0, 0.0, u1x, u1y, u1z, h1)
    if d2 < best:
        best, sb, tb = d2, s, -h2
    if nn == 0.0:
        # Exactly parallel: every point of the overlap is closest; take its
        # middle so that two parallel rods push without a spurious torque.
        s0 = rx * u1x + ry * u1y + rz * u1z
        lo = max(-h1, s0 - h2)
        hi = min(h1, s0 + h2)
        if lo <= hi:
            s = 0.5 * (lo + hi)
            ex = rx - s0 * u1x
            ey = ry - s0 * u1y
            ez = rz - s0 * u1z
            d2 = ex * ex + ey * ey + ez * ez
            if d2 <= best:
                best, sb, tb = d2, s, s - s0
    return best, sb, flip * tb


@njit(cache=True)
def segment_distance(c1: np.ndarray, u1: np.ndarray, h1: float,
                     c2: np.ndarray, u2: np.ndarray, h2: float) -> tuple[float, float, float]:
    """Closest distance between two segments.

    Parameters
    ----------
    c1, c2 : (3,) ndarray
        Segment centres.
    u1, u2 : (3,) ndarray
        Unit axes.
    h1, h2 : float
        Half lengths (zero for a point).

    Returns
    -------
    d : float
        Closest distance.
    s, t : float
        Parameters of the closest points ``c1 + s u1`` and ``c2 + t u2``.
    """
    d2, s, t = closest_approach(c2[0] - c1[0], c2[1] - c1[1], c2[2] - c1[2],
                                u1[0], u1[1], u1[2], h1, u2[0], u2[1], u2[2], h2)
    return math.sqrt(d2), s, t


@njit(cache=True)
def point_segment_distance(p: np.ndarray, c: np.ndarray, u: np.ndarray, h: float) -> tuple[float, float]:
    """Distance from point `p` to the segment (`c`, `u`, `h`) and the parameter of its foot.

    Parameters
    ----------
    p, c : (3,) ndarray
        The point and the segment centre.
    u : (3,) ndarray
        Unit axis of the segment.
    h : float
        Half length of the segment (zero for a point).

    Returns
    -------
    d : float
        Distance from `p` to the segment.
    t : float
        Parameter of the closest point ``c + t u``, clamped to ``[-h, h]``.
    """
    d2, t = _point_segment(p[0], p[1], p[2], c[0], c[1], c[2], u[0], u[1], u[2], h)
    return math.sqrt(d2), t


@njit(cache=True)
def segment_distances(c1: np.ndarray, u1: np.ndarray, h1: np.ndarray,
                      c2: np.ndarray, u2: np.ndarray, h2: np.ndarray) -> np.ndarray:
    """Vectorised :func:`segment_distance` over the rows of its arguments.

    Parameters
    ----------
    c1, c2 : (M, 3) ndarray
        Segment centres.
    u1, u2 : (M, 3) ndarray
        Unit axes.
    h1, h2 : (M,) ndarray
        Half lengths (zero for a point).

    Returns
    -------
    d : (M,) ndarray of float64
        Closest distance of each pair of rows.
    """
    m = c1.shape[0]
    out = np.empty(m)
    for k in range(m):
        d2, _, _ = closest_approach(c2[k, 0] - c1[k, 0], c2[k, 1] - c1[k, 1], c2[k, 2] - c1[k, 2],
                                    u1[k, 0], u1[k, 1], u1[k, 2], h1[k], u2[k, 0], u2[k, 1], u2[k, 2], h2[k])
        out[k] = math.sqrt(d2)
    return out
