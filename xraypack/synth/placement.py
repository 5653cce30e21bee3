"""A quick random deposition of non-overlapping rods in a cylinder.

Not a jammed packing (that is the simulator's job, :mod:`sim`): rods are
dropped one by one under "gravity" from a random position and orientation and
stop at the first contact with the floor or a rod below, the lowest of a few
random trials being kept. The result has what the renderer's test scenes need:
rods touching side by side and crossing, rods lying flat on the floor and rods
against the wall, at a packing fraction of roughly 0.2 to 0.35 for rods and 0.5
for spheres.

Overlap is tested on capsules (points within ``a`` of the axis segment): exact
for spherocylinders, conservative for flat-ended cylinders (their capsule of
segment length ``L`` contains them), so no two rods ever overlap.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..errors import InputError
from ..rodtable import RodTable

__all__ = ["deposit", "segment_distance"]


@njit(cache=True)
def segment_distance(p1, q1, p2, q2):
    """Shortest distance between the segments p1-q1 and p2-q2 (3-vectors)."""
    d1 = q1 - p1
    d2 = q2 - p2
    r = p1 - p2
    a = d1 @ d1
    e = d2 @ d2
    f = d2 @ r
    eps = 1e-300
    if a <= eps and e <= eps:
        return math.sqrt(r @ r)
    if a <= eps:
        s = 0.0
        t = min(max(f / e, 0.0), 1.0)
    else:
        c = d1 @ r
        if e <= eps:
            t = 0.0
            s = min(max(-c / a, 0.0), 1.0)
        else:
            b = d1 @ d2
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > 1e-14 * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((b - c) / a, 0.0), 1.0)
    diff = (p1 + s * d1) - (p2 + t * d2)
    return math.sqrt(diff @ diff)


@njit(cache=True)
def _lowest_point(cz, uz, h, a, flat):
    """Lowest z of a rod: of the end disc (flat) or end cap (capsule)."""
    reach = a * math.sqrt(max(0.0, 1.0 - uz * uz)) if flat else a
    return cz - h * abs(uz) - reach


@njit(cache=True)
def _gap(c, u, z, h_body, h_caps, a, flat, ends_p, ends_q, n):
    """Free distance of the rod at height z to the floor and to rods 0..n-1 (negative: overlap)."""
    gap = _lowest_point(z, u[2], h_body, a, flat)
    p = np.empty(3)
    q = np.empty(3)
    for i in range(3):
        p[i] = c[i] - h_caps * u[i]
        q[i] = c[i] + h_caps * u[i]
    p[2] = z - h_caps * u[2]
    q[2] = z + h_caps * u[2]
    for j in range(n):
        # rods that are apart laterally never meet in a vertical fall
        if (min(p[0], q[0]) - max(ends_p[j, 0], ends_q[j, 0]) > 2 * a or
                min(ends_p[j, 0], ends_q[j, 0]) - max(p[0], q[0]) > 2 * a or
                min(p[1], q[1]) - max(ends_p[j, 1], ends_q[j, 1]) > 2 * a or
                min(ends_p[j, 1], ends_q[j, 1]) - max(p[1], q[1]) > 2 * a):
            continue
        g = segment_distance(p, q, ends_p[j], ends_q[j]) - 2.0 * a
        if g < gap:
            gap = g
    return gap


@njit(cache=True)
def _deposit(n_max, radius, height, a, h_body, h_caps, flat, trials, tilt, max_fail, seed):
    """Numba core of :func:`deposit`; returns (centres, axes) of the rods placed."""
    np.random.seed(seed)
    centres = np.zeros((n_max, 3))
    axes = np.zeros((n_max, 3))
    ends_p = np.zeros((n_max, 3))
    ends_q = np.zeros((n_max, 3))
    n = 0
    fails = 0
    tol = 1e-4 * a
    while n < n_max and fails < max_fail:
        best_z = 1e300
        best_c = np.zeros(3)
        best_u = np.zeros(3)
        for _trial in range(trials):
            cos_t = np.random.random() ** tilt
            phi = 2.0 * math.pi * np.random.random()
            sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
            u = np.array([sin_t * math.cos(phi), sin_t * math.sin(phi), cos_t])
            # lateral position such that both capsule ends fit inside the wall
            half_xy = h_caps * sin_t
            rmax = radius - a - half_xy
            if rmax < 0.0:
                continue
            rr = rmax * math.sqrt(np.random.random())
            ang = 2.0 * math.pi * np.random.random()
            c = np.array([rr * math.cos(ang), rr * math.sin(ang), 0.0])
            # start above everything that could be under it
            z = height + 2.0 * (h_caps + a)
            for j in range(n):
                top = max(ends_p[j, 2], ends_q[j, 2]) + a + h_caps * cos_t + a + 1e-9
                if top > z:
                    z = top
            # conservative advancement down to the first contact: steps of the
            # free gap, at least a/8 (grazing passes), bisection on overlap
            z_free = z
            gap = 0.0
            for _it in range(10000):
                gap = _gap(c, u, z, h_body, h_caps, a, flat, ends_p, ends_q, n)
                if gap < 0.0:
                    lo, hi = z, z_free
                    for _b in range(40):
                        mid = 0.5 * (lo + hi)
                        if _gap(c, u, mid, h_body, h_caps, a, flat, ends_p, ends_q, n) < 0.0:
                            lo = mid
                        else:
                            hi = mid
                    z = hi
                    gap = 0.0
                    break
                if gap < tol:
                    break
                z_free = z
                z -= max(gap, 0.125 * a)
            c[2] = z
            top = z + h_body * u[2] + (a * sin_t if flat else a)
            if top > height:
                continue
            if z < best_z:
                best_z = z
                best_c[:] = c
                best_u[:] = u
        if best_z == 1e300:
            fails += 1
            continue
        fails = 0
        centres[n] = best_c
        axes[n] = best_u
        ends_p[n] = best_c - h_caps * best_u
        ends_q[n] = best_c + h_caps * best_u
        n += 1
    return centres[:n].copy(), axes[:n].copy()


def deposit(*, alpha: float, diameter: float, radius: float, height: float, n: int | None = None,
            shape: str = "cylinder", trials: int = 8, tilt: float = 1.0, seed: int = 0,
            max_fail: int = 50) -> RodTable:
    """Drop rods one by one into a cylinder until `n` are in or no more fit.

    Parameters
    ----------
    alpha : float
        Aspect ratio ``L / D`` (1 with ``shape='spherocylinder'`` gives spheres).
    diameter : float
        Rod diameter ``D`` (the table's length unit, mm).
    radius, height : float
        Container inner radius and height; no rod reaches above `height`.
    n : int, optional
        Number of rods wanted (default: fill until `max_fail` rods in a row
        find no place).
    shape : {'cylinder', 'spherocylinder'}
    trials : int
        Random drops per rod; the one that lands lowest is kept (more trials:
        denser, more horizontal packings).
    tilt : float
        Trial orientations have ``cos(theta) = U**tilt`` (U uniform): 1 is
        isotropic, larger is more horizontal.
    seed : int

    Returns
    -------
    RodTable
        ``source='synthetic'``, metadata ``placement: deposition``, ``seed``,
        ``alpha`` and ``phi``.
    """
    if shape not in ("cylinder", "spherocylinder"):
        raise InputError(f"shape: {shape!r} is not 'cylinder' or 'spherocylinder'")
    for name, v in (("alpha", alpha), ("diameter", diameter), ("radius", radius), ("height", height)):
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"{name}: must be a positive number, got {v!r}")
    if shape == "spherocylinder" and alpha < 1:
        raise InputError(f"alpha: a spherocylinder has alpha >= 1, got {alpha!r}")
    length = alpha * diameter
    a = 0.5 * diameter
    flat = shape == "cylinder"
    h_body = 0.5 * length if flat else 0.5 * length - a
    h_caps = 0.5 * length if flat else h_body
    if 2 * a > 2 * radius or (length if flat else 2 * a) > height + 2 * radius:
        raise InputError(f"rods of length {length} and diameter {diameter} do not fit the container")
    n_max = int(n) if n is not None else int(3 * math.pi * radius**2 * height / (math.pi * a * a * length)) + 1
    centres, axes = _deposit(n_max, float(radius), float(height), a, h_body, h_caps, flat,
                             int(trials), float(tilt), int(max_fail), int(seed))
    if len(centres) == 0:
        raise InputError("deposit: no rod fits in the container")
    table = RodTable(centers=centres, axes=axes, lengths=np.full(len(centres), length),
                     diameters=np.full(len(centres), float(diameter)), shape=shape,
                     container_radius=radius, container_height=height, source="synthetic",
                     meta={"placement": "deposition", "seed": int(seed), "alpha": float(alpha)})
    return table.with_meta(phi=table.packing_fraction())
