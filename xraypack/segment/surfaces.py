"""The container's inner surfaces to a fraction of a voxel: wall, axis and floor.

:func:`.container.find_container` places the wall and floor to about half a
voxel. Here the grey values themselves are fitted, with the scan's PSF width:

- **Wall.** About the axis found so far, each voxel near the wall has a
  distance ``d`` from the axis, an azimuth and a height along it. Voxels of
  rods (material inside the wall, grown by the PSF's reach) are left out;
  the remaining grey values, made unbiased where the dtype clipped them, are
  averaged in bins of a quarter voxel of ``d`` per azimuthal sector and per
  slab of heights, and each profile is fitted with blurred steps
  (:func:`.edgefit.fit_steps`: the inner face, and the outer one when the
  wall is thin). Every fit gives a point of the inner surface; per slab a
  circle through them gives a centre, and the axis is the line through the
  centres. The radius is the mean distance of the points from the axis,
  corrected for the curvature (a blurred disk's half level lies
  ``sigma^2 / 2R`` inside it). Profiles are taken again about the new axis
  (two rounds).
- **Floor.** Along the axis, inside 0.8 of the radius, the grey values (rods
  above the floor and their reach left out) in bins of a quarter voxel of
  height per sector, fitted with the floor's top face (and its bottom one
  when air lies below a thin floor).

The residuals say how well the surfaces are cylinders and planes: the RMS
distance of the wall points from the cylinder, of the slab centres from the
axis, and the spread of the sectors' floor heights.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

from .container import VERTICAL, Container, fit_circle
from .distance import distance_map
from .edgefit import fit_steps, fit_steps_batch
from .material import unclip

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import ArrayLike

__all__ = ["refine_container", "SECTORS", "BIN"]

#: Azimuthal sectors of the wall profiles.
SECTORS = 36
#: Bin width of the profiles, voxels.
BIN = 0.25
#: Slices read for the wall fit at most (evenly spread).
MAX_SLICES = 160
#: Height slabs of the wall fit at most.
SLABS = 8
#: Voxels a tilt must move the container's farthest point by before the frame follows it.
MIN_TILT_SHIFT = 0.1
#: Standard errors a tilt must exceed before the frame follows it.
TILT_SIGMAS = 3.0
#: Sectors of the floor fit.
FLOOR_SECTORS = 8


class _Axis:
    """A line through `point` (z, y, x mm) along the unit vector `u` (image order, up)."""

    def __init__(self, point, u):
        self.point = np.asarray(point, dtype=np.float64)
        u = np.asarray(u, dtype=np.float64)
        self.u = u / np.linalg.norm(u) * (1.0 if u[0] >= 0 else -1.0)

    def at_z(self, z):
        """The axis point at height `z` (image z, mm)."""
        return self.point + (z - self.point[0]) / self.u[0] * self.u

    def coords(self, z, y, x):
        """Height along the axis ``t``, distance ``d`` from it, and the unit radial vector (3, ...)."""
        w = np.stack(np.broadcast_arrays(z - self.point[0], y - self.point[1], x - self.point[2]))
        t = np.tensordot(self.u, w, axes=1)
        perp = w - t * self.u.reshape((3,) + (1,) * t.ndim)
        d = np.sqrt(np.sum(perp * perp, axis=0))
        return t, d, perp / np.maximum(d, 1e-12)


def _basis(u):
    """Two unit vectors perpendicular to `u` (image order)."""
    a = np.array([0.0, 0.0, 1.0]) if abs(u[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = a - np.dot(a, u) * u
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


def _rod_reach(material, reach_vox):
    """Voxels within `reach_vox` of `material` (a ball, isotropic in voxels; 2-D or 3-D)."""
    if not material.any():
        return material
    gap = ~(material if material.ndim == 3 else material[None])   # a plane as a block one slice deep
    return (distance_map(gap, (1.0, 1.0, 1.0)) <= reach_vox).reshape(material.shape)


def _air_sample(data, spacing, cont, threshold):
    """Grey values of air far from material inside the container, for :func:`.material.unclip`."""
    nz = data.shape[0]
    ks = np.linspace(nz // 4, 3 * nz // 4, 5).astype(int)
    out = []
    disk = Container(center=cont.center, radius=0.6 * cont.radius, floor=0.0).disk(data.shape, spacing)
    for k in ks:
        sl = np.asarray(data[k])
        far = ~_rod_reach(ndimage.gaussian_filter(sl.astype(np.float32), 1.0) > threshold, 4.0)
        out.append(sl[disk & far])
    return np.concatenate(out) if out else np.zeros(0, dtype=np.asarray(data[0]).dtype)


def _profiles(data, spacing, axis: _Axis, r_in, r_hi, z_lo, z_hi, threshold, sigma, sample):
    """Binned wall profiles per slab, sector and bin of ``d``: sums of grey, counts, sums of ``d``; per
    slab and sector the sums of the height and of the radial unit vector.

    Each slab is read as one block of consecutive slices with a halo, so that
    rods just above or below a slice are left out with their blur too.
    """
    nz, ny, nx = data.shape
    dz, dy, dx = spacing
    pix = min(dy, dx)
    step = BIN * pix
    d0 = r_in - (3.0 * sigma + 3.0 * pix)
    nb = int(math.ceil((r_hi - d0) / step))
    k_lo, k_hi = max(0, int(math.ceil(z_lo / dz - 0.5))), min(nz, int(math.floor(z_hi / dz - 0.5)) + 1)
    if k_hi - k_lo < 2:
        return None
    n_slabs = max(1, min(SLABS, (k_hi - k_lo) // 2))
    bounds = np.linspace(k_lo, k_hi, n_slabs + 1).astype(int)
    per = max(1, MAX_SLICES // n_slabs)
    shape = (n_slabs, SECTORS, nb)
    sums, cnts, dsum = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    t_sum, n_sum = np.zeros((n_slabs, SECTORS)), np.zeros((n_slabs, SECTORS, 3))
    e1, e2 = _basis(axis.u)
    reach = 2.0 * sigma + 1.5 * pix
    delta = 1.5 * sigma + pix
    halo = int(math.ceil(reach / dz))
    for g in range(n_slabs):
        mid = (bounds[g] + bounds[g + 1]) // 2
        c0 = max(bounds[g], mid - per // 2)
        c1 = min(bounds[g + 1], c0 + per)
        b0, b1 = max(0, c0 - halo), min(nz, c1 + halo)
        ends = [axis.at_z(z) for z in (b0 * dz, b1 * dz)]
        j0 = max(0, int((min(e[1] for e in ends) - r_hi) / dy))
        j1 = min(ny, int((max(e[1] for e in ends) + r_hi) / dy) + 2)
        i0 = max(0, int((min(e[2] for e in ends) - r_hi) / dx))
        i1 = min(nx, int((max(e[2] for e in ends) + r_hi) / dx) + 2)
        if j1 <= j0 or i1 <= i0:
            continue
        raw = np.asarray(data[b0:b1, j0:j1, i0:i1])
        y = ((np.arange(j0, j1) + 0.5) * dy)[:, None]
        x = ((np.arange(i0, i1) + 0.5) * dx)[None, :]
        rods = ndimage.gaussian_filter(raw.astype(np.float32), 1.0) > threshold
        for kk in range(b1 - b0):
            _, d, _ = axis.coords(np.float64((b0 + kk + 0.5) * dz), y, x)
            rods[kk] &= d < r_in - delta
        near = _rod_reach(rods, reach / pix)
        for k in range(c0, c1):
            z = (k + 0.5) * dz
            t, d, n = axis.coords(np.float64(z), y, x)
            use = ~near[k - b0] & (d >= d0) & (d < r_hi)
            if not use.any():
                continue
            v = unclip(raw[k - b0], sample)[use]
            b = ((d[use] - d0) / step).astype(int)
            ang = np.arctan2(np.tensordot(e2, n[:, use], axes=1), np.tensordot(e1, n[:, use], axes=1))
            s = ((ang + np.pi) / (2 * np.pi) * SECTORS).astype(int) % SECTORS
            key = (g * SECTORS + s) * nb + b
            sums.reshape(-1)[:] += np.bincount(key, weights=v, minlength=sums.size)
            cnts.reshape(-1)[:] += np.bincount(key, minlength=cnts.size)
            dsum.reshape(-1)[:] += np.bincount(key, weights=d[use], minlength=cnts.size)
            ks2 = g * SECTORS + s
            t_sum.reshape(-1)[:] += np.bincount(ks2, weights=t[use], minlength=t_sum.size)
            for m in range(3):
                n_sum[..., m].reshape(-1)[:] += np.bincount(ks2, weights=n[m][use], minlength=t_sum.size)
    return sums, cnts, t_sum, n_sum, dsum


def _wall_points(prof, axis: _Axis, r_in, r_out, sigma, pix, thin):
    """Inner-surface points (z, y, x) of every sector and slab, with their slab."""
    sums, cnts, t_sum, n_sum, dsum = prof
    P = sums.shape[0] * SECTORS
    S, C = sums.reshape(P, -1), cnts.reshape(P, -1)
    ok = C >= 3
    dc = dsum.reshape(P, -1) / np.maximum(C, 1)  # the bins' mean distances
    seen_lo = np.where(ok, dc, np.inf).min(axis=1)
    seen_hi = np.where(ok, dc, -np.inf).max(axis=1)
    use = (ok.sum(axis=1) >= 12) & (seen_lo < r_in - sigma - pix) & (seen_hi > r_in + sigma + pix)
    nn = np.linalg.norm(n_sum.reshape(P, 3), axis=1)
    use &= nn > 0
    idx = np.flatnonzero(use)
    if not idx.size:
        return np.zeros((0, 3)), np.zeros(0, dtype=int), math.nan
    guesses = np.tile([r_in, r_out] if thin else [r_in], (idx.size, 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        Y = np.where(ok[idx], S[idx] / np.maximum(C[idx], 1), 0.0)
    W = np.where(ok[idx], np.sqrt(C[idx]), 0.0)
    edges, levels, rms = fit_steps_batch(dc[idx], Y, W, guesses, sigma, slope=True, reach=max(3.0 * sigma, 3.0 * pix))
    good = np.isfinite(rms) & (rms <= 0.5) & (levels[:, 1] > levels[:, 0])
    contrast = float(np.median(levels[good, 1] - levels[good, 0])) if good.any() else math.nan
    idx, edges = idx[good], edges[good, 0]
    t_mean = t_sum.reshape(P)[idx] / C[idx].sum(axis=1)
    n_unit = n_sum.reshape(P, 3)[idx] / nn[idx, None]
    pts = axis.point + t_mean[:, None] * axis.u + edges[:, None] * n_unit
    return pts, idx // SECTORS, contrast


def _cylinder(pts, slab, axis: _Axis, pix):
    """Axis and radius through surface points: ``(axis, radius, rms, axis_rms, tilt_err_deg, kept)``."""
    e1, e2 = _basis(axis.u)
    keep = np.ones(len(pts), bool)
    centres, heights = [], []
    for g in np.unique(slab):
        sel = np.flatnonzero(slab == g)
        if sel.size < 8:
            keep[sel] = False
            continue
        w = pts[sel] - axis.point
        t = w @ axis.u
        a, b = w @ e1, w @ e2
        ok = np.ones(sel.size, bool)
        for _ in range(3):
            ca, cb, r, _ = fit_circle(a[ok], b[ok])
            res = np.abs(np.hypot(a - ca, b - cb) - r)
            new = res < max(0.5 * pix, 3.0 * 1.4826 * float(np.median(res[ok])))
            if new.sum() < 6 or np.array_equal(new, ok):
                break
            ok = new
        keep[sel[~ok]] = False
        ca, cb, r, _ = fit_circle(a[ok], b[ok])
        tm = float(np.mean(t[ok]))
        centres.append(axis.point + tm * axis.u + ca * e1 + cb * e2)
        heights.append(tm)
    if not centres:
        return None
    centres, heights = np.array(centres), np.array(heights)
    tilt_err, axis_rms = math.nan, math.nan
    if len(centres) >= 2 and np.ptp(heights) > 0:
        # the centres against the height along the old axis: a line
        A = np.column_stack([np.ones_like(heights), heights - heights.mean()])
        coef, *_ = np.linalg.lstsq(A, centres, rcond=None)
        point, slope = coef[0], coef[1]
        new = _Axis(point, slope / np.linalg.norm(slope))
        res = centres - A @ coef
        perp = res - np.outer(res @ new.u, new.u)
        axis_rms = float(np.sqrt(np.mean(np.sum(perp ** 2, axis=1))))
        if len(centres) >= 3:
            dof = len(centres) - 2
            s2 = float(np.sum(perp ** 2)) / (2 * dof)
            se = math.sqrt(s2 / float(np.sum((heights - heights.mean()) ** 2)))
            tilt_err = math.degrees(se)
    else:
        new = _Axis(centres.mean(axis=0), axis.u)
    _, d, _ = new.coords(pts[keep, 0], pts[keep, 1], pts[keep, 2])
    radius = float(np.mean(d))
    rms = float(np.sqrt(np.mean((d - radius) ** 2)))
    return new, radius, rms, axis_rms, tilt_err, int(keep.sum())


def _fit_wall(data, spacing, cont: Container, threshold, sigma, sample):
    """The wall's inner surface: ``(axis, radius, figures)``, or None."""
    dz, dy, dx = spacing
    pix = min(dy, dx)
    f = cont.slabs
    if f is not None and len(f) >= 2 and np.ptp(f[:, 0]) > 0:
        sy, cy0 = np.polyfit(f[:, 0], f[:, 1], 1)
        sx, cx0 = np.polyfit(f[:, 0], f[:, 2], 1)
        z_mid = float(np.mean(f[:, 0]))
        axis = _Axis((z_mid, cy0 + sy * z_mid, cx0 + sx * z_mid), (1.0, sy, sx))
    else:
        axis = _Axis((0.0, cont.center[0], cont.center[1]), VERTICAL)
    r_in = cont.radius
    r_out = float(np.median(f[:, 5])) if f is not None else r_in + 10 * pix
    reach = 3.0 * sigma + 3.0 * pix
    thin = r_out - r_in < 2.0 * reach
    r_hi = r_out + reach if thin else r_in + reach
    nz = data.shape[0]
    z_lo = (cont.floor + reach + 2 * pix) if cont.floor_found else 0.0
    out = None
    for _ in range(2):
        prof = _profiles(data, spacing, axis, r_in, r_hi, z_lo, nz * dz, threshold, sigma, sample)
        if prof is None:
            return out
        pts, slab, contrast = _wall_points(prof, axis, r_in, r_out, sigma, pix, thin)
        if len(pts) < 12:
            return out
        cyl = _cylinder(pts, slab, axis, pix)
        if cyl is None:
            return out
        axis, r_fit, rms, axis_rms, tilt_err, n = cyl
        r_in = r_fit
        out = (axis, r_fit + sigma ** 2 / (2.0 * r_fit),
               {"wall_points": n, "wall_fit_residual": rms, "axis_fit_residual": axis_rms,
                "axis_tilt_err_deg": tilt_err, "wall_contrast": contrast})
    return out


