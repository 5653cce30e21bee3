"""Rod axes from the grey values around each rod, not from its label's voxels.

A label's principal axis is biased by where the flood drew its boundary
against touching rods, and trimming it to a cylinder about its own axis does
not correct that (a cylinder about an axis has that axis). At a few voxels per
diameter the error is about a degree. Two steps, below ``AXIS_FIT_BELOW``
voxels per diameter:

- :func:`refine_axes`: every voxel within ``reach`` of a rod's axis segment
  (its radius plus the PSF's reach) that lies nearer that axis than any other
  rod's is that rod's, weighted by its calibrated grey value (air 0, rod 1):
  the grey-weighted principal axis of those voxels replaces the label's, in
  two rounds (each rod's neighbours as found in the round before). The
  region is still drawn about the axis it starts from, and a neighbour's
  blur or end on one side of it tilts the moments.
- :func:`fit_axes`, once the PSF width is known (:mod:`.forward`): each rod's
  blurred image, analytic (a flat-ended cylinder through a Gaussian PSF is
  the blurred disk across its axis times two error functions along it), is
  fitted by Gauss-Newton steps to the grey values within ``FIT_REACH`` PSF
  widths of its surface, its neighbours' images added: two tilt angles,
  three shifts, length, diameter and local levels, in ``FIT_ROUNDS`` rounds.

The pipeline takes only the axes (the centres are registered by
:mod:`.forward`, the lengths and diameters come from the material).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange
from scipy.spatial import cKDTree

__all__ = ["refine_axes", "fit_axes", "RodFit", "REACH_VOXELS", "MAX_TURN_DEG", "AXIS_FIT_BELOW", "FIT_ROUNDS",
           "FIT_ITERS", "FIT_REACH", "FIT_SIZE_CHANGE"]

#: Voxels per rod diameter below which the pipeline takes these axes (above it the label's are as good:
#: 0.17 degree at 16 voxels per diameter).
AXIS_FIT_BELOW = 12.0

#: Voxels beyond the rod radius that still count (the PSF's reach at a blur of about a voxel).
REACH_VOXELS = 1.5
#: A refined axis turned further than this (degrees) from the label's is not taken (a label not one rod).
MAX_TURN_DEG = 10.0

#: Rounds and Gauss-Newton steps per rod of :func:`fit_axes`.
FIT_ROUNDS = 4
FIT_ITERS = 1
#: Reach of the fitted voxels beyond the rod's surface, in PSF widths.
FIT_REACH = 2.0
#: Largest relative change of a rod's length or diameter in :func:`fit_axes` (more: the fit is not taken).
FIT_SIZE_CHANGE = 0.2
#: Step of the blurred disk's table, in PSF widths.
PROFILE_STEP = 0.02


@njit(cache=True)
def _seg_dist2(pz, py, px, c, u, h):
    dz, dy, dx = pz - c[0], py - c[1], px - c[2]
    t = dz * u[0] + dy * u[1] + dx * u[2]
    if t > h:
        t = h
    elif t < -h:
        t = -h
    qz, qy, qx = dz - t * u[0], dy - t * u[1], dx - t * u[2]
    return qz * qz + qy * qy + qx * qx


@njit(cache=True)
def _voxel_box(c, u, h, reach, sp, nz, ny, nx):
    """``(lo, hi)``: the inclusive voxel index box of the points within `reach` of the segment ``c +- h u`` (mm)."""
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    dims = (nz, ny, nx)
    for d in range(3):
        e = h * abs(u[d]) + reach
        lo[d] = max(0, int(math.floor((c[d] - e) / sp[d] - 0.5)))
        hi[d] = min(dims[d] - 1, int(math.ceil((c[d] + e) / sp[d] - 0.5)))
    return lo, hi


@njit(parallel=True, cache=True)
def _moments(raw, mask, use_mask, air, rod, sp, centers, axes, half, reach, ptr, nb, valid):
    """Per rod: [w, w z, w y, w x, w zz, w yy, w xx, w zy, w zx, w yx] over the voxels nearest its axis."""
    n = centers.shape[0]
    out = np.zeros((n, 10))
    nz, ny, nx = raw.shape
    r2 = reach * reach
    scale = 1.0 / (rod - air)
    for i in prange(n):
        if not valid[i]:
            continue
        c = centers[i]
        u = axes[i]
        h = half[i]
        lo, hi = _voxel_box(c, u, h, reach, sp, nz, ny, nx)
        acc = np.zeros(10)
        for k in range(lo[0], hi[0] + 1):
            pz = (k + 0.5) * sp[0]
            for j in range(lo[1], hi[1] + 1):
                py = (j + 0.5) * sp[1]
                for m in range(lo[2], hi[2] + 1):
                    if use_mask and not mask[k, j, m]:
                        continue
                    px = (m + 0.5) * sp[2]
                    di = _seg_dist2(pz, py, px, c, u, h)
                    if di >= r2:
                        continue
                    nearest = True
                    for q in range(ptr[i], ptr[i + 1]):
                        o = nb[q]
                        if _seg_dist2(pz, py, px, centers[o], axes[o], half[o]) < di:
                            nearest = False
                            break
                    if not nearest:
                        continue
                    w = (raw[k, j, m] - air) * scale
                    acc[0] += w
                    acc[1] += w * pz
                    acc[2] += w * py
                    acc[3] += w * px
                    acc[4] += w * pz * pz
                    acc[5] += w * py * py
                    acc[6] += w * px * px
                    acc[7] += w * pz * py
                    acc[8] += w * pz * px
                    acc[9] += w * py * px
        out[i] = acc
    return out


def refine_axes(raw: np.ndarray, center: np.ndarray, axis: np.ndarray, length: np.ndarray, *,
                spacing: tuple[float, float, float], air: float, rod: float, radius: float,
                shape: str = "cylinder", mask: np.ndarray | None = None, valid: np.ndarray | None = None,
                rounds: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Grey-weighted centres and axes of rods, each from the voxels nearer its axis than any other's.

    Parameters
    ----------
    raw : (nz, ny, nx) ndarray
        Grey values.
    center, axis : (n, 3) ndarray
        Image order (z, y, x), mm (voxel ``k`` centred at ``(k + 1/2) d``); the starting rods.
    length : (n,) ndarray
        End-to-end lengths, mm.
    spacing : (dz, dy, dx)
        Voxel size, mm.
    air, rod : float
        Grey levels of air and rod material (nothing is refined unless ``rod > air``).
    radius : float
        Rod radius ``a``, mm.
    shape : {'cylinder', 'spherocylinder'}
        Rod model (a spherocylinder's axis segment is ``length - 2 a`` long).
    mask : (nz, ny, nx) bool ndarray, optional
        Container interior (voxels outside are left out).
    valid : (n,) bool, optional
        Rods to refine (default: those with a finite centre, axis and length);
        rods no longer than ``4 a`` are never refined.
    rounds : int
        Rounds of refinement (each with the neighbours of the round before).

    Returns
    -------
    center, axis : (n, 3) float64 ndarray
        Refined where the grey-weighted moments hold at least half a rod's
        worth of material and turn the axis by at most ``MAX_TURN_DEG``; the
        given ones elsewhere.
    """
    center = np.array(center, dtype=np.float64)
    axis = np.array(axis, dtype=np.float64)
    n = len(center)
    if n == 0 or not (rod > air) or not (radius > 0):
        return center, axis
    sp = np.asarray(spacing, dtype=np.float64)
    half = 0.5 * np.asarray(length, dtype=np.float64) - (radius if shape == "spherocylinder" else 0.0)
    # a rod shorter than two diameters has no axis worth refining
    ok = np.isfinite(center).all(axis=1) & np.isfinite(axis).all(axis=1) & np.isfinite(half) & \
        (np.asarray(length, dtype=np.float64) > 4 * radius)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    if not ok.any():
        return center, axis
    half = np.where(ok, half, 0.0)
    reach = radius + REACH_VOXELS * float(sp.max())
    data = np.ascontiguousarray(raw)
    if not data.dtype.isnative:   # e.g. a zarr store's big-endian uint16: Numba takes native order only
        data = data.astype(data.dtype.newbyteorder("="))
    use_mask = mask is not None
    m = np.ascontiguousarray(mask, dtype=np.bool_) if use_mask else np.ones((1, 1, 1), dtype=np.bool_)
    expected = math.pi * radius * radius * 2 * float(np.median(half[ok])) / float(np.prod(sp))
    cos_max = math.cos(math.radians(MAX_TURN_DEG))
    c0, u0 = center.copy(), axis.copy()
    for _ in range(rounds):
        safe_c = np.where(ok[:, None], center, 0.0)
        tree = cKDTree(safe_c)
        pairs = tree.query_pairs(2.0 * float(half.max()) + 2.0 * reach, output_type="ndarray")
        pairs = pairs[ok[pairs[:, 0]] & ok[pairs[:, 1]]] if len(pairs) else pairs
        both = np.concatenate([pairs, pairs[:, ::-1]]) if len(pairs) else np.zeros((0, 2), dtype=np.int64)
        order = np.argsort(both[:, 0], kind="stable") if len(both) else np.zeros(0, dtype=np.int64)
        both = both[order]
        ptr = np.zeros(n + 1, dtype=np.int64)
        if len(both):
            np.cumsum(np.bincount(both[:, 0], minlength=n), out=ptr[1:])
        nb = np.ascontiguousarray(both[:, 1], dtype=np.int64)
        s = _moments(data, m, use_mask, float(air), float(rod), sp, np.ascontiguousarray(safe_c),
                     np.ascontiguousarray(np.where(ok[:, None], axis, 0.0)), np.ascontiguousarray(half),
                     float(reach), ptr, nb, ok)
        w = s[:, 0]
        good = ok & (w > 0.5 * expected)
        with np.errstate(invalid="ignore", divide="ignore"):
            c = s[:, 1:4] / w[:, None]
            zz, yy, xx = s[:, 4] / w - c[:, 0] ** 2, s[:, 5] / w - c[:, 1] ** 2, s[:, 6] / w - c[:, 2] ** 2
            zy, zx, yx = s[:, 7] / w - c[:, 0] * c[:, 1], s[:, 8] / w - c[:, 0] * c[:, 2], s[:, 9] / w - c[:, 1] * c[:, 2]
        cov = np.stack([np.stack([zz, zy, zx], -1), np.stack([zy, yy, yx], -1), np.stack([zx, yx, xx], -1)], -2)
        cov = np.where(good[:, None, None] & np.isfinite(cov), cov, np.eye(3))
        u = np.linalg.eigh(cov)[1][:, :, 2]
        u *= np.where(np.sum(u * u0, axis=1) < 0, -1.0, 1.0)[:, None]
        good &= np.abs(np.sum(u * u0, axis=1)) >= cos_max
        center = np.where(good[:, None], c, center)
        axis = np.where(good[:, None], u, axis)
    # never further from the label's own than the limit
    turned = np.abs(np.sum(axis * u0, axis=1)) < cos_max
    center[turned], axis[turned] = c0[turned], u0[turned]
    return center, axis


