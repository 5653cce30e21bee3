"""Harmonic contact energy of spherocylinders and its exact gradient.

Rods have diameter ``sigma = 2a`` and axis half length ``h``. A pair whose
axis segments are ``d < sigma`` apart has energy ``(1 - d/sigma)^2 / 2``
(in units of the contact stiffness ``eps``). A wall is a mirror: an axis
endpoint at distance ``w < a`` from the side wall, the floor or the lid has
energy ``(1 - w/a)^2 / 2``. The deepest wall penetration of a segment is
always at one of its endpoints (the distance to a plane is linear along the
segment, the distance to the axis convex), so testing the two endpoints is
exact; each endpoint is one contact, so a rod lying on the floor rests on two.

The gradient with respect to the axis ``u`` is returned projected on the
tangent plane and divided by the lever arm ``max(h, a)`` (:func:`lever_arm`):
it is the gradient with respect to the displacement of the axis end (of a
point at the radius, for rods shorter than ``alpha = 2``), which keeps
rotations and translations on one scale, and keeps the rotations of nearly
spherical rods, whose torques vanish with ``h``, gentle.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .geometry import closest_approach

__all__ = ["rod_energy", "sphere_energy", "pair_distances", "lever_arm"]


@njit(cache=True, inline="always")
def lever_arm(h: float, sigma: float) -> float:
    """Length that turns a rotation into the displacement of the rotational degrees of freedom.

    The axis half length `h`, but never less than the radius ``sigma / 2``:
    as a rod shrinks to a sphere its torques vanish with `h`, and a step of
    the tip of a vanishing segment would turn the axis by many radians.

    Parameters
    ----------
    h : float
        Axis half length (length units of the scene).
    sigma : float
        Rod diameter (same units).

    Returns
    -------
    lever : float
        ``max(h, sigma / 2)``, in the same units.
    """
    return max(h, 0.5 * sigma)


@njit(cache=True, inline="always")
def _fallback_normal(ux, uy, uz, vx, vy, vz, sign):
    """A deterministic unit normal for coincident closest points (d == 0)."""
    nx = uy * vz - uz * vy
    ny = uz * vx - ux * vz
    nz = ux * vy - uy * vx
    nn = nx * nx + ny * ny + nz * nz
    if nn < 1e-24:
        # Parallel axes: any direction perpendicular to u; pick the least aligned axis.
        if abs(ux) <= abs(uy) and abs(ux) <= abs(uz):
            nx, ny, nz = 0.0, -uz, uy
        elif abs(uy) <= abs(uz):
            nx, ny, nz = uz, 0.0, -ux
        else:
            nx, ny, nz = -uy, ux, 0.0
        nn = nx * nx + ny * ny + nz * nz
    f = sign / math.sqrt(nn)
    return nx * f, ny * f, nz * f


@njit(cache=True, inline="always")
def _separation(x, shift, i, j, k):
    """``x[j] + shift[k] - x[i]``: from rod i to the listed image of rod j."""
    return x[j, 0] + shift[k, 0] - x[i, 0], x[j, 1] + shift[k, 1] - x[i, 1], x[j, 2] + shift[k, 2] - x[i, 2]


@njit(cache=True, inline="always")
def _add_pair(g, i, j, fx, fy, fz):
    """g[j] += f, g[i] -= f."""
    g[i, 0] -= fx
    g[i, 1] -= fy
    g[i, 2] -= fz
    g[j, 0] += fx
    g[j, 1] += fy
    g[j, 2] += fz


@njit(cache=True)
def _wall_terms(ex, ey, ez, a, R, H, out):
    """Energy of one endpoint against side wall, floor and lid; out[:] = dE/d(endpoint)."""
    e = 0.0
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    nc = 0
    rho = math.sqrt(ex * ex + ey * ey)
    w = R - rho
    if w < a and rho > 0.0:
        x = 1.0 - w / a
        e += 0.5 * x * x
        g = x / a / rho  # dE/dw = -x/a, dw/de = -(ex, ey)/rho
        out[0] += g * ex
        out[1] += g * ey
        nc += 1
    w = ez
    if w < a:
        x = 1.0 - w / a
        e += 0.5 * x * x
        out[2] -= x / a
        nc += 1
    w = H - ez
    if w < a:
        x = 1.0 - w / a
        e += 0.5 * x * x
        out[2] += x / a
        nc += 1
    return e, nc


@njit(cache=True, parallel=True)
def _pair_geometry(x, u, h, sigma, pi, pj, shift, npairs, d2, s, t):
    """Squared axis distance and closest-point parameters of every listed pair,
    in parallel; ``d2[k] = inf`` where the bounding boxes (widened by sigma) miss."""
    for k in prange(npairs):
        i = pi[k]
        j = pj[k]
        rx, ry, rz = _separation(x, shift, i, j, k)
        if (abs(rx) >= h * (abs(u[i, 0]) + abs(u[j, 0])) + sigma
                or abs(ry) >= h * (abs(u[i, 1]) + abs(u[j, 1])) + sigma
                or abs(rz) >= h * (abs(u[i, 2]) + abs(u[j, 2])) + sigma):
            d2[k] = np.inf
            continue
        d2[k], s[k], t[k] = closest_approach(rx, ry, rz, u[i, 0], u[i, 1], u[i, 2], h,
                                             u[j, 0], u[j, 1], u[j, 2], h)


@njit(cache=True)
def rod_energy(x: np.ndarray, u: np.ndarray, h: float, sigma: float, pi: np.ndarray, pj: np.ndarray,
               shift: np.ndarray, npairs: int, walls: bool, R: float, H: float, gx: np.ndarray,
               gq: np.ndarray, contacts: np.ndarray) -> tuple[float, float]:
    """Energy and gradient of N spherocylinders.

    Parameters
    ----------
    x, u : (N, 3) ndarray
        Centres and unit axes.
    h, sigma : float
        Axis half length and diameter (equal for every rod).
    pi, pj : (M,) int64 ndarray
        Candidate pairs (a neighbour list); the first `npairs` are used.
    shift : (M, 3) ndarray
        Periodic image shift added to ``x[pj] - x[pi]`` (zeros in a cylinder).
    npairs : int
        Number of pairs of the list that are used.
    walls : bool
        Whether the cylinder walls (radius `R`, floor at 0, lid at `H`) act.
    R, H : float
        Cylinder radius and height (ignored without `walls`).
    gx, gq : (N, 3) ndarray
        Output: gradient with respect to centres, and the tangent-projected
        axis gradient divided by :func:`lever_arm` (left zero when ``h == 0``).
    contacts : (N,) int64 ndarray
        Output: number of contacts of each rod (pairs and walls).

    Returns
    -------
    E : float
        Total energy (units of the contact stiffness).
    max_overlap : float
        Largest overlap as a fraction of the diameter (pairs) or radius (walls).
    """
    n = x.shape[0]
    gx[:] = 0.0
    gu = np.zeros((n, 3))
    contacts[:] = 0
    e_tot = 0.0
    worst = 0.0
    a = 0.5 * sigma
    # the distances in parallel; the sums below in list order, so the result
    # does not depend on the number of threads
    pd2 = np.empty(npairs)
    ps = np.empty(npairs)
    pt = np.empty(npairs)
    _pair_geometry(x, u, h, sigma, pi, pj, shift, npairs, pd2, ps, pt)
    for k in range(npairs):
        d2 = pd2[k]
        if d2 >= sigma * sigma:
            continue
        i = pi[k]
        j = pj[k]
        s = ps[k]
        t = pt[k]
        rx, ry, rz = _separation(x, shift, i, j, k)
        d = math.sqrt(d2)
        ov = 1.0 - d / sigma
        e_tot += 0.5 * ov * ov
        if ov > worst:
            worst = ov
        contacts[i] += 1
        contacts[j] += 1
        if d > 0.0:
            inv = 1.0 / d
            nx = (rx + t * u[j, 0] - s * u[i, 0]) * inv
            ny = (ry + t * u[j, 1] - s * u[i, 1]) * inv
            nz = (rz + t * u[j, 2] - s * u[i, 2]) * inv
        else:
            nx, ny, nz = _fallback_normal(u[i, 0], u[i, 1], u[i, 2],
                                          u[j, 0], u[j, 1], u[j, 2], 1.0 if i < j else -1.0)
        g = -ov / sigma  # dE/dd; dd/dx_j = n, dd/dx_i = -n, dd/du_i = -s n, dd/du_j = t n
        _add_pair(gx, i, j, g * nx, g * ny, g * nz)
        gu[i, 0] -= g * s * nx
        gu[i, 1] -= g * s * ny
        gu[i, 2] -= g * s * nz
        gu[j, 0] += g * t * nx
        gu[j, 1] += g * t * ny
        gu[j, 2] += g * t * nz
    if walls:
        buf = np.empty(3)
        # a zero-length segment (a sphere) has one endpoint, not two
        ends = 2 if h > 0.0 else 1
        for i in range(n):
            for k in range(ends):
                sgn = 1.0 - 2.0 * k
                ex = x[i, 0] + sgn * h * u[i, 0]
                ey = x[i, 1] + sgn * h * u[i, 1]
                ez = x[i, 2] + sgn * h * u[i, 2]
                e, nc = _wall_terms(ex, ey, ez, a, R, H, buf)
                if nc:
                    e_tot += e
                    contacts[i] += nc
                    w = math.sqrt(2.0 * e)  # >= the deepest single overlap
                    if w > worst:
                        worst = w
                    for c in range(3):
                        gx[i, c] += buf[c]
                        gu[i, c] += sgn * h * buf[c]
    gq[:] = 0.0
    if h > 0.0:
        inv_l = 1.0 / lever_arm(h, sigma)
        for i in range(n):
            p = gu[i, 0] * u[i, 0] + gu[i, 1] * u[i, 1] + gu[i, 2] * u[i, 2]
            for c in range(3):
                gq[i, c] = (gu[i, c] - p * u[i, c]) * inv_l
    return e_tot, worst


@njit(cache=True)
def sphere_energy(x: np.ndarray, sigma: float, pi: np.ndarray, pj: np.ndarray, shift: np.ndarray,
                  npairs: int, walls: bool, R: float, H: float, gx: np.ndarray,
                  contacts: np.ndarray) -> tuple[float, float]:
    """Energy and gradient of N spheres of diameter `sigma` (the alpha = 1 path).

    Same potential and arguments as :func:`rod_energy` without axes.

    Parameters
    ----------
    x : (N, 3) ndarray
        Centres.
    sigma : float
        Diameter.
    pi, pj : (M,) int64 ndarray
        Candidate pairs (a neighbour list); the first `npairs` are used.
    shift : (M, 3) ndarray
        Periodic image shift added to ``x[pj] - x[pi]`` (zeros in a cylinder).
    npairs : int
        Number of pairs of the list that are used.
    walls : bool
        Whether the cylinder walls (radius `R`, floor at 0, lid at `H`) act.
    R, H : float
        Cylinder radius and height (ignored without `walls`).
    gx : (N, 3) ndarray
        Output: gradient with respect to the centres.
    contacts : (N,) int64 ndarray
        Output: number of contacts of each sphere (pairs and walls).

    Returns
    -------
    E : float
        Total energy (units of the contact stiffness).
    max_overlap : float
        Largest overlap as a fraction of the diameter (pairs) or radius (walls).
    """
    n = x.shape[0]
    gx[:] = 0.0
    contacts[:] = 0
    e_tot = 0.0
    worst = 0.0
    a = 0.5 * sigma
    s2 = sigma * sigma
    for k in range(npairs):
        i = pi[k]
        j = pj[k]
        rx, ry, rz = _separation(x, shift, i, j, k)
        d2 = rx * rx + ry * ry + rz * rz
        if d2 >= s2:
            continue
        d = math.sqrt(d2)
        ov = 1.0 - d / sigma
        e_tot += 0.5 * ov * ov
        if ov > worst:
            worst = ov
        contacts[i] += 1
        contacts[j] += 1
        if d > 0.0:
            nx, ny, nz = rx / d, ry / d, rz / d
        else:
            nx, ny, nz = _fallback_normal(0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0 if i < j else -1.0)
        g = -ov / sigma
        _add_pair(gx, i, j, g * nx, g * ny, g * nz)
    if walls:
        buf = np.empty(3)
        for i in range(n):
            e, nc = _wall_terms(x[i, 0], x[i, 1], x[i, 2], a, R, H, buf)
            if nc:
                e_tot += e
                contacts[i] += nc
                w = math.sqrt(2.0 * e)
                if w > worst:
                    worst = w
                for c in range(3):
                    gx[i, c] += buf[c]
    return e_tot, worst


@njit(cache=True)
def pair_distances(x: np.ndarray, u: np.ndarray, h: float, pi: np.ndarray, pj: np.ndarray,
                   shift: np.ndarray, npairs: int) -> np.ndarray:
    """Axis-segment distance of each listed pair (for checks and contact statistics).

    Parameters
    ----------
    x, u : (N, 3) ndarray
        Centres and unit axes.
    h : float
        Axis half length (equal for every rod).
    pi, pj : (M,) int64 ndarray
        Candidate pairs; the first `npairs` are used.
    shift : (M, 3) ndarray
        Periodic image shift added to ``x[pj] - x[pi]``.
    npairs : int
        Number of pairs of the list that are used.

    Returns
    -------
    d : (npairs,) ndarray of float64
        Distance between the axis segments of each pair (length units of `x`).
    """
    out = np.empty(npairs)
    for k in range(npairs):
        i = pi[k]
        j = pj[k]
        rx, ry, rz = _separation(x, shift, i, j, k)
        d2, _, _ = closest_approach(rx, ry, rz, u[i, 0], u[i, 1], u[i, 2], h, u[j, 0], u[j, 1], u[j, 2], h)
        out[k] = math.sqrt(d2)
    return out
