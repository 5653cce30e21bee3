"""Rod axes and centres from the grey values around each rod, not from its label's voxels.

A label's principal axis is biased by where the flood drew its boundary
against touching rods, and trimming it to a cylinder about its own axis does
not correct that (a cylinder about an axis has that axis). At a few voxels per
diameter the error is about a degree. Here every voxel within ``reach`` of a
rod's axis segment (its radius plus the PSF's reach) that lies nearer that
axis than any other rod's is that rod's, weighted by its calibrated grey value
(air 0, rod 1): the grey-weighted centroid and principal axis of those voxels
replace the label's, in two rounds (each rod's neighbours as found in the
round before). Partial voxels count by their material and the noise averages
out, so the axis comes from the rod's whole surface. The pipeline takes only
the axes, below ``AXIS_FIT_BELOW`` voxels per diameter (the centres stay the
labels': an error in the air level moves a centroid of a region cut by its
neighbours, not its axis).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from scipy.spatial import cKDTree

__all__ = ["refine_axes", "REACH_VOXELS", "MAX_TURN_DEG", "AXIS_FIT_BELOW"]

#: Voxels per rod diameter below which the pipeline takes these axes (above it the label's are as good:
#: 0.17 degree at 16 voxels per diameter).
AXIS_FIT_BELOW = 12.0

#: Voxels beyond the rod radius that still count (the PSF's reach at a blur of about a voxel).
REACH_VOXELS = 1.5
#: A refined axis turned further than this (degrees) from the label's is not taken (a label not one rod).
MAX_TURN_DEG = 10.0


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
        lo = np.empty(3, np.int64)
        hi = np.empty(3, np.int64)
        dims = (nz, ny, nx)
        for d in range(3):
            e = h * abs(u[d]) + reach
            lo[d] = max(0, int(math.floor((c[d] - e) / sp[d] - 0.5)))
            hi[d] = min(dims[d] - 1, int(math.ceil((c[d] + e) / sp[d] - 0.5)))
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