# --- the axes fitted to the grey values through the rods' blurred image --------------------------------------------

@njit(cache=True)
def _profile(x, al, tab, x_step, al0, al_step):
    """Blurred disk ``f`` and its derivatives in ``x = rho / s`` and ``al = a / s``, interpolated from `tab`."""
    nx = tab.shape[2]
    na = tab.shape[1]
    fx = x / x_step
    if fx >= nx - 1:
        return 0.0, 0.0, 0.0
    fa = (al - al0) / al_step
    if fa < 0.0:
        fa = 0.0
    elif fa > na - 1.000001:
        fa = na - 1.000001
    i = int(fx)
    j = int(fa)
    wx = fx - i
    wa = fa - j
    w00, w01, w10, w11 = (1.0 - wx) * (1.0 - wa), wx * (1.0 - wa), (1.0 - wx) * wa, wx * wa
    f = tab[0, j, i] * w00 + tab[0, j, i + 1] * w01 + tab[0, j + 1, i] * w10 + tab[0, j + 1, i + 1] * w11
    fr = tab[1, j, i] * w00 + tab[1, j, i + 1] * w01 + tab[1, j + 1, i] * w10 + tab[1, j + 1, i + 1] * w11
    fa = tab[2, j, i] * w00 + tab[2, j, i + 1] * w01 + tab[2, j + 1, i] * w10 + tab[2, j + 1, i + 1] * w11
    return f, fr, fa