def _fit_floor(data, spacing, cont: Container, axis: _Axis, radius, threshold, sigma, sample):
    """The floor's top face: ``(t of the floor along axis from axis.point, residual mm, sectors)``, or None."""
    nz, ny, nx = data.shape
    dz, dy, dx = spacing
    pix = min(dy, dx)
    reach = 3.0 * sigma + 3.0 * pix
    z_top = cont.floor
    z_bot = cont.fits.get("floor_bottom", 0.0)
    thin = z_bot > 0 and (z_top - z_bot) < 2.0 * reach
    z_lo = max(0.0, (z_bot - reach) if thin else (z_top - reach))
    z_hi = min(nz * dz, z_top + reach)
    k0, k1 = int(z_lo / dz), min(nz, int(math.ceil(z_hi / dz)) + 1)
    r_p = 0.8 * radius
    c = axis.at_z(z_top)
    j0, j1 = max(0, int((c[1] - r_p) / dy)), min(ny, int((c[1] + r_p) / dy) + 2)
    i0, i1 = max(0, int((c[2] - r_p) / dx)), min(nx, int((c[2] + r_p) / dx) + 2)
    if k1 - k0 < 4 or j1 <= j0 or i1 <= i0:
        return None
    raw = np.asarray(data[k0:k1, j0:j1, i0:i1])
    z = ((np.arange(k0, k1) + 0.5) * dz)[:, None, None]
    y = ((np.arange(j0, j1) + 0.5) * dy)[None, :, None]
    x = ((np.arange(i0, i1) + 0.5) * dx)[None, None, :]
    t, d, n = axis.coords(z, y, x)
    t_top = float(np.dot(c - axis.point, axis.u))
    rods = (ndimage.gaussian_filter(raw.astype(np.float32), 1.0) > threshold) & (t > t_top + 1.5 * sigma + pix)
    # a ball, not a box: the gaps between the rods lying on the floor hold its air level
    use = ~_rod_reach(rods, 2.0 * sigma / pix + 2.0) & (d < r_p)
    if use.sum() < 100:
        return None
    v = unclip(raw, sample)[use]
    step = BIN * dz
    tt = t[use]
    t0 = tt.min()
    b = ((tt - t0) / step).astype(int)
    nb = int(b.max()) + 1
    e1, e2 = _basis(axis.u)
    ang = np.arctan2(np.tensordot(e2, n[:, use], axes=1), np.tensordot(e1, n[:, use], axes=1))
    s = ((ang + np.pi) / (2 * np.pi) * FLOOR_SECTORS).astype(int) % FLOOR_SECTORS
    key = s * nb + b
    sums = np.bincount(key, weights=v, minlength=FLOOR_SECTORS * nb).reshape(FLOOR_SECTORS, nb)
    cnts = np.bincount(key, minlength=FLOOR_SECTORS * nb).reshape(FLOOR_SECTORS, nb)
    tc = np.bincount(key, weights=tt, minlength=FLOOR_SECTORS * nb).reshape(FLOOR_SECTORS, nb) / np.maximum(cnts, 1)
    t_bot = t_top - (z_top - z_bot) / axis.u[0]
    guesses = [t_bot, t_top] if thin else [t_top]
    heights, contrasts = [], []
    for k in range(FLOOR_SECTORS):
        ok = cnts[k] >= 3
        if ok.sum() < 8:
            continue
        fit = fit_steps(tc[k, ok], sums[k, ok] / cnts[k, ok], guesses, sigma, weights=np.sqrt(cnts[k, ok]),
                        reach=max(3.0 * sigma, 3.0 * dz))
        if fit is None or fit.residual > 0.5:
            continue
        top = fit.edges[-1]
        # the top face: material below, air above
        if fit.levels[-1] < fit.levels[-2]:
            heights.append(top)
            contrasts.append(fit.levels[-2] - fit.levels[-1])
    if len(heights) < max(3, FLOOR_SECTORS // 2):
        return None
    h = np.array(heights)
    med = float(np.median(h))
    h = h[np.abs(h - med) < max(0.5 * dz, 3.0 * 1.4826 * float(np.median(np.abs(h - med))))]
    return float(np.mean(h)), float(np.std(h)), int(h.size), float(np.median(contrasts))


def _rough_wall(cont: Container):
    """The axis through the slab circles of :func:`.container.find_container` when the surface fit fails.

    ``(axis, radius, figures)`` with the tilt's standard error from the line
    fit (at least four slabs), or None.
    """
    f = cont.slabs
    if f is None or len(f) < 4 or not np.ptp(f[:, 0]) > 0:
        return None
    (sy, cy0), cov_y = np.polyfit(f[:, 0], f[:, 1], 1, cov=True)
    (sx, cx0), cov_x = np.polyfit(f[:, 0], f[:, 2], 1, cov=True)
    z = float(np.mean(f[:, 0]))
    axis = _Axis((z, cy0 + sy * z, cx0 + sx * z), (1.0, sy, sx))
    err = math.degrees(math.sqrt(0.5 * (cov_y[0, 0] + cov_x[0, 0])))
    res = np.hypot(f[:, 1] - (cy0 + sy * f[:, 0]), f[:, 2] - (cx0 + sx * f[:, 0]))
    return axis, cont.radius, {"wall_fit": "slab circles (the surface fit failed)", "wall_fit_residual": cont.residual,
                               "axis_fit_residual": float(np.sqrt(np.mean(res ** 2))), "axis_tilt_err_deg": err}


def refine_container(data: ArrayLike, spacing: Sequence[float], cont: Container, *, threshold: float,
                     sigma_vox: float) -> Container:
    """The container with its wall, axis and floor fitted to the grey values (in place, and returned).

    Parameters
    ----------
    data : (nz, ny, nx) array_like
        Grey values (or a paged view of them).
    spacing : (dz, dy, dx) sequence of float
        Voxel size, mm.
    cont : Container
        As :func:`.container.find_container` found it (a wall's slab fits, a rough floor).
    threshold : float
        Grey value between air and material (rods are told by it).
    sigma_vox : float
        The PSF width, voxels (NaN: one voxel is taken).

    Returns
    -------
    Container
        Options (a given radius or centre) are kept; the figures of the fits
        are in ``cont.fits``, with the container material's contrast over the
        air next to it as the steps fit it (``wall_contrast``, the median of
        the wall's profiles, at its inner face; ``floor_contrast``, of the
        floor's sectors).
    """
    pix = min(spacing[1:])
    sigma = (sigma_vox if math.isfinite(sigma_vox) and sigma_vox > 0 else 1.0) * min(spacing)
    cont.fits["surface_blur_vox"] = sigma / min(spacing)
    given_radius = cont.source.get("radius") == "option"
    given_center = cont.source.get("center") == "option"
    axis = _Axis((cont.floor, cont.center[0], cont.center[1]), VERTICAL)
    radius = cont.radius
    sample = None
    if cont.wall_found or cont.floor_found:
        sample = _air_sample(data, spacing, cont if math.isfinite(cont.radius) else Container(
            center=cont.center, radius=0.5 * min(data.shape[1] * spacing[1], data.shape[2] * spacing[2]),
            floor=0.0), threshold)
    if cont.wall_found and not given_center:
        wall = _fit_wall(data, spacing, cont, threshold, sigma, sample)
        if wall is None:
            wall = _rough_wall(cont)
        if wall is not None:
            axis, r_wall, figures = wall
            cont.fits.update(figures)
            cont.residual = figures["wall_fit_residual"]
            if not given_radius:
                radius = r_wall
            u = axis.u
            cont.tilt = math.degrees(math.acos(min(1.0, abs(float(u[0])))))
            # a tilt that moves no point of the container by a tenth of a voxel stays upright
            size = max(data.shape[0] * spacing[0], cont.radius)
            err = figures["axis_tilt_err_deg"]
            if math.radians(cont.tilt) * size < MIN_TILT_SHIFT * min(spacing):
                axis = _Axis(axis.point, VERTICAL)
                cont.source["axis"] = "upright (the tilt fitted moves the frame by less than a tenth of a voxel)"
            elif not cont.tilt > TILT_SIGMAS * err:  # NaN error (two slabs): no evidence either
                axis = _Axis(axis.point, VERTICAL)
                cont.source["axis"] = (f"upright (the tilt fitted, {cont.tilt:.2g} degrees, is within "
                                       f"{TILT_SIGMAS:g} standard errors of none)")
            else:
                cont.axis = tuple(float(v) for v in u)
                cont.source["axis"] = "wall (fitted surface)"
    if cont.floor_found:
        probe_r = radius if math.isfinite(radius) else 0.5 * min(data.shape[1] * spacing[1], data.shape[2] * spacing[2])
        floor = _fit_floor(data, spacing, cont, axis, probe_r, threshold, sigma, sample)
        if floor is not None:
            t_floor, rms, n, contrast = floor
            o = axis.point + t_floor * axis.u
            cont.fits.update({"floor_fit_residual": rms, "floor_sectors": n, "floor_contrast": contrast})
            cont.floor = float(o[0])
            if not given_center:
                cont.center = (float(o[1]), float(o[2]))
            cont.source["floor"] = "floor (fitted surface)"
        elif cont.wall_found and not given_center:
            o = axis.at_z(cont.floor)
            cont.center = (float(o[1]), float(o[2]))
    elif cont.wall_found and not given_center:
        o = axis.at_z(cont.floor)
        cont.center = (float(o[1]), float(o[2]))
    if math.isfinite(radius):
        cont.radius = float(radius)
    del pix
    return cont
