"""Minimiser loops compiled whole with Numba (no Python call per iteration).

:func:`fire_loop` is the FIRE minimiser of :func:`sim.minimise.fire_py`,
and :func:`cg_loop` the conjugate gradients of :func:`sim.minimise.cg_py`
(with its line search), each with the energy, the neighbour-list check and
rebuild, and the stopping rules inside one compiled function;
:mod:`sim.minimise` wraps them. The arithmetic is the Python loops', up to
the order of summation of dot products (sums run over rods in index order,
so a run is deterministic).

Status codes returned: 0 'zero', 1 'converged', 2 'stalled', 3 'jammed',
4 'max_iter' (:data:`STATUS`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .energy import lever_arm, rod_energy, sphere_energy
from .neighbours import build_pairs, max_tip_displacement

__all__ = ["STATUS", "fire_loop", "cg_loop"]

STATUS = ("zero", "converged", "stalled", "jammed", "max_iter")
_EPS = np.finfo(np.float64).eps


@njit(cache=True)
def _dot(a, b):
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i, 0] * b[i, 0] + a[i, 1] * b[i, 1] + a[i, 2] * b[i, 2]
    return s


@njit(cache=True)
def _max_row_norm(a):
    m = 0.0
    for i in range(a.shape[0]):
        v = a[i, 0] * a[i, 0] + a[i, 1] * a[i, 1] + a[i, 2] * a[i, 2]
        if v > m:
            m = v
    return math.sqrt(m)


@njit(cache=True)
def _retract(u, p, step, lever):
    """u <- normalise(u + step / lever * p), in place."""
    f = step / lever
    for i in range(u.shape[0]):
        vx = u[i, 0] + f * p[i, 0]
        vy = u[i, 1] + f * p[i, 1]
        vz = u[i, 2] + f * p[i, 2]
        nrm = math.sqrt(vx * vx + vy * vy + vz * vz)
        u[i, 0] = vx / nrm
        u[i, 1] = vy / nrm
        u[i, 2] = vz / nrm


@njit(cache=True)
def _tangent(p, u):
    """p <- p - (p . u) u per row, in place."""
    for i in range(p.shape[0]):
        d = p[i, 0] * u[i, 0] + p[i, 1] * u[i, 1] + p[i, 2] * u[i, 2]
        p[i, 0] -= d * u[i, 0]
        p[i, 1] -= d * u[i, 1]
        p[i, 2] -= d * u[i, 2]


@njit(cache=True)
def _noise(x, gx, gq, rot, length, lever):
    """Rounding level of the energy (as :func:`sim.minimise._noise`)."""
    scale = length
    sx = 0.0
    sq = 0.0
    for i in range(x.shape[0]):
        for c in range(3):
            ax = abs(x[i, c])
            if ax > scale:
                scale = ax
            sx += abs(gx[i, c])
            if rot:
                sq += abs(gq[i, c])
    return 4.0 * _EPS * (sx * scale + sq * lever)


@njit(cache=True)
def _forces_small(gx, gq, rot, sigma, e, n, f_abs, f_rel):
    ftol = max(f_abs, f_rel * math.sqrt(2.0 * max(e, 0.0) / n))
    fmax = sigma * _max_row_norm(gx)
    if rot:
        fmax = max(fmax, sigma * _max_row_norm(gq))
    return fmax < ftol


@njit(cache=True)
def _stalled(hist, k, e_rel, e_limit, e_stop, jam_test, noise, n):
    """:func:`sim.minimise._stalled` on ``hist[:k]``: -1 (go on), 1, 2 or 3."""
    window = 50
    if k <= 2 * window:
        return -1
    e = hist[k - 1]
    d1 = hist[k - 2 * window - 1] - hist[k - window - 1]
    d2 = hist[k - window - 1] - e
    if d2 <= max(window * e_rel * e, 10.0 * noise):
        return 2
    if d1 > d2 > 0:
        rest = d2 * d2 / (d1 - d2)
        if rest <= e_limit * e and (not jam_test or k >= 20 * window):
            return 1
        if (jam_test and e_stop > 0 and k >= 100 * window and d2 < 1e-3 * e
                and e - rest > 1e3 * e_stop * n):
            return 3
    return -1


@njit(cache=True)
def _levelled_off(it, max_iter, piece, hist, k, e):
    """Past `max_iter`, at a check every `piece` iterations: True (stop) if E did not halve since the last."""
    return it > max_iter and (it - 1 - max_iter) % piece == 0 and k > piece and e > 0.5 * hist[k - 1 - piece]


@njit(cache=True)
def _energy(x, u, h, sigma, sphere, walls, R, H, pi, pj, shift, npairs, gx, gq, contacts):
    if sphere:
        e, _ = sphere_energy(x, sigma, pi, pj, shift, npairs, walls, R, H, gx, contacts)
        return e
    e, _ = rod_energy(x, u, h, sigma, pi, pj, shift, npairs, walls, R, H, gx, gq, contacts)
    return e


@njit(cache=True)
def _rebuild(x, u, h, sigma, skin_fraction, periodic, lo, ext, pi, pj, shift):
    """Wrap `x` (periodic) and rebuild the pair list; returns the (possibly new) buffers."""
    n = x.shape[0]
    if periodic:
        for i in range(n):
            for c in range(3):
                v = (x[i, c] - lo[c]) % ext[c]
                x[i, c] = v + lo[c]
    cut = sigma + skin_fraction * sigma
    m = build_pairs(x, u, h, cut, periodic, lo, ext, pi, pj, shift)
    while m > pi.shape[0]:
        cap = int(m * 1.3) + 16
        pi = np.empty(cap, dtype=np.int64)
        pj = np.empty(cap, dtype=np.int64)
        shift = np.empty((cap, 3))
        m = build_pairs(x, u, h, cut, periodic, lo, ext, pi, pj, shift)
    return pi, pj, shift, m


@njit(cache=True)
def _check_list(x, u, h, sigma, skin_fraction, periodic, lo, ext, pi, pj, shift, npairs, ref_x, ref_u,
                ref_h, ref_sigma):
    """Rebuild the list if a tip has moved half the skin since (`ref_x`, `ref_u`) (updated in place).

    Returns the list, the new reference ``h`` and ``sigma``, and 1 if rebuilt else 0.
    """
    skin = skin_fraction * ref_sigma
    if 2.0 * max_tip_displacement(x, u, h, ref_x, ref_u, ref_h) + max(sigma - ref_sigma, 0.0) < skin:
        return pi, pj, shift, npairs, ref_h, ref_sigma, 0
    pi, pj, shift, npairs = _rebuild(x, u, h, sigma, skin_fraction, periodic, lo, ext, pi, pj, shift)
    ref_x[:] = x
    ref_u[:] = u
    return pi, pj, shift, npairs, h, sigma, 1


@njit(cache=True)
def _buffers(n, max_iter, extend):
    """Gradients, contacts and the energy history of a loop, its total budget and check interval."""
    total = max_iter * (1 + extend)
    return (np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, dtype=np.int64), np.empty(total + 1), total,
            max(max_iter // 4, 1))


@njit(cache=True)
def _evaluate(x, u, h, sigma, sphere, walls, R, H, periodic, lo, ext, skin_fraction, pi, pj, shift, npairs,
              ref_x, ref_u, ref_h, ref_sigma, gx, gq, contacts):
    """Check (and rebuild) the list, then E and its gradients into `gx`, `gq`; returns E, the list, rebuilt."""
    pi, pj, shift, npairs, ref_h, ref_sigma, b = _check_list(
        x, u, h, sigma, skin_fraction, periodic, lo, ext, pi, pj, shift, npairs, ref_x, ref_u, ref_h, ref_sigma)
    e = _energy(x, u, h, sigma, sphere, walls, R, H, pi, pj, shift, npairs, gx, gq, contacts)
    return e, pi, pj, shift, npairs, ref_h, ref_sigma, b


@njit(cache=True)
def fire_loop(x: np.ndarray, u: np.ndarray, h: float, sigma: float, length: float, sphere: bool, rot: bool,
              walls: bool, R: float, H: float, periodic: bool, lo: np.ndarray, ext: np.ndarray,
              skin_fraction: float, pi: np.ndarray, pj: np.ndarray, shift: np.ndarray, npairs: int,
              ref_x: np.ndarray, ref_u: np.ndarray, ref_h: float, ref_sigma: float,
              e_stop: float, e_rel: float, f_rel: float, f_abs: float, e_limit: float, max_iter: int,
              jam_test: bool, dt0: float, dt_max: float, extend: int = 0) -> tuple:
    """FIRE from (`x`, `u`) in place; see :func:`sim.minimise.fire`.

    At ``max_iter`` a run whose energy fell by more than half over the last
    ``max_iter / 4`` iterations goes on, checked again every ``max_iter / 4``
    iterations, up to ``extend * max_iter`` more (:func:`sim.minimise.minimise`).

    The neighbour list (`pi`, `pj`, `shift`, `npairs`, built at `ref_x`,
    `ref_u`, `ref_h`, `ref_sigma`) is checked at every evaluation and rebuilt
    (reference updated in place) when a tip has moved half the skin.

    Parameters
    ----------
    x, u : (N, 3) ndarray of float64
        Centres and unit axes, updated in place.
    h, sigma : float
        Axis half length and diameter (length units of the scene).
    length : float
        Length scale of the positions for the rounding level of the energy.
    sphere : bool
        Whether the sphere kernel (:func:`sim.energy.sphere_energy`) is used.
    rot : bool
        Whether the axes turn (rotational degrees of freedom).
    walls : bool
        Whether the cylinder walls (radius `R`, floor at 0, lid at `H`) act.
    R, H : float
        Cylinder radius and height.
    periodic : bool
        Whether the box is periodic (centres wrapped at each rebuild).
    lo, ext : (3,) ndarray
        Lower corner and extent of the periodic box.
    skin_fraction : float
        Neighbour-list skin as a fraction of the diameter.
    pi, pj : (M,) int64 ndarray
        Neighbour list (buffers; replaced when they grow).
    shift : (M, 3) ndarray
        Periodic image shift of each listed pair.
    npairs : int
        Number of listed pairs in use.
    ref_x, ref_u : (N, 3) ndarray
        Centres and axes at which the list was built (updated in place).
    ref_h, ref_sigma : float
        Half length and diameter at which the list was built.
    e_stop, e_rel, f_rel, f_abs, e_limit : float
        Stopping rules (:class:`sim.minimise.Tolerances`).
    max_iter : int
        Iterations before the ``'max_iter'`` status (or before extending).
    jam_test : bool
        Whether the ``'jammed'`` status is tested for.
    dt0, dt_max : float
        First and largest time step.
    extend : int, optional
        Most extra iterations, in units of `max_iter`.

    Returns
    -------
    status : int
        Index into :data:`STATUS`.
    iterations, evaluations : int
        Iterations run and energy evaluations made.
    E : float
        Final energy.
    builds : int
        Neighbour-list rebuilds.
    pi, pj, shift, npairs
        The neighbour list at the end.
    ref_h, ref_sigma : float
        Half length and diameter at which that list was built.
    """
    n = x.shape[0]
    a = 0.5 * sigma
    lever = lever_arm(h, sigma)
    n_min, f_inc, f_dec, a_start, f_a = 5, 1.1, 0.5, 0.1, 0.99
    gx, gq, contacts, hist, total, piece = _buffers(n, max_iter, extend)
    vx = np.zeros((n, 3))
    vq = np.zeros((n, 3))
    k = 0
    evals = 0
    builds = 0

    e, pi, pj, shift, npairs, ref_h, ref_sigma, b = _evaluate(
        x, u, h, sigma, sphere, walls, R, H, periodic, lo, ext, skin_fraction, pi, pj, shift, npairs,
        ref_x, ref_u, ref_h, ref_sigma, gx, gq, contacts)
    builds += b
    evals += 1

    dt = dt0
    alpha = a_start
    n_pos = 0
    status = 4
    it = 0
    e_old = e
    for it in range(1, total + 1):
        if _levelled_off(it, max_iter, piece, hist, k, e):
            it -= 1  # out of time and levelling off: stop here (max_iter)
            break
        if e / n < e_stop or e == 0.0:
            status = 0
            break
        # forces are -gx, -gq
        power = -_dot(gx, vx)
        if rot:
            power -= _dot(gq, vq)
        if power > 0:
            n_pos += 1
            if n_pos > n_min:
                dt = min(dt * f_inc, dt_max)
                alpha *= f_a
        else:
            n_pos = 0
            dt *= f_dec
            alpha = a_start
            for i in range(n):
                for c in range(3):
                    x[i, c] -= 0.5 * dt * vx[i, c]
            if rot:
                _retract(u, vq, -0.5 * dt, lever)
                vq[:] = 0.0
            vx[:] = 0.0
        for i in range(n):
            for c in range(3):
                vx[i, c] -= dt * gx[i, c]
        if rot:
            for i in range(n):
                for c in range(3):
                    vq[i, c] -= dt * gq[i, c]
        v2 = _dot(vx, vx)
        f2 = _dot(gx, gx)
        if rot:
            v2 += _dot(vq, vq)
            f2 += _dot(gq, gq)
        vnorm = math.sqrt(v2)
        fnorm = math.sqrt(f2)
        if fnorm > 0:
            mix = alpha * vnorm / fnorm
            for i in range(n):
                for c in range(3):
                    vx[i, c] = (1 - alpha) * vx[i, c] - mix * gx[i, c]
            if rot:
                for i in range(n):
                    for c in range(3):
                        vq[i, c] = (1 - alpha) * vq[i, c] - mix * gq[i, c]
        vmax = _max_row_norm(vx)
        if rot:
            vmax = max(vmax, _max_row_norm(vq))
        step = dt
        if vmax * dt > a:
            step = a / vmax
        for i in range(n):
            for c in range(3):
                x[i, c] += step * vx[i, c]
        if rot:
            _retract(u, vq, step, lever)
            _tangent(vq, u)
        e, pi, pj, shift, npairs, ref_h, ref_sigma, b = _evaluate(
            x, u, h, sigma, sphere, walls, R, H, periodic, lo, ext, skin_fraction, pi, pj, shift, npairs,
            ref_x, ref_u, ref_h, ref_sigma, gx, gq, contacts)
        builds += b
        evals += 1
        if e / n < e_stop or e == 0.0:
            status = 0
            break
        if abs(e_old - e) <= e_rel * e and _forces_small(gx, gq, rot, sigma, e, n, f_abs, f_rel):
            status = 1
            break
        e_old = e
        hist[k] = e
        k += 1
        noise = _noise(x, gx, gq, rot, length, lever) + 1e-14 * e
        stop = _stalled(hist, k, e_rel, e_limit, e_stop, jam_test, noise, n)
        if stop >= 0:
            status = stop
            break
    return status, it, evals, e, builds, pi, pj, shift, npairs, ref_h, ref_sigma


# ---------------------------------------------------------------- CG
# Line search constants: sufficient decrease, curvature (weak Wolfe) and the
# evaluations allowed per line search (as :func:`sim.minimise._line_search`).
_C1 = 1e-4
_C2 = 0.1
_MAX_EVAL = 40


@njit(cache=True)
def _probe(a, x0, u0, px, pq, h, sigma, sphere, rot, walls, R, H, periodic, lo, ext, skin_fraction,
           pi, pj, shift, npairs, ref_x, ref_u, ref_h, ref_sigma, xt, ut, gx, gq, contacts):
    """E and dE/da at ``x0 + a px`` (axes retracted along `pq`), into (`xt`, `ut`, `gx`, `gq`).

    As :meth:`sim.minimise._Line.at`; the neighbour list is checked (and
    rebuilt) as in :func:`_evaluate`. Returns ``(e, d, list..., rebuilt)``.
    """
    n = x0.shape[0]
    for i in range(n):
        for c in range(3):
            xt[i, c] = x0[i, c] + a * px[i, c]
    dq = 0.0
    if rot:
        f = a / lever_arm(h, sigma)
        for i in range(n):
            vx = u0[i, 0] + f * pq[i, 0]
            vy = u0[i, 1] + f * pq[i, 1]
            vz = u0[i, 2] + f * pq[i, 2]
            nrm = math.sqrt(vx * vx + vy * vy + vz * vz)
            ut[i, 0] = vx / nrm
            ut[i, 1] = vy / nrm
            ut[i, 2] = vz / nrm
    else:
        ut[:] = u0
    e, pi, pj, shift, npairs, ref_h, ref_sigma, b = _evaluate(
        xt, ut, h, sigma, sphere, walls, R, H, periodic, lo, ext, skin_fraction, pi, pj, shift, npairs,
        ref_x, ref_u, ref_h, ref_sigma, gx, gq, contacts)
    d = _dot(gx, px)
    if rot:
        f = a / lever_arm(h, sigma)
        for i in range(n):
            vx = u0[i, 0] + f * pq[i, 0]
            vy = u0[i, 1] + f * pq[i, 1]
            vz = u0[i, 2] + f * pq[i, 2]
            nrm = math.sqrt(vx * vx + vy * vy + vz * vz)
            dq += (gq[i, 0] * pq[i, 0] + gq[i, 1] * pq[i, 1] + gq[i, 2] * pq[i, 2]) / nrm
    return e + 0.0, d + dq, pi, pj, shift, npairs, ref_h, ref_sigma, b


@njit(cache=True)
def _keep_best(e, a, e_max, have_best, best_e, best_a, xt, ut, gxt, gqt, xb, ub, gxb, gqb):
    """Keep the probe (`xt` ... into `xb` ...) if its energy is the lowest so far and at most `e_max`."""
    if e <= e_max and (not have_best or e < best_e):
        xb[:] = xt
        ub[:] = ut
        gxb[:] = gxt
        gqb[:] = gqt
        return True, e, a
    return have_best, best_e, best_a


@njit(cache=True)
def _zoom(x, u, px, pq, e0, d0, noise, bracket, budget, geo, nl, ref_x, ref_u, work, best):
    """Narrow a bracket to a step with sufficient decrease and weak Wolfe curvature.

    The zoom of :func:`sim.minimise._line_search`: a safeguarded secant on
    the derivative, a bisection when the bracket did not halve in two steps
    (a kink), at most `budget` probes (:func:`_probe`, the lowest kept by
    :func:`_keep_best`).

    Parameters
    ----------
    x, u, px, pq : (N, 3) ndarray
        Start of the line and its direction.
    e0, d0, noise : float
        Energy and slope at the start, rounding level of the energy.
    bracket : tuple
        ``(lo, e_lo, d_lo, hi, d_hi)``: the end with the lower energy, its
        energy and derivative, the other end and its derivative.
    budget : int
        Probes allowed.
    geo, nl, ref_x, ref_u, work, best :
        As :func:`_line_search`; `best` is ``(have_best, best_e, best_a)``.

    Returns
    -------
    tuple
        ``(found, e, a, nl, evaluations, builds, best)``: ``found`` is 1 for
        a step that satisfies both conditions (energy ``e``, step ``a``),
        else 0.
    """
    z_lo, z_elo, z_dlo, z_hi, z_dhi = bracket
    have_best, best_e, best_a = best
    h, sigma, sphere, rot, walls, R, H, periodic, lo, ext, skin_fraction = geo
    pi, pj, shift, npairs, ref_h, ref_sigma = nl
    xt, ut, gxt, gqt, xb, ub, gxb, gqb, contacts = work
    evals = 0
    builds = 0
    w2 = abs(z_hi - z_lo)
    w1 = w2
    for _ in range(budget):
        width = z_hi - z_lo
        if abs(width) <= 1e-14 * max(abs(z_lo), abs(z_hi)):
            break
        if abs(width) > 0.5 * w2:
            a = z_lo + 0.5 * width
        else:
            if z_dhi != z_dlo:
                a = z_lo - z_dlo * width / (z_dhi - z_dlo)
            else:
                a = z_lo + 0.5 * width
            lo_a = min(z_lo + 0.1 * width, z_hi - 0.1 * width)
            hi_a = max(z_lo + 0.1 * width, z_hi - 0.1 * width)
            a = min(max(a, lo_a), hi_a)
        et, dt_, pi, pj, shift, npairs, ref_h, ref_sigma, b = _probe(
            a, x, u, px, pq, h, sigma, sphere, rot, walls, R, H, periodic, lo, ext, skin_fraction,
            pi, pj, shift, npairs, ref_x, ref_u, ref_h, ref_sigma, xt, ut, gxt, gqt, contacts)
        have_best, best_e, best_a = _keep_best(et, a, e0 + noise, have_best, best_e, best_a,
                                               xt, ut, gxt, gqt, xb, ub, gxb, gqb)
        builds += b
        evals += 1
        if et > e0 + _C1 * a * d0 + noise or et > z_elo + noise:
            z_hi, z_dhi = a, dt_
        else:
            if dt_ >= _C2 * d0:
                nl = (pi, pj, shift, npairs, ref_h, ref_sigma)
                return 1, et, a, nl, evals, builds, (have_best, best_e, best_a)
            if dt_ * (z_hi - z_lo) >= 0:
                z_hi, z_dhi = z_lo, z_dlo
            z_lo, z_elo, z_dlo = a, et, dt_
        w2 = w1
        w1 = abs(z_hi - z_lo)
    nl = (pi, pj, shift, npairs, ref_h, ref_sigma)
    return 0, 0.0, 0.0, nl, evals, builds, (have_best, best_e, best_a)


@njit(cache=True)
def _line_search(x, u, px, pq, e0, d0, a1, a_max, noise, geo, nl, ref_x, ref_u, work):
    """Weak Wolfe line search along (`px`, `pq`) from (`x`, `u`); :func:`sim.minimise._line_search`.

    Steps grow from `a1` (extrapolating the derivative, 2x to 100x, up to
    `a_max`) until one satisfies both conditions or a minimum is bracketed,
    which :func:`_zoom` narrows; energies are compared up to `noise`.

    Parameters
    ----------
    x, u, px, pq : (N, 3) ndarray
        Start of the line and its direction (centres, tips).
    e0, d0 : float
        Energy and slope at the start (``d0 < 0``).
    a1, a_max : float
        First and largest step.
    noise : float
        Rounding level of the energy.
    geo : tuple
        ``(h, sigma, sphere, rot, walls, R, H, periodic, lo, ext, skin_fraction)``.
    nl : tuple
        Neighbour list ``(pi, pj, shift, npairs, ref_h, ref_sigma)`` built at
        (`ref_x`, `ref_u`), checked and rebuilt at every probe.
    work : tuple
        ``(xt, ut, gxt, gqt, xb, ub, gxb, gqb, contacts)``: the last probe
        and the lowest one (:func:`_cg_buffers`).

    Returns
    -------
    tuple
        ``(found, e, a, nl, evaluations, builds)``. ``found`` is 0 (no lower
        energy), 1 (the last probe, in ``work[:4]``) or 2 (the lowest probe,
        in ``work[4:8]``); ``e`` and ``a`` are its energy and step.
    """
    h, sigma, sphere, rot, walls, R, H, periodic, lo, ext, skin_fraction = geo
    pi, pj, shift, npairs, ref_h, ref_sigma = nl
    xt, ut, gxt, gqt, xb, ub, gxb, gqb, contacts = work
    have_best, best_e, best_a = False, 0.0, 0.0
    evals = 0
    builds = 0
    a_lo, e_lo, d_lo = 0.0, e0, d0
    a = min(a1, a_max)
    zoom = False
    bracket = (0.0, 0.0, 0.0, 0.0, 0.0)
    budget = 0
    for i in range(_MAX_EVAL):
        et, dt_, pi, pj, shift, npairs, ref_h, ref_sigma, b = _probe(
            a, x, u, px, pq, h, sigma, sphere, rot, walls, R, H, periodic, lo, ext, skin_fraction,
            pi, pj, shift, npairs, ref_x, ref_u, ref_h, ref_sigma, xt, ut, gxt, gqt, contacts)
        have_best, best_e, best_a = _keep_best(et, a, e0 + noise, have_best, best_e, best_a,
                                               xt, ut, gxt, gqt, xb, ub, gxb, gqb)
        builds += b
        evals += 1
        if et > e0 + _C1 * a * d0 + noise or (i > 0 and et > e_lo + noise):
            zoom, bracket, budget = True, (a_lo, e_lo, d_lo, a, dt_), _MAX_EVAL - i
            break
        if dt_ >= _C2 * d0:
            return 1, et, a, (pi, pj, shift, npairs, ref_h, ref_sigma), evals, builds
        if dt_ >= 0:
            zoom, bracket, budget = True, (a, et, dt_, a_lo, d_lo), _MAX_EVAL - i
            break
        if a >= a_max:
            return 1, et, a, (pi, pj, shift, npairs, ref_h, ref_sigma), evals, builds
        grow = a / (a - a_lo) * d_lo / (d_lo - dt_) if dt_ > d_lo else 100.0
        a_lo, e_lo, d_lo = a, et, dt_
        a = min(a * min(max(grow, 2.0), 100.0), a_max)
    nl = (pi, pj, shift, npairs, ref_h, ref_sigma)
    if zoom:
        found, res_e, res_a, nl, ev, bu, best = _zoom(x, u, px, pq, e0, d0, noise, bracket, budget,
                                                      geo, nl, ref_x, ref_u, work, (have_best, best_e, best_a))
        evals += ev
        builds += bu
        if found:
            return found, res_e, res_a, nl, evals, builds
        have_best, best_e, best_a = best
    if have_best and best_a > 0:
        return 2, best_e, best_a, nl, evals, builds
    return 0, 0.0, 0.0, nl, evals, builds


@njit(cache=True)
def _cg_buffers(n, contacts):
    """Work arrays of the line search: ``(xt, ut, gxt, gqt, xb, ub, gxb, gqb, contacts)`` (probe, best probe)."""
    return (np.empty((n, 3)), np.empty((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)),
            np.empty((n, 3)), np.empty((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), contacts)


@njit(cache=True)
def _steepest(px, pq, gx, gq, rot):
    """Restart: the direction (`px`, `pq`) <- minus the gradient, in place."""
    px[:] = -gx
    if rot:
        pq[:] = -gq


@njit(cache=True)
def _descent(px, pq, gx, gq, rot, g2):
    """Slope along (`px`, `pq`), restarting from steepest descent where it is not downhill.

    Returns
    -------
    d0 : float
        Derivative of E along the direction (``-g2`` after a restart).
    pmax : float
        Largest row norm of the direction (0: nothing to move).
    """
    d0 = _dot(gx, px)
    if rot:
        d0 += _dot(gq, pq)
    if d0 >= 0.0:  # not a descent direction: restart
        _steepest(px, pq, gx, gq, rot)
        d0 = -g2
    pmax = _max_row_norm(px)
    if rot:
        pmax = max(pmax, _max_row_norm(pq))
    return d0, pmax


@njit(cache=True)
def _first_step(pmax, d0, max_step, sigma, have_prev, a_prev, d_prev):
    """First trial step and the largest step (no centre or tip moves more than `max_step`).

    Without a previous step, the one that moves the fastest centre or tip by
    0.1 diameter; else the last step times the last slope over this one.

    Returns
    -------
    a1, a_max : float
    """
    a_max = max_step / pmax
    if not have_prev:
        a1 = min(a_max, 0.1 * sigma / pmax)
    elif d0 != 0:
        a1 = min(a_max, a_prev * d_prev / d0)
    else:
        a1 = a_max
    return a1, a_max


@njit(cache=True)
def _accept(found, x, u, work):
    """Move (`x`, `u`) to the step the line search found (the best probe when ``found == 2``)."""
    xt, ut, gxt, gqt, xb, ub, gxb, gqb, _ = work
    if found == 2:
        xt[:] = xb
        ut[:] = ub
        gxt[:] = gxb
        gqt[:] = gqb
    x[:] = xt
    u[:] = ut


@njit(cache=True)
def _pr_sums(g, g_old):
    """``(g . (g - g_old), g . g)``, summed over rows in index order."""
    y = 0.0
    gg = 0.0
    for i in range(g.shape[0]):
        for c in range(3):
            y += g[i, c] * (g[i, c] - g_old[i, c])
            gg += g[i, c] * g[i, c]
    return y, gg


@njit(cache=True)
def _conjugate(p, g, beta):
    """p <- -g + beta p, in place."""
    for i in range(p.shape[0]):
        for c in range(3):
            p[i, c] = -g[i, c] + beta * p[i, c]


@njit(cache=True)
def _new_direction(u, gx, gq, gxt, gqt, px, pq, rot, g2, restart):
    """Polak-Ribiere+ update of (`px`, `pq`) at the new state, in place.

    The old gradient and direction are first carried to the new tangent
    planes of `u`; ``beta = max(0, g.(g - g_old) / g2)``, 0 with `restart`.
    The new gradient (`gxt`, `gqt`) is then copied into (`gx`, `gq`).

    Returns
    -------
    g2 : float
        Squared norm of the new gradient.
    """
    if rot:
        _tangent(gq, u)
        _tangent(pq, u)
    y, g2_new = _pr_sums(gxt, gx)
    if rot:
        yq, g2q = _pr_sums(gqt, gq)
        y += yq
        g2_new += g2q
    beta = max(0.0, y / g2) if g2 > 0 else 0.0
    if restart:
        beta = 0.0
    _conjugate(px, gxt, beta)
    if rot:
        _conjugate(pq, gqt, beta)
    gx[:] = gxt
    gq[:] = gqt
    return g2_new


@njit(cache=True)
def cg_loop(x: np.ndarray, u: np.ndarray, h: float, sigma: float, length: float, sphere: bool, rot: bool,
            walls: bool, R: float, H: float, periodic: bool, lo: np.ndarray, ext: np.ndarray,
            skin_fraction: float, pi: np.ndarray, pj: np.ndarray, shift: np.ndarray, npairs: int,
            ref_x: np.ndarray, ref_u: np.ndarray, ref_h: float, ref_sigma: float,
            e_stop: float, e_rel: float, f_rel: float, f_abs: float, e_limit: float, max_iter: int,
            jam_test: bool, max_step: float, extend: int = 0) -> tuple:
    """Polak-Ribiere+ CG from (`x`, `u`); the arithmetic of :func:`sim.minimise.cg_py`.

    The line search is :func:`sim.minimise._line_search` (weak Wolfe, secant
    with bisection across kinks, energies compared to their rounding).
    (`x`, `u`) are updated in place; the list is checked as in :func:`fire_loop`.

    Parameters
    ----------
    x, u : (N, 3) ndarray of float64
        Centres and unit axes, updated in place.
    h, sigma : float
        Axis half length and diameter (length units of the scene).
    length : float
        Length scale of the positions for the rounding level of the energy.
    sphere : bool
        Whether the sphere kernel (:func:`sim.energy.sphere_energy`) is used.
    rot : bool
        Whether the axes turn (rotational degrees of freedom).
    walls : bool
        Whether the cylinder walls (radius `R`, floor at 0, lid at `H`) act.
    R, H : float
        Cylinder radius and height.
    periodic : bool
        Whether the box is periodic (centres wrapped at each rebuild).
    lo, ext : (3,) ndarray
        Lower corner and extent of the periodic box.
    skin_fraction : float
        Neighbour-list skin as a fraction of the diameter.
    pi, pj : (M,) int64 ndarray
        Neighbour list (buffers; replaced when they grow).
    shift : (M, 3) ndarray
        Periodic image shift of each listed pair.
    npairs : int
        Number of listed pairs in use.
    ref_x, ref_u : (N, 3) ndarray
        Centres and axes at which the list was built (updated in place).
    ref_h, ref_sigma : float
        Half length and diameter at which the list was built.
    e_stop, e_rel, f_rel, f_abs, e_limit : float
        Stopping rules (:class:`sim.minimise.Tolerances`).
    max_iter : int
        Iterations before the ``'max_iter'`` status (or before extending).
    jam_test : bool
        Whether the ``'jammed'`` status is tested for.
    max_step : float
        Largest move of any rod tip in one line-search trial.
    extend : int, optional
        Most extra iterations, in units of `max_iter`.

    Returns
    -------
    status : int
        Index into :data:`STATUS`.
    iterations, evaluations : int
        Iterations run and energy evaluations made.
    E : float
        Final energy.
    builds : int
        Neighbour-list rebuilds.
    pi, pj, shift, npairs
        The neighbour list at the end.
    ref_h, ref_sigma : float
        Half length and diameter at which that list was built.
    """
    n = x.shape[0]
    lever = lever_arm(h, sigma)
    gx, gq, contacts, hist, total, piece = _buffers(n, max_iter, extend)
    work = _cg_buffers(n, contacts)
    geo = (h, sigma, sphere, rot, walls, R, H, periodic, lo, ext, skin_fraction)
    k = 0
    e, pi, pj, shift, npairs, ref_h, ref_sigma, builds = _evaluate(
        x, u, h, sigma, sphere, walls, R, H, periodic, lo, ext, skin_fraction, pi, pj, shift, npairs,
        ref_x, ref_u, ref_h, ref_sigma, gx, gq, contacts)
    nl = (pi, pj, shift, npairs, ref_h, ref_sigma)
    evals = 1
    px = -gx
    pq = -gq
    g2 = _dot(gx, gx)
    if rot:
        g2 += _dot(gq, gq)
    have_prev = False
    a_prev = 0.0
    d_prev = 0.0
    status = 4
    fails = 0
    it = 0
    for it in range(1, total + 1):
        if _levelled_off(it, max_iter, piece, hist, k, e):
            it -= 1
            break
        if e / n < e_stop or e == 0.0:
            status = 0
            break
        d0, pmax = _descent(px, pq, gx, gq, rot, g2)
        if pmax == 0.0:
            status = 1
            break
        a1, a_max = _first_step(pmax, d0, max_step, sigma, have_prev, a_prev, d_prev)
        noise = _noise(x, gx, gq, rot, length, lever) + 1e-14 * e
        found, res_e, res_a, nl, ev, bu = _line_search(x, u, px, pq, e, d0, a1, a_max, noise, geo, nl,
                                                       ref_x, ref_u, work)
        evals += ev
        builds += bu
        if found == 0:
            fails += 1
            if fails >= 2:
                status = 2
                break
            _steepest(px, pq, gx, gq, rot)
            have_prev = False
            continue
        fails = 0
        _accept(found, x, u, work)
        de = e - res_e
        have_prev, a_prev, d_prev = True, res_a, d0
        g2 = _new_direction(u, gx, gq, work[2], work[3], px, pq, rot, g2, it % (5 * n + 50) == 0)
        e = res_e
        if e / n < e_stop or e == 0.0:
            status = 0
            break
        if de <= e_rel * e and _forces_small(gx, gq, rot, sigma, e, n, f_abs, f_rel):
            status = 1
            break
        hist[k] = e
        k += 1
        stop = _stalled(hist, k, e_rel, e_limit, e_stop, jam_test, noise, n)
        if stop >= 0:
            status = stop
            break
    pi, pj, shift, npairs, ref_h, ref_sigma = nl
    return status, it, evals, e, builds, pi, pj, shift, npairs, ref_h, ref_sigma