@njit(cache=True)
def _rod_value(pz, py, px, c, u, h, a, s, capsule, tab, x_step, al0, al_step, grad, out):
    """One rod's blurred image at a point; with `grad`, also its gradient (out[1:4]) and d/dh, d/da (out[4:6])."""
    dz, dy, dx = pz - c[0], py - c[1], px - c[2]
    t = dz * u[0] + dy * u[1] + dx * u[2]
    if capsule:
        tc = t
        if tc > h:
            tc = h
        elif tc < -h:
            tc = -h
    else:
        tc = t
    qz, qy, qx = dz - tc * u[0], dy - tc * u[1], dx - tc * u[2]
    rho = math.sqrt(qz * qz + qy * qy + qx * qx)
    f, fx, fa = _profile(rho / s, a / s, tab, x_step, al0, al_step)
    if capsule:
        g, gt, gh = 1.0, 0.0, 0.0
    else:
        r2s = 1.0 / (math.sqrt(2.0) * s)
        g = 0.5 * (math.erf((h - t) * r2s) + math.erf((h + t) * r2s))
        pa = math.exp(-0.5 * ((h - t) / s) ** 2) / (math.sqrt(2.0 * math.pi) * s)
        pb = math.exp(-0.5 * ((h + t) / s) ** 2) / (math.sqrt(2.0 * math.pi) * s)
        gt = pb - pa
        gh = pa + pb
    out[0] = f * g
    if not grad:
        return
    dr = fx / s * g
    if rho > 1e-12:
        out[1], out[2], out[3] = dr * qz / rho, dr * qy / rho, dr * qx / rho
    else:
        out[1], out[2], out[3] = 0.0, 0.0, 0.0
    out[4] = f * gh
    if capsule and abs(t) > h and rho > 1e-12:
        # the segment's end moves along the axis: rho changes by -sign(t) u . q / rho
        out[4] = -fx / s * math.copysign(1.0, t) * (qz * u[0] + qy * u[1] + qx * u[2]) / rho
    out[1] += f * gt * u[0]
    out[2] += f * gt * u[1]
    out[3] += f * gt * u[2]
    out[5] = fa / s * g


