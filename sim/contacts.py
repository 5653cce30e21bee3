"""Contact network of a packing: the rigid core and its contact number.

A frictionless body with ``f`` degrees of freedom (3 for a sphere, 5 for a
spherocylinder) held by fewer than ``f + 1`` unilateral contacts can move
without closing any of them at first order (``f`` contact normals cannot
positively span R^f), so it carries no load: it is a rattler. Removing the
rattlers can leave their partners with too few contacts in turn; what is left
after removing them repeatedly is the rigid core (the ``(f + 1)``-core of the
contact graph, walls counted as contacts). Jammed packings report the
contact number of the core, without the rattlers, as the jamming literature
does; an empty core says the "jammed" state has no first-order-rigid backbone.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from scipy.optimize import nnls

from .geometry import closest_approach

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["rigid_core", "balanced_core"]


def rigid_core(pi: ArrayLike, pj: ArrayLike, n: int, *, need: int,
               walls: ArrayLike | None = None) -> tuple[np.ndarray, float]:
    """Rods left after repeatedly removing every rod with fewer than `need` contacts.

    Parameters
    ----------
    pi, pj : (M,) array_like of int
        The contacting pairs (each pair once).
    n : int
        Number of rods.
    need : int
        Contacts a rod needs to stay (degrees of freedom + 1).
    walls : (n,) array_like of int, optional
        Wall contacts of each rod (they never go away).

    Returns
    -------
    core : (n,) ndarray of bool
        Membership of the rigid core.
    z_core : float
        Mean contacts per core rod, counting only contacts with the core and
        the walls (NaN for an empty core).

    Raises
    ------
    ValueError
        If `pi` and `pj` differ in shape or `walls` is not of length `n`.
    """
    pi = np.asarray(pi, dtype=np.int64)
    pj = np.asarray(pj, dtype=np.int64)
    w = np.zeros(n, dtype=np.int64) if walls is None else np.asarray(walls, dtype=np.int64)
    if pi.shape != pj.shape or w.shape != (n,):
        raise ValueError(f"rigid_core: pi {pi.shape}, pj {pj.shape} and walls {w.shape} do not match n = {n}")
    core = np.ones(n, dtype=bool)
    while True:
        keep = core[pi] & core[pj]
        z = np.bincount(pi[keep], minlength=n) + np.bincount(pj[keep], minlength=n) + w
        stay = core & (z >= need)
        if np.array_equal(stay, core):
            break
        core = stay
    return core, (float(z[core].mean()) if core.any() else float("nan"))


@njit(cache=True)
def _witnesses(x, u, h, sigma, pi, pj, shift, npairs, walls, R, H):
    """Contact points of every touching pair and every wall contact.

    A pair (listed k) has its closest approach, and every endpoint of one
    axis that lies within `sigma` of the other axis, as contact points: two
    nearly parallel rods side by side touch along a line, whose force may act
    anywhere on it (the harmonic energy has a kink there, and its
    subgradient spans those points).

    Returns
    -------
    rows : (M, 7) ndarray
        ``(i, j, s, t, k, closest, force)``: rods (``j = -1`` for a wall), the
        parameters of the point on each axis, the pair's list index, 1 for
        the closest approach (or a wall contact), and the magnitude of the
        contact's force in the state, ``-dE/dd`` (``(1 - d/sigma) / sigma``
        for a pair, ``(1 - w/a) / a`` for a wall; 0 on the other points of a
        line contact, which carry the same force).
    normals : (M, 3) ndarray
        Unit normal from rod i towards j (for a wall: from the wall into the rod, negated).
    """
    m = 0
    cap = 5 * npairs + 6 * x.shape[0] + 1
    rows = np.empty((cap, 7))
    normals = np.empty((cap, 3))
    s2 = sigma * sigma
    a = 0.5 * sigma
    for k in range(npairs):
        i = pi[k]
        j = pj[k]
        rx = x[j, 0] + shift[k, 0] - x[i, 0]
        ry = x[j, 1] + shift[k, 1] - x[i, 1]
        rz = x[j, 2] + shift[k, 2] - x[i, 2]
        d2, s0, t0 = closest_approach(rx, ry, rz, u[i, 0], u[i, 1], u[i, 2], h, u[j, 0], u[j, 1], u[j, 2], h)
        if d2 >= s2:
            continue
        force = (1.0 - math.sqrt(d2) / sigma) / sigma
        for c in range(5):
            if c == 0:
                s, t = s0, t0
            elif c < 3:  # an end of i against the axis of j
                s = h if c == 1 else -h
                t = (s * u[i, 0] - rx) * u[j, 0] + (s * u[i, 1] - ry) * u[j, 1] + (s * u[i, 2] - rz) * u[j, 2]
                t = min(max(t, -h), h)
            else:  # an end of j against the axis of i
                t = h if c == 3 else -h
                s = (rx + t * u[j, 0]) * u[i, 0] + (ry + t * u[j, 1]) * u[i, 1] + (rz + t * u[j, 2]) * u[i, 2]
                s = min(max(s, -h), h)
            ex = rx + t * u[j, 0] - s * u[i, 0]
            ey = ry + t * u[j, 1] - s * u[i, 1]
            ez = rz + t * u[j, 2] - s * u[i, 2]
            d = math.sqrt(ex * ex + ey * ey + ez * ez)
            if d >= sigma or d == 0.0:
                continue
            rows[m, 0], rows[m, 1], rows[m, 2], rows[m, 3], rows[m, 4] = i, j, s, t, k
            rows[m, 5] = 1.0 if c == 0 else 0.0
            rows[m, 6] = force if c == 0 else 0.0
            normals[m, 0], normals[m, 1], normals[m, 2] = ex / d, ey / d, ez / d
            m += 1
    if walls:
        ends = 2 if h > 0.0 else 1
        for i in range(x.shape[0]):
            for e in range(ends):
                s = h if e == 0 else -h
                px = x[i, 0] + s * u[i, 0]
                py = x[i, 1] + s * u[i, 1]
                pz = x[i, 2] + s * u[i, 2]
                rho = math.sqrt(px * px + py * py)
                for wall in range(3):
                    if wall == 0:
                        gap, nx, ny, nz = R - rho, px / max(rho, 1e-300), py / max(rho, 1e-300), 0.0
                        hit = gap < a and rho > 0.0
                    elif wall == 1:
                        gap, nx, ny, nz = pz, 0.0, 0.0, -1.0
                        hit = gap < a
                    else:
                        gap, nx, ny, nz = H - pz, 0.0, 0.0, 1.0
                        hit = gap < a
                    if hit:
                        rows[m, 0], rows[m, 1], rows[m, 2], rows[m, 3], rows[m, 4], rows[m, 5] = i, -1, s, 0, -1, 1
                        rows[m, 6] = (1.0 - gap / a) / a
                        normals[m, 0], normals[m, 1], normals[m, 2] = nx, ny, nz
                        m += 1
    return rows[:m], normals[:m]


def _wrenches(u, rod, s, force, lever):
    """Generalised forces of contact forces `force` at axis parameters `s` on rods `rod`.

    The force, and the torque turned into the force on the rotational
    coordinates (the tangent part of ``s force``, over the lever arm), as the
    minimiser sees them; forces only for spheres (``lever`` None).
    """
    if lever is None:
        return force
    ur = u[rod]
    g = s[:, None] * force
    g -= np.einsum("ij,ij->i", g, ur)[:, None] * ur
    return np.hstack([force, g / lever])


def balanced_core(x: np.ndarray, u: np.ndarray, h: float, sigma: float, pairs: tuple, *,
                  walls: tuple[float, float] | None = None, lever: float | None = None,
                  tol: float = 1e-2) -> tuple[np.ndarray, float]:
    """Rods that compressive contacts with each other and the walls can hold in force and torque balance.

    A rod carries load only if non-negative contact forces on its contacts can
    balance it: zero lies near the convex hull of its unit contact wrenches
    (non-negative least squares). The test is made at the state's own force
    scale: a rod is balanced when forces summing to its load (the forces of
    its contacts in the state) leave a net force below `tol` of the mean load
    of a rod, and a rod whose load is below `tol` of that mean is a rattler
    (its forces are at the level of the residual forces of a relaxed state).
    Rods that cannot be balanced are rattlers; removing them can leave their
    partners unbalanced in turn, and what is left after removing them again
    and again is the core. Unlike counting contacts (:func:`rigid_core`),
    this holds for hypostatic packings, where rods are held with fewer
    contacts than degrees of freedom plus one (near spheres, whose torques
    vanish).

    Parameters
    ----------
    x, u : (N, 3) ndarray
        Centres and unit axes.
    h, sigma : float
        Axis half length (0 for spheres) and diameter.
    pairs : tuple
        The neighbour list ``(pi, pj, shift, npairs)``.
    walls : tuple, optional
        ``(R, H)`` of a cylinder whose side wall, floor and lid act.
    lever : float, optional
        Lever arm of the rotational coordinates (:func:`sim.energy.lever_arm`);
        None for spheres (forces only).
    tol : float, optional
        Largest net force and smallest load of a balanced rod, over the mean
        load of a rod with contacts.

    Returns
    -------
    core : (N,) ndarray of bool
        Membership of the core.
    z_core : float
        Mean contacts per core rod (a touching pair counts once, a wall once
        per axis end, as :func:`sim.energy.rod_energy` counts them), counting
        only contacts with the core and the walls; NaN for an empty core.
    """
    n = x.shape[0]
    pi, pj, shift, npairs = pairs
    R, H = (0.0, 0.0) if walls is None else walls
    rows, normals = _witnesses(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(u, dtype=np.float64),
                               float(h), float(sigma), pi, pj, shift, int(npairs), walls is not None,
                               float(R), float(H))
    i, j, s, t = rows[:, 0].astype(np.int64), rows[:, 1].astype(np.int64), rows[:, 2], rows[:, 3]
    wall = j < 0
    # the force of a contact pushes rod i away from j (or from the wall), and j the other way
    rod = np.concatenate([i, j[~wall]])
    param = np.concatenate([s, t[~wall]])
    w = _wrenches(u, rod, param, np.concatenate([-normals, normals[~wall]]), lever)
    other = np.concatenate([np.where(wall, -1, j), i[~wall]])
    closest = np.concatenate([rows[:, 5], rows[~wall, 5]]) > 0
    force = np.concatenate([rows[:, 6], rows[~wall, 6]])
    load = np.bincount(rod, weights=force, minlength=n)
    # the state's force scale: the mean load of a rod with contacts
    resolution = tol * float(load[load > 0].mean()) if np.any(load > 0) else math.inf
    order = np.argsort(rod, kind="stable")
    bounds = np.searchsorted(rod[order], np.arange(n + 1))
    core = np.ones(n, dtype=bool)
    while True:
        stay = core.copy()
        for r in np.flatnonzero(core):
            sel = order[bounds[r]:bounds[r + 1]]
            sel = sel[(other[sel] < 0) | core[np.maximum(other[sel], 0)]]
            held = float(force[sel].sum())
            stay[r] = held >= resolution and _hull_distance(w[sel]) * held <= resolution
        if np.array_equal(stay, core):
            break
        core = stay
    counted = closest & core[rod] & ((other < 0) | core[np.maximum(other, 0)])
    z = np.bincount(rod[counted], minlength=n)
    return core, (float(z[core].mean()) if core.any() else float("nan"))


def _hull_distance(w):
    """Distance of zero from the convex hull of the rows of `w` (non-negative least squares; weights summing to 1)."""
    a = np.vstack([w.T, np.ones(len(w))])
    b = np.zeros(a.shape[0])
    b[-1] = 1.0
    return nnls(a, b)[1]