@njit(cache=True)
def _across_nb(u):
    """Two unit vectors across the unit axis `u`."""
    if abs(u[0]) < 0.9:
        w0, w1, w2 = 1.0, 0.0, 0.0
    else:
        w0, w1, w2 = 0.0, 1.0, 0.0
    e1 = np.array([u[1] * w2 - u[2] * w1, u[2] * w0 - u[0] * w2, u[0] * w1 - u[1] * w0])
    e1 /= math.sqrt(e1[0] ** 2 + e1[1] ** 2 + e1[2] ** 2)
    e2 = np.array([u[1] * e1[2] - u[2] * e1[1], u[2] * e1[0] - u[0] * e1[2], u[0] * e1[1] - u[1] * e1[0]])
    return e1, e2


@njit(cache=True)
def _near_rods(i, c, u, h, a, centers, axes, half, radius, reach, ptr, nb):
    """The neighbours of rod `i` whose image (reaching `reach` past their surface) reaches its voxels."""
    near = np.empty(ptr[i + 1] - ptr[i], np.int64)
    n_near = 0
    for q in range(ptr[i], ptr[i + 1]):
        o = nb[q]
        lim = radius[o] + a + 2.0 * reach + h / 8.0   # distance of points along the two axes, h / 8 apart
        dmin = 1e300
        for w in range(-8, 9):
            tw = h * w / 8.0
            dmin = min(dmin, _seg_dist2(c[0] + tw * u[0], c[1] + tw * u[1], c[2] + tw * u[2], centers[o], axes[o],
                                        half[o]))
        if dmin < lim * lim:
            near[n_near] = o
            n_near += 1
    return near[:n_near]


@njit(cache=True)
def _normal_equations(raw, mask, use_mask, bg, use_bg, sp, c, u, h, a, lo_lv, con, s, capsule, tab, x_step, al0,
                      al_step, reach_s, near, centers, axes, half, radius):
    """Gauss-Newton's ``(A, b, voxels, squared residual)`` of one rod's pose, length, radius and levels over the voxels
    within reach."""
    nz, ny, nx = raw.shape
    val = np.empty(6)
    nv = np.empty(6)
    n_near = near.shape[0]
    reach = a + reach_s * s
    e1, e2 = _across_nb(u)
    ext = h + (a if capsule else 0.0)
    lo, hi = _voxel_box(c, u, ext, reach, sp, nz, ny, nx)
    A = np.zeros((9, 9))
    b = np.zeros(9)
    J = np.empty(9)
    cnt = 0
    rr = 0.0
    for k in range(lo[0], hi[0] + 1):
        pz = (k + 0.5) * sp[0]
        for j in range(lo[1], hi[1] + 1):
            py = (j + 0.5) * sp[1]
            # the x range within reach of the axis line: |w + x v|^2 < reach^2 with v = e_x - u_x u
            wz, wy = pz - c[0], py - c[1]
            tw = wz * u[0] + wy * u[1] - c[2] * u[2]
            w0, w1, w2 = wz - tw * u[0], wy - tw * u[1], -c[2] - tw * u[2]
            v0, v1, v2 = -u[2] * u[0], -u[2] * u[1], 1.0 - u[2] * u[2]
            qa = v0 * v0 + v1 * v1 + v2 * v2
            qb = w0 * v0 + w1 * v1 + w2 * v2
            qc = w0 * w0 + w1 * w1 + w2 * w2 - reach * reach
            m0, m1 = lo[2], hi[2]
            if qa > 1e-12:
                disc = qb * qb - qa * qc
                if disc <= 0.0:
                    continue
                root = math.sqrt(disc)
                m0 = max(m0, int(math.floor(((-qb - root) / qa) / sp[2] - 0.5)))
                m1 = min(m1, int(math.ceil(((-qb + root) / qa) / sp[2] - 0.5)))
            for m in range(m0, m1 + 1):
                if use_mask and not mask[k, j, m]:
                    continue
                px = (m + 0.5) * sp[2]
                if _seg_dist2(pz, py, px, c, u, h) >= reach * reach:
                    continue
                _rod_value(pz, py, px, c, u, h, a, s, capsule, tab, x_step, al0, al_step, True, val)
                model = val[0]
                for q in range(n_near):
                    o = near[q]
                    ro = radius[o] + reach_s * s
                    if _seg_dist2(pz, py, px, centers[o], axes[o], half[o] + (0.0 if capsule else ro)) >= ro * ro:
                        continue
                    _rod_value(pz, py, px, centers[o], axes[o], half[o], radius[o], s, capsule, tab,
                               x_step, al0, al_step, False, nv)
                    model += nv[0]
                y = float(raw[k, j, m])
                if use_bg:
                    y -= bg[k, j, m]
                r = y - lo_lv - con * model
                dz, dy, dx = pz - c[0], py - c[1], px - c[2]
                t = dz * u[0] + dy * u[1] + dx * u[2]
                s1 = dz * e1[0] + dy * e1[1] + dx * e1[2]
                s2 = dz * e2[0] + dy * e2[1] + dx * e2[2]
                ge1 = val[1] * e1[0] + val[2] * e1[1] + val[3] * e1[2]
                ge2 = val[1] * e2[0] + val[2] * e2[1] + val[3] * e2[2]
                gu = val[1] * u[0] + val[2] * u[1] + val[3] * u[2]
                # a displacement field d moves the image by -grad . d
                J[0] = -con * (t * ge1 - s1 * gu)     # tilt towards e1
                J[1] = -con * (t * ge2 - s2 * gu)     # tilt towards e2
                J[2] = -con * ge1                    # shifts
                J[3] = -con * ge2
                J[4] = -con * gu
                J[5] = con * val[4]                  # half length
                J[6] = con * val[5]                  # radius
                J[7] = 1.0                           # levels
                J[8] = model
                for p in range(9):
                    b[p] += J[p] * r
                    for q in range(p, 9):
                        A[p, q] += J[p] * J[q]
                rr += r * r
                cnt += 1
    return A, b, cnt, rr


@njit(parallel=True, cache=True)
def _fit_round(raw, mask, use_mask, bg, use_bg, air, rod, sp, centers, axes, half, radius, s, capsule, tab, x_step,
               al0, al_step, reach_s, ptr, nb, fit, iters):
    """One round: each rod's pose, length and radius fitted (Gauss-Newton) with its neighbours' images fixed."""
    n = centers.shape[0]
    oc = centers.copy()
    ou = axes.copy()
    oh = half.copy()
    oa = radius.copy()
    status = np.zeros(n, np.int64)
    se_a = np.full(n, np.nan)
    for i in prange(n):
        if not fit[i]:
            continue
        c = centers[i].copy()
        u = axes[i].copy()
        h = half[i]
        a = radius[i]
        lo_lv = air
        con = rod - air
        ok = True
        var_a = 0.0
        near = _near_rods(i, c, u, h, a, centers, axes, half, radius, reach_s * s, ptr, nb)
        for it in range(iters):
            A, b, cnt, rr = _normal_equations(raw, mask, use_mask, bg, use_bg, sp, c, u, h, a, lo_lv, con, s, capsule,
                                              tab, x_step, al0, al_step, reach_s, near, centers, axes, half, radius)
            e1, e2 = _across_nb(u)
            if cnt < 50:
                ok = False
                break
            for p in range(9):
                for q in range(p):
                    A[p, q] = A[q, p]
            for p in range(9):
                A[p, p] *= 1.0 + 1e-6
                A[p, p] += 1e-12
            step = np.linalg.solve(A, b)
            if it == iters - 1:
                # the radius's standard error: the residual variance times its diagonal element of A^-1
                var_a = rr / max(cnt - 9, 1) * np.linalg.solve(A, np.eye(9)[6])[6]
            if not np.all(np.isfinite(step)) or abs(step[0]) > 0.1 or abs(step[1]) > 0.1:
                ok = False
                break
            u = u + step[0] * e1 + step[1] * e2
            u /= math.sqrt(u[0] ** 2 + u[1] ** 2 + u[2] ** 2)
            c = c + step[2] * e1 + step[3] * e2 + step[4] * u
            h += step[5]
            a += step[6]
            lo_lv += step[7]
            con += step[8]
            if not (h > 0 and a > 0 and con > 0):
                ok = False
                break
        if ok:
            oc[i] = c
            ou[i] = u
            oh[i] = h
            oa[i] = a
            status[i] = 1
            se_a[i] = math.sqrt(var_a) if var_a > 0 else np.nan
    return oc, ou, oh, oa, status, se_a


def _profile_table(s: float, a_lo: float, a_hi: float) -> tuple[np.ndarray, float, float, float]:
    """The blurred disk (:func:`.material.cylinder_profile`) and its derivatives in ``rho / s`` and ``a / s``.

    Rows over ``a / s`` from ``a_lo / s`` and columns over ``rho / s`` from 0,
    as ``(tab, x_step, al0, al_step)`` with ``tab`` of shape ``(3, na, nx)``.
    """
    from scipy import special

    from .material import cylinder_profile

    x_step, al_step = PROFILE_STEP, PROFILE_STEP * 2.5
    al0 = a_lo / s
    al = al0 + al_step * np.arange(int(math.ceil((a_hi / s - al0) / al_step)) + 2)
    x = x_step * np.arange(int(math.ceil((al[-1] + 8.0) / x_step)) + 2)
    A, X = np.meshgrid(al, x, indexing="ij")
    f = cylinder_profile(X, A, 1.0)
    gauss = np.exp(-0.5 * (X - A) ** 2)
    fx = -A * special.i1e(A * X) * gauss
    fa = A * special.i0e(A * X) * gauss
    tab = np.stack([f, fx, fa]).astype(np.float64)
    tab[:, :, -1] = 0.0
    return np.ascontiguousarray(tab), x_step, float(al0), al_step


class RodFit(NamedTuple):
    """Rods fitted by :func:`fit_axes` (image order, mm).

    Attributes
    ----------
    center, axis : (n, 3) float64 ndarray
        Fitted where the fit converged, turned the axis by at most
        ``MAX_TURN_DEG`` and kept the length and diameter within
        ``FIT_SIZE_CHANGE`` of the given ones; the given ones elsewhere.
    length, diameter : (n,) float64 ndarray
        Likewise: the sizes of the rods' fitted images.
    fitted : (n,) bool ndarray
    diameter_se : (n,) float64 ndarray
        The fitted diameter's standard error (from the last Gauss-Newton
        step's normal equations and residual, the voxels' noise taken as
        independent); NaN where not fitted.
    """

    center: np.ndarray
    axis: np.ndarray
    length: np.ndarray
    diameter: np.ndarray
    fitted: np.ndarray
    diameter_se: np.ndarray


def fit_axes(raw: np.ndarray, center: np.ndarray, axis: np.ndarray, length: np.ndarray, diameter: np.ndarray, *,
             spacing: tuple[float, float, float], sigma: float, air: float, rod: float, shape: str = "cylinder",
             mask: np.ndarray | None = None, background: np.ndarray | None = None, valid: np.ndarray | None = None,
             rounds: int = FIT_ROUNDS, iters: int = FIT_ITERS) -> RodFit:
    """Rods fitted to the grey values through their blurred image, each with its neighbours' images.

    Parameters
    ----------
    raw : (nz, ny, nx) ndarray
        Grey values.
    center, axis : (n, 3) ndarray
        Image order (z, y, x), mm (voxel ``k`` centred at ``(k + 1/2) d``); the starting rods.
    length, diameter : (n,) ndarray
        End-to-end lengths and diameters, mm.
    spacing : (dz, dy, dx)
        Voxel size, mm.
    sigma : float
        Width of the Gaussian PSF, voxels (as :func:`.forward.fit_psf` fits it
        to partial volumes).
    air, rod : float
        Grey levels of air and rod material (the start of each rod's local levels).
    shape : {'cylinder', 'spherocylinder'}
        Rod model.
    mask : (nz, ny, nx) bool ndarray, optional
        Container interior (voxels outside are left out).
    background : (nz, ny, nx) ndarray, optional
        Grey values that are not the rods' (the container's image), taken
        out of `raw`.
    valid : (n,) bool, optional
        Rods fitted (default: those with finite values); the others enter
        their neighbours' images as given.
    rounds, iters : int
        Rounds (each with the neighbours of the round before) and
        Gauss-Newton steps per rod in a round.

    Returns
    -------
    RodFit
    """
    center = np.array(center, dtype=np.float64)
    axis = np.array(axis, dtype=np.float64)
    length = np.asarray(length, dtype=np.float64)
    diameter = np.asarray(diameter, dtype=np.float64)
    n = len(center)
    fitted = np.zeros(n, dtype=bool)
    sp = np.asarray(spacing, dtype=np.float64)
    known = (np.isfinite(center).all(axis=1) & np.isfinite(axis).all(axis=1) & np.isfinite(length)
             & np.isfinite(diameter) & (diameter > 0) & (length > 2 * diameter))
    ok = known if valid is None else known & np.asarray(valid, dtype=bool)
    if not ok.any() or not (rod > air) or not (math.isfinite(sigma) and sigma > 0):
        return RodFit(center, axis, length.copy(), diameter.copy(), fitted, np.full(n, np.nan))
    capsule = shape == "spherocylinder"
    # the PSF fitted to partial volumes: the voxel's box adds its variance
    s = math.sqrt(sigma * sigma + 1.0 / 12.0) * float(sp.max())
    a = 0.5 * np.where(known, diameter, 0.0)
    half = np.where(known, 0.5 * length - (a if capsule else 0.0), 0.0)
    tab, x_step, al0, al_step = _profile_table(s, (1 - FIT_SIZE_CHANGE) * float(a[known].min()),
                                               (1 + FIT_SIZE_CHANGE) * float(a[known].max()))
    data = np.ascontiguousarray(raw)
    if not data.dtype.isnative:
        data = data.astype(data.dtype.newbyteorder("="))
    use_mask = mask is not None
    m = np.ascontiguousarray(mask, dtype=np.bool_) if use_mask else np.ones((1, 1, 1), dtype=np.bool_)
    use_bg = background is not None
    bg = np.ascontiguousarray(background, dtype=np.float32) if use_bg else np.zeros((1, 1, 1), dtype=np.float32)
    reach_s = FIT_REACH
    safe_c = np.where(known[:, None], center, 0.0)
    safe_u = np.where(known[:, None], axis, np.array([1.0, 0.0, 0.0]))
    c, u, h, r = safe_c.copy(), safe_u.copy(), half.copy(), a.copy()
    tree = cKDTree(safe_c)
    reach = float(a.max()) + reach_s * s
    pairs = tree.query_pairs(2.0 * float(half.max()) + 2.0 * reach + 2.0 * float(a.max()), output_type="ndarray")
    pairs = pairs[known[pairs[:, 0]] & known[pairs[:, 1]]] if len(pairs) else np.zeros((0, 2), dtype=np.int64)
    both = np.concatenate([pairs, pairs[:, ::-1]]) if len(pairs) else np.zeros((0, 2), dtype=np.int64)
    both = both[np.argsort(both[:, 0], kind="stable")] if len(both) else both
    ptr = np.zeros(n + 1, dtype=np.int64)
    if len(both):
        np.cumsum(np.bincount(both[:, 0], minlength=n), out=ptr[1:])
    nb = np.ascontiguousarray(both[:, 1], dtype=np.int64)
    cos_max = math.cos(math.radians(MAX_TURN_DEG))
    se = np.full(n, np.nan)
    for _ in range(rounds):
        c2, u2, h2, r2, st, se2 = _fit_round(data, m, use_mask, bg, use_bg, float(air), float(rod), sp, c, u, h, r,
                                             s, capsule, tab, x_step, al0, al_step, reach_s, ptr, nb, ok, iters)
        good = (st > 0) & (np.abs(np.sum(u2 * safe_u, axis=1)) >= cos_max) \
            & (np.abs(r2 / np.where(a > 0, a, 1.0) - 1.0) <= FIT_SIZE_CHANGE) \
            & (np.abs((h2 - h) / np.maximum(half, 1e-12)) <= FIT_SIZE_CHANGE)
        c = np.where(good[:, None], c2, c)
        u = np.where(good[:, None], u2, u)
        h = np.where(good, h2, h)
        r = np.where(good, r2, r)
        se = np.where(good, se2, se)
        fitted |= good
    fitted &= ok & (np.abs(np.sum(u * safe_u, axis=1)) >= cos_max)
    u *= np.where(np.sum(u * safe_u, axis=1) < 0, -1.0, 1.0)[:, None]
    center = np.where(fitted[:, None], c, center)
    axis = np.where(fitted[:, None], u, axis)
    length = np.where(fitted, 2.0 * (h + (r if capsule else 0.0)), length)
    return RodFit(center, axis, length, np.where(fitted, 2.0 * r, diameter), fitted, np.where(fitted, 2.0 * se, np.nan))
