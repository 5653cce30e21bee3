"""Per-label geometry: centroid, principal axis, length, diameter, quality.

Everything is computed for all labels at once, in one pass over the label
volume per quantity (no Python loop over labels): per-label sums accumulated
by a threaded Numba kernel (one fused pass instead of ten
:func:`numpy.bincount` calls and their temporaries), or by
:func:`numpy.bincount` over z-slabs for small volumes. Coordinates are voxel centres in mm, image order ``(z, y, x)``:
voxel ``k`` spans ``[k, k+1] * dz`` so its centre is at ``(k + 0.5) * dz``.

The rod model: a solid cylinder of radius ``a`` and length ``L`` has axial
variance ``L**2 / 12`` and mean squared distance from its axis ``a**2 / 2``;
a spherocylinder's caps change the axial variance (:func:`length_from_variance`).
Diameters are measured on the middle half of each rod, where both shapes have
the full circular cross-section, per angular sector about the axis: the 25th
percentile of the sectors' radii, as blur fills the wedges along the contacts
with neighbours and widens the sectors they lie in. A bent rod's centre line
is a quadratic fitted to the centroids of its voxels in bins along its axis
(:func:`rod_geometry`); its length is along that line (:func:`arc_length` for
a length from the variance along the chord).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba
import numpy as np

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import ArrayLike

__all__ = ["LabelMoments", "label_sums", "moments_from_sums", "label_moments", "RodGeometry", "rod_geometry", "length_from_variance",
           "touches_edge", "axial_variance", "arc_length", "max_sagitta"]

#: Slab thickness (slices) for accumulating sums; bounds the temporary memory.
SLAB = 32


@dataclass
class LabelMoments:
    """Zeroth, first and second moments of labels ``1..n``.

    Attributes
    ----------
    count : (n,) float
        Voxels per label.
    centroid : (n, 3) float
        Mean voxel-centre position ``(z, y, x)`` in mm.
    cov : (n, 3, 3) float
        Covariance of the voxel-centre positions, mm^2.
    """

    count: np.ndarray
    centroid: np.ndarray
    cov: np.ndarray

    def principal(self) -> tuple[np.ndarray, np.ndarray]:
        """Eigenvalues (descending) and the principal axis (unit, ``(z, y, x)``) of each label.

        Returns
        -------
        eigenvalues : (n, 3) ndarray
            Of `cov`, mm^2, descending.
        axis : (n, 3) ndarray
            Unit eigenvector of the largest eigenvalue, ``(z, y, x)``.
        """
        w, v = np.linalg.eigh(self.cov)
        return w[:, ::-1], v[:, :, 2]


def _slab_coords(k0, k1, shape, spacing):
    dz, dy, dx = spacing
    z = (np.arange(k0, k1) + 0.5) * dz
    y = (np.arange(shape[1]) + 0.5) * dy
    x = (np.arange(shape[2]) + 0.5) * dx
    return z, y, x


def _iter_labelled(labels, spacing):
    """Yield ``(lab, z, y, x)`` of the labelled voxels, slab by slab (flat float64 arrays)."""
    nz, ny, nx = labels.shape
    for k0 in range(0, nz, SLAB):
        k1 = min(k0 + SLAB, nz)
        slab = labels[k0:k1]
        flat = np.flatnonzero(slab)
        if flat.size == 0:
            continue
        lab = slab.reshape(-1)[flat]
        kk, rem = np.divmod(flat, ny * nx)
        jj, ii = np.divmod(rem, nx)
        z, y, x = _slab_coords(k0, k1, labels.shape, spacing)
        yield lab, z[kk], y[jj], x[ii]


@numba.njit(parallel=True, cache=True)
def _sums_kernel(labels, n, dz, dy, dx, cen, ax, r2max, trim, chunks):
    """Moment sums per label (rows 0..n), voxels within sqrt(r2max) of the label's axis if `trim`."""
    nz, ny, nx = labels.shape
    chunks = max(1, min(nz, chunks))
    part = np.zeros((chunks, n + 1, 10))
    for c in numba.prange(chunks):
        for k in range(c * nz // chunks, (c + 1) * nz // chunks):
            z = (k + 0.5) * dz
            for j in range(ny):
                y = (j + 0.5) * dy
                for i in range(nx):
                    lab = labels[k, j, i]
                    if lab <= 0 or lab > n:
                        continue
                    x = (i + 0.5) * dx
                    if trim:
                        q = lab - 1
                        pz = z - cen[q, 0]
                        py = y - cen[q, 1]
                        px = x - cen[q, 2]
                        sp = pz * ax[q, 0] + py * ax[q, 1] + px * ax[q, 2]
                        if pz * pz + py * py + px * px - sp * sp > r2max[q]:
                            continue
                    o = part[c, lab]
                    o[0] += 1.0
                    o[1] += z
                    o[2] += y
                    o[3] += x
                    o[4] += z * z
                    o[5] += y * y
                    o[6] += x * x
                    o[7] += z * y
                    o[8] += z * x
                    o[9] += y * x
    out = np.zeros((n + 1, 10))
    for c in range(chunks):
        out += part[c]
    return out


@numba.njit(cache=True, inline="always")
def _touches_other(labels, k, j, i, lab):
    """A face neighbour of voxel ``(k, j, i)`` holds a label other than `lab` (not background)."""
    nz, ny, nx = labels.shape
    for dk, dj, di in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)):
        kk, jj, ii = k + dk, j + dj, i + di
        if 0 <= kk < nz and 0 <= jj < ny and 0 <= ii < nx:
            o = labels[kk, jj, ii]
            if o > 0 and o != lab:
                return True
    return False


@numba.njit(parallel=True, cache=True)
def _profile_kernel(labels, n, dz, dy, dx, cen, ax, e1, e2, coef, r2near, r2core, half_mid, nsec, r2bend, half_bend,
                    nbin, r2own, smooth, chunks):
    """Per label: [n_mid, sum r2 mid, n_all, sum r2 all, n_core, sum t core, sum t^2 core], per label and
    angular sector about the centre line (basis e1, e2): [n_mid, sum r2 mid], and per label and bin along
    the centre line: [n, sum s, sum p1, sum p2] of the voxels within sqrt(r2bend) of it, less those
    farther than sqrt(r2own) that touch another label (the blur-filled wedges along contacts).

    The centre line of label ``q`` is ``p1 = c0 + c1 s + c2 s^2``, ``p2 = c3 + c4 s + c5 s^2``
    (``coef[q]``; ``s`` along `ax` from `cen`, ``p1, p2`` along `e1`, `e2`); ``r2`` is the squared
    distance from its tangent at the voxel's ``s``, ``t`` the arc length to the voxel's foot point
    (to second order in the slope). Zero coefficients: the straight axis. About a curved centre line
    and with `smooth`, the core's voxels are weighted by ``(1 - r2 / r2core)^2`` (a hard edge about
    a centre line across the voxel grid takes a varying number of voxels along it).
    """
    nz, ny, nx = labels.shape
    chunks = max(1, min(nz, chunks))
    part = np.zeros((chunks, n + 1, 7))
    sec = np.zeros((chunks, n + 1, nsec, 2))
    bins = np.zeros((chunks, n + 1, nbin, 4))
    for c in numba.prange(chunks):
        for k in range(c * nz // chunks, (c + 1) * nz // chunks):
            z = (k + 0.5) * dz
            for j in range(ny):
                y = (j + 0.5) * dy
                for i in range(nx):
                    lab = labels[k, j, i]
                    if lab <= 0 or lab > n:
                        continue
                    x = (i + 0.5) * dx
                    q = lab - 1
                    pz = z - cen[q, 0]
                    py = y - cen[q, 1]
                    px = x - cen[q, 2]
                    sp = pz * ax[q, 0] + py * ax[q, 1] + px * ax[q, 2]
                    p1 = pz * e1[q, 0] + py * e1[q, 1] + px * e1[q, 2]
                    p2 = pz * e2[q, 0] + py * e2[q, 1] + px * e2[q, 2]
                    r2 = pz * pz + py * py + px * px - sp * sp
                    t = sp
                    sig = sp
                    q1 = p1
                    q2 = p2
                    cq = coef[q]
                    curved = False
                    if cq[1] != 0.0 or cq[2] != 0.0 or cq[4] != 0.0 or cq[5] != 0.0 or cq[0] != 0.0 or cq[3] != 0.0:
                        curved = True
                        y1 = cq[0] + (cq[1] + cq[2] * sp) * sp
                        y2 = cq[3] + (cq[4] + cq[5] * sp) * sp
                        d1 = cq[1] + 2.0 * cq[2] * sp
                        d2 = cq[4] + 2.0 * cq[5] * sp
                        q1 = p1 - y1
                        q2 = p2 - y2
                        w = 1.0 + d1 * d1 + d2 * d2
                        qd = q1 * d1 + q2 * d2
                        r2 = r2 - 2.0 * (p1 * y1 + p2 * y2) + y1 * y1 + y2 * y2 - qd * qd / w
                        sig = sp + qd / w
                        bb = cq[1] * cq[1] + cq[4] * cq[4]
                        bg = cq[1] * cq[2] + cq[4] * cq[5]
                        gg = cq[2] * cq[2] + cq[5] * cq[5]
                        t = sig + 0.5 * sig * (bb + sig * (2.0 * bg + sig * (4.0 / 3.0) * gg))
                    o = part[c, lab]
                    o[2] += 1.0
                    o[3] += r2
                    if r2 <= r2near[q] and abs(sig) < half_mid[q]:
                        o[0] += 1.0
                        o[1] += r2
                        a = np.arctan2(q2, q1)
                        b = int((a + np.pi) * (nsec / (2.0 * np.pi))) % nsec
                        sec[c, lab, b, 0] += 1.0
                        sec[c, lab, b, 1] += r2
                    if r2 <= r2core[q]:
                        wc = 1.0
                        if curved and smooth:
                            wc = 1.0 - r2 / r2core[q]
                            wc *= wc
                        o[4] += wc
                        o[5] += wc * t
                        o[6] += wc * t * t
                    hb = half_bend[q]
                    if r2 <= r2bend[q] and abs(sig) < hb:
                        if r2 > r2own[q] and _touches_other(labels, k, j, i, lab):
                            continue
                        b = min(nbin - 1, int((sig + hb) * (nbin / (2.0 * hb))))
                        ob = bins[c, lab, b]
                        ob[0] += 1.0
                        ob[1] += sp
                        ob[2] += p1
                        ob[3] += p2
    out = np.zeros((n + 1, 7))
    out_sec = np.zeros((n + 1, nsec, 2))
    out_bins = np.zeros((n + 1, nbin, 4))
    for c in range(chunks):
        out += part[c]
        out_sec += sec[c]
        out_bins += bins[c]
    return out, out_sec, out_bins


#: Angular sectors about a rod's axis for its diameter.
SECTORS = 16
#: Percentile of the sector radii taken as the radius.
SECTOR_QUANTILE = 25.0
#: Bins along a rod's centre line for its bend fit.
BEND_BINS = 12
#: A bend is reported when its curvature exceeds this many of its standard errors ...
BEND_SIGNIFICANCE = 3.0
#: ... and its sagitta this share of a voxel (the largest edge); else the rod is straight (``bend`` 0).
BEND_FLOOR = 0.15
#: Radius (over ``a``) of the smooth weight of a bent flat-ended rod's core, for its length.
BEND_CORE = 0.7
#: The bend fit takes the voxels within this many ``a`` of the centre line (a bent rod's
#: cross-section lies off its straight axis) ...
BEND_NEAR = 1.3
#: ... less those farther than this many ``a`` that touch another label (the blur-filled
#: wedges along the contacts with neighbours).
BEND_CONTACT = 1.0
#: Largest half angle (radians) of a centre line's arc: a quarter circle, as the renderer's.
MAX_BEND_ANGLE = 0.5 * np.pi


def _perpendicular_basis(axis):
    """Two unit vectors ``(n, 3)`` perpendicular to each axis and to each other."""
    ref = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(axis, ref)
    e1 /= np.maximum(np.linalg.norm(e1, axis=1, keepdims=True), 1e-300)
    e2 = np.cross(axis, e1)
    return np.ascontiguousarray(e1), np.ascontiguousarray(e2)


def _chunks() -> int:
    return 4 * numba.get_num_threads()


#: Below this many voxels, NumPy's bincount beats the threaded kernel's start-up.
SMALL = 2_000_000


def _sums_numpy(labels, n, spacing, cen=None, ax=None, r2max=None):
    m = n + 1
    sums = np.zeros((10, m))
    for lab, z, y, x in _iter_labelled(labels, spacing):
        if cen is not None:
            i = lab - 1
            dz, dy, dx = z - cen[i, 0], y - cen[i, 1], x - cen[i, 2]
            sp = dz * ax[i, 0] + dy * ax[i, 1] + dx * ax[i, 2]
            keep = dz * dz + dy * dy + dx * dx - sp * sp <= r2max[i]
            lab, z, y, x = lab[keep], z[keep], y[keep], x[keep]
        for i, w in enumerate((None, z, y, x, z * z, y * y, x * x, z * y, z * x, y * x)):
            sums[i] += np.bincount(lab, weights=w, minlength=m)[:m]
    return sums[:, 1:].T.copy()


def _sums(labels, n, spacing, cen=None, ax=None, r2max=None):
    if labels.size < SMALL:
        return _sums_numpy(labels, n, spacing, cen, ax, r2max)
    lab = np.ascontiguousarray(labels)
    if lab.dtype.kind not in "iu":
        lab = lab.astype(np.int32)
    trim = cen is not None
    if not trim:
        cen = ax = np.zeros((1, 3))
        r2max = np.zeros(1)
    return _sums_kernel(lab, int(n), float(spacing[0]), float(spacing[1]), float(spacing[2]),
                        np.ascontiguousarray(cen, dtype=np.float64), np.ascontiguousarray(ax, dtype=np.float64),
                        np.ascontiguousarray(r2max, dtype=np.float64), trim, _chunks())[1:]


def label_sums(labels: np.ndarray, n: int | None = None, *,
               spacing: Sequence[float] = (1.0, 1.0, 1.0)) -> np.ndarray:
    """Raw moment sums of labels ``1..n``: shape ``(n, 10)``.

    Columns: count, sum z, y, x, sum zz, yy, xx, zy, zx, yx (voxel centres, mm).
    Sums are additive, so the moments of a union of labels are the sums of
    their rows (:func:`moments_from_sums`).

    Parameters
    ----------
    labels : (nz, ny, nx) int ndarray
        0 is background; labels ``1..n``.
    n : int, optional
        Highest label (default ``labels.max()``).
    spacing : (dz, dy, dx)
        Voxel size in mm.

    Returns
    -------
    (n, 10) float64 ndarray
        Row ``i`` for label ``i + 1``; counts in voxels, sums in mm and mm^2.
    """
    if n is None:
        n = int(labels.max()) if labels.size else 0
    return _sums(labels, n, spacing)


def moments_from_sums(sums: ArrayLike) -> LabelMoments:
    """:class:`LabelMoments` from rows of :func:`label_sums`.

    Parameters
    ----------
    sums : (n, 10) or (10,) array_like
        Rows of :func:`label_sums` (or sums of rows, for unions of labels).

    Returns
    -------
    LabelMoments
        Rows with count 0 get a NaN centroid and a zero covariance.
    """
    sums = np.atleast_2d(sums)
    cnt = sums[:, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = sums[:, 1:4] / cnt[:, None]
        ezz, eyy, exx, ezy, ezx, eyx = (sums[:, 4:] / cnt[:, None]).T
    mz, my, mx = mean.T
    n = len(cnt)
    cov = np.empty((n, 3, 3))
    cov[:, 0, 0] = ezz - mz * mz
    cov[:, 1, 1] = eyy - my * my
    cov[:, 2, 2] = exx - mx * mx
    cov[:, 0, 1] = cov[:, 1, 0] = ezy - mz * my
    cov[:, 0, 2] = cov[:, 2, 0] = ezx - mz * mx
    cov[:, 1, 2] = cov[:, 2, 1] = eyx - my * mx
    cov[cnt == 0] = 0.0
    return LabelMoments(count=cnt, centroid=mean, cov=cov)


def label_moments(labels: np.ndarray, n: int | None = None, *,
                  spacing: Sequence[float] = (1.0, 1.0, 1.0)) -> LabelMoments:
    """Moments of every label of a label volume at once.

    Parameters
    ----------
    labels, n, spacing
        As in :func:`label_sums`.

    Returns
    -------
    LabelMoments
        Labels with no voxel get count 0 and a NaN centroid.
    """
    return moments_from_sums(label_sums(labels, n, spacing=spacing))


def length_from_variance(var_axial: ArrayLike, radius: ArrayLike, shape: str = "cylinder") -> np.ndarray:
    """End-to-end length of a solid rod from its axial variance.

    Parameters
    ----------
    var_axial : array_like
        Variance of the position along the axis, mm^2.
    radius : array_like
        Rod radius ``a``, mm (broadcast to `var_axial`).
    shape : {'cylinder', 'spherocylinder'}
        Cylinder: ``L = sqrt(12 var)``. Spherocylinder (core ``l``, caps of
        radius ``a``): the exact moment ratio, inverted by Newton iteration.

    Returns
    -------
    float64 ndarray
        Length ``L``, mm, of the shape of `var_axial`.
    """
    var = np.asarray(var_axial, dtype=np.float64)
    a = np.broadcast_to(np.asarray(radius, dtype=np.float64), var.shape)
    if shape == "cylinder":
        return np.sqrt(12.0 * np.maximum(var, 0.0))
    # Spherocylinder: V = pi a^2 l + 4/3 pi a^3;
    # M2 = pi a^2 l^3/12 + 2 pi (l^2 a^3/6 + l a^4/4 + 2 a^5/15).
    def f(l):
        vol = a * a * l + 4.0 / 3.0 * a**3
        m2 = a * a * l**3 / 12.0 + 2.0 * (l * l * a**3 / 6.0 + l * a**4 / 4.0 + 2.0 * a**5 / 15.0)
        return m2 / vol - var

    l = np.maximum(np.sqrt(12.0 * np.maximum(var, 0.0)) - 2.0 * a, 0.0)
    for _ in range(40):
        h = 1e-6 * np.maximum(l, a)
        d = (f(l + h) - f(l - h)) / (2 * h)
        step = f(l) / np.where(d > 0, d, 1.0)
        l = np.maximum(l - step, 0.0)
        if np.all(np.abs(step) < 1e-10 * np.maximum(a, 1e-12)):
            break
    return l + 2.0 * a


def _arc_half_angle(half_length, sagitta):
    """Half angle of an arc of half length ``h`` and sagitta ``s`` (``s = R (1 - cos(h / R))``, bisection)."""
    ratio = np.asarray(sagitta, dtype=np.float64) / np.maximum(half_length, 1e-300)
    lo, hi = np.zeros_like(ratio), np.full_like(ratio, MAX_BEND_ANGLE)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        below = (1.0 - np.cos(mid)) / np.maximum(mid, 1e-300) < ratio
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def axial_variance(length: ArrayLike, radius: ArrayLike, shape: str = "cylinder", *,
                   sagitta: ArrayLike = 0.0) -> np.ndarray:
    """Variance along its chord of a solid rod's volume, bent into a circular arc.

    The centre line (between the end faces' centres, or the caps' centres of
    a spherocylinder) is an arc of sagitta ``s``; the body is a torus sector
    with flat ends in the planes through the bend axis, or with hemispherical
    caps on the arc's ends. Straight (``s = 0``): ``L^2 / 12`` for a cylinder.

    Parameters
    ----------
    length : array_like
        End-to-end length along the centre line, mm.
    radius : array_like
        Rod radius ``a``, mm.
    shape : {'cylinder', 'spherocylinder'}
    sagitta : array_like
        Sagitta of the centre line, mm (0: straight).

    Returns
    -------
    float64 ndarray
        mm^2.
    """
    L, a, sag = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (length, radius, sagitta)))
    l = np.maximum(L - 2.0 * a if shape == "spherocylinder" else L, 0.0)
    phi = np.where(sag > 0, _arc_half_angle(0.5 * l, sag), 0.0)
    # the tube, x = (R + w) sin(phi) over the volume element (R + w) dA dphi, R = l / (2 phi):
    # M = pi a^2 (R^3 + 3 R a^2 / 4) (phi - sin(2 phi) / 2) = pi a^2 (l^3 / 8 + 3 a^2 l phi^2 / 8) g,
    # g = (phi - sin(2 phi) / 2) / phi^3 (2/3 when straight)
    p2 = phi * phi
    with np.errstate(invalid="ignore", divide="ignore"):
        g = np.where(phi < 0.1, 2.0 / 3.0 * (1.0 - p2 / 5.0 + 2.0 * p2 * p2 / 35.0),
                     (phi - 0.5 * np.sin(2.0 * phi)) / np.maximum(phi, 1e-300) ** 3)
    m_tube = np.pi * a * a * (l**3 / 8.0 + 0.375 * a * a * l * p2) * g
    v_tube = np.pi * a * a * l
    with np.errstate(invalid="ignore", divide="ignore"):
        if shape != "spherocylinder":
            return m_tube / v_tube
        # each cap: a hemisphere on an arc end P (x = R sin(phi)) facing along its tangent (x part cos(phi))
        v_cap = 2.0 / 3.0 * np.pi * a**3
        px = 0.5 * l * np.sinc(phi / np.pi)
        m_cap = v_cap * px * px + 2.0 * px * v_cap * 0.375 * a * np.cos(phi) + 2.0 / 15.0 * np.pi * a**5
        return (m_tube + 2.0 * m_cap) / (v_tube + 2.0 * v_cap)


def arc_length(length: ArrayLike, radius: ArrayLike, sagitta: ArrayLike, shape: str = "cylinder") -> np.ndarray:
    """The length along the centre line of a bent rod measured as a straight one from its axial variance.

    A length from :func:`length_from_variance` (a straight rod's) holds the
    variance along the chord; this is the length of a rod of sagitta `sagitta`
    holding the same variance (:func:`axial_variance`), by fixed-point
    iteration (the variance is nearly ``L^2``).

    Parameters
    ----------
    length : array_like
        Length of the straight rod of that variance, mm.
    radius : array_like
        Rod radius, mm.
    sagitta : array_like
        Sagitta of the centre line, mm (0: `length` as it is).
    shape : {'cylinder', 'spherocylinder'}

    Returns
    -------
    float64 ndarray
        mm; NaN where `length` is.
    """
    L0, a, sag = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (length, radius, sagitta)))
    bent = np.isfinite(L0) & (L0 > 0) & np.isfinite(sag) & (sag > 0)
    out = L0.copy()
    if not bent.any():
        return out
    L0b, ab, sb = L0[bent], a[bent], sag[bent]
    var = axial_variance(L0b, ab, shape)
    L = L0b.copy()
    for _ in range(30):
        v = axial_variance(L, ab, shape, sagitta=np.minimum(sb, 0.99 * max_sagitta(L, ab, shape)))
        L_new = L * np.sqrt(var / np.maximum(v, 1e-300))
        done = np.all(np.abs(L_new - L) <= 1e-10 * L)
        L = L_new
        if done:
            break
    out[bent] = L
    return out


def max_sagitta(length: ArrayLike, radius: ArrayLike, shape: str = "cylinder") -> np.ndarray:
    """The largest sagitta of a rod's centre line: an arc turning a quarter circle each side of its middle.

    Parameters
    ----------
    length : array_like
        End-to-end length along the centre line, mm.
    radius : array_like
        Rod radius, mm (a spherocylinder's centre line is ``length - 2 radius``).
    shape : {'cylinder', 'spherocylinder'}

    Returns
    -------
    float64 ndarray
        mm (:data:`MAX_BEND_ANGLE`, as :func:`xraypack.synth.rasterise.bend_geometry` allows).
    """
    length, radius = np.asarray(length, dtype=np.float64), np.asarray(radius, dtype=np.float64)
    l = length - 2.0 * radius if shape == "spherocylinder" else length
    return 0.5 * np.maximum(l, 0.0) * (1.0 - np.cos(MAX_BEND_ANGLE)) / MAX_BEND_ANGLE


def _bend_fit(bins, half, *, ends=True, min_voxels=3):
    """Quadratic fit of the centre line from the bins' centroids, per label.

    Returns the coefficients ``(n, 6)`` (``p1 = c0 + c1 s + c2 s^2``, ``p2`` in
    ``c3..c5``), the curvature vector ``(n, 2)`` (``2 (c2, c5)``), its
    standard error ``(n,)`` (per component, from the bins' scatter about the
    fit) and the bins used.
    """
    n = bins.shape[0]
    cnt = bins[:, :, 0]
    use = cnt >= min_voxels
    if not ends:
        use[:, [0, -1]] = False
    with np.errstate(invalid="ignore", divide="ignore"):
        sb = np.where(use, bins[:, :, 1] / cnt, 0.0)
        pb = np.where(use[..., None], bins[:, :, 2:4] / cnt[..., None], 0.0)
    w = np.where(use, cnt, 0.0)
    h = np.where(half > 0, half, 1.0)[:, None]
    u = sb / h
    X = np.stack([np.ones_like(u), u, u * u], axis=-1)           # (n, nb, 3)
    A = np.einsum("nb,nbi,nbj->nij", w, X, X)
    B = np.einsum("nb,nbi,nbk->nik", w, X, pb)
    m = use.sum(axis=1)
    ok = (m >= 6) & (np.abs(np.linalg.det(A)) > 1e-12 * np.maximum(w.sum(axis=1), 1.0) ** 3)
    theta = np.zeros((n, 3, 2))
    Ainv = np.zeros((n, 3, 3))
    if ok.any():
        Ainv[ok] = np.linalg.inv(A[ok])
        theta[ok] = Ainv[ok] @ B[ok]
    res = pb - np.einsum("nbi,nik->nbk", X, theta)
    chi2 = np.einsum("nb,nbk,nbk->n", w, res, res)
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma2 = chi2 / np.maximum(2 * (m - 3), 1)
        se = np.sqrt(np.maximum(sigma2 * Ainv[:, 2, 2], 0.0)) / h[:, 0] ** 2 * 2.0
    hh = h[:, 0]
    coef = np.column_stack([theta[:, 0, 0], theta[:, 1, 0] / hh, theta[:, 2, 0] / hh**2,
                            theta[:, 0, 1], theta[:, 1, 1] / hh, theta[:, 2, 1] / hh**2])
    coef[~ok] = 0.0
    kappa = 2.0 * np.column_stack([coef[:, 2], coef[:, 5]])
    se = np.where(ok, se, np.inf)
    return coef, kappa, se, ok


def _sagitta_from_curvature(kappa, fit_half, arc_half):
    """Sagitta of an arc of half length `arc_half` whose parabola fit over ``+-fit_half`` has curvature `kappa`.

    A parabola fitted to a circular arc of radius ``R`` over a chord ``c``
    reads the curvature ``(1 + 3 c^2 / (28 R^2)) / R``.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        R = 1.0 / kappa
        for _ in range(3):
            R = (1.0 + 3.0 / 28.0 * (2.0 * fit_half / R) ** 2) / kappa
        phi = np.minimum(arc_half / R, MAX_BEND_ANGLE)
        sag = R * (1.0 - np.cos(phi))
    return np.where(np.isfinite(sag) & (kappa > 0), sag, 0.0)


def _bent(kappa, se, fit_half, arc_half, floor):
    """Labels whose fitted curvature is significant (:data:`BEND_SIGNIFICANCE`) and whose sagitta exceeds `floor` (mm)."""
    k = np.hypot(kappa[:, 0], kappa[:, 1])
    with np.errstate(invalid="ignore"):
        sig = np.isfinite(k) & (k > BEND_SIGNIFICANCE * se)
    return sig & (_sagitta_from_curvature(np.where(sig, k, 0.0), fit_half, arc_half) > floor)


def touches_edge(labels: np.ndarray, n: int) -> np.ndarray:
    """Boolean per label ``1..n``: has a voxel on one of the six faces of the volume.

    Parameters
    ----------
    labels : (nz, ny, nx) int ndarray
        0 is background.
    n : int
        Highest label (no label may exceed it).

    Returns
    -------
    (n,) bool ndarray
        Entry ``i`` for label ``i + 1``.
    """
    faces = [labels[0], labels[-1], labels[:, 0], labels[:, -1], labels[:, :, 0], labels[:, :, -1]]
    hit = np.zeros(n + 1, dtype=bool)
    for f in faces:
        hit[np.unique(f)] = True
    return hit[1:]


@dataclass
class RodGeometry:
    """Rod parameters of labels ``1..n`` (image order ``(z, y, x)``, mm).

    Attributes
    ----------
    center, axis : (n, 3)
        Centroid and unit principal axis.
    length, diameter : (n,)
        From the moments of the rod model (see the module docstring).
    n_voxels : (n,)
        Voxels of each label.
    fill : (n,)
        Label volume over ``pi a^2 L`` (1 for a whole cylinder).
    residual : (n,)
        RMS distance of the label's voxels from the rod surface model, over ``a``:
        ``|sqrt(2 <r^2>) - a| / a`` on the whole label (0 for a perfect rod).
    edge : (n,) bool
        Touches a face of the volume (the rod may be cut).
    material : (n,), optional
        Material volume (mm^3) from the calibrated grey values (:mod:`.material`).
    material_length : (n,), optional
        Length (mm) from the material's axial variance less the PSF's (:mod:`.material`),
        as a straight rod's (:func:`arc_length` gives a bent rod's).
    bend : (n,), optional
        Sagitta (mm) of the centre line, 0 when not significant (:data:`BEND_SIGNIFICANCE`,
        :data:`BEND_FLOOR`); a bent rod's `length` is along its centre line, its
        `axis` its chord's and its `center` its body's centroid.
    bend_dir : (n, 3), optional
        Unit vector from the chord to the arc (``(z, y, x)``, across the axis); 0 for a straight rod.
    """

    center: np.ndarray
    axis: np.ndarray
    length: np.ndarray
    diameter: np.ndarray
    n_voxels: np.ndarray
    fill: np.ndarray
    residual: np.ndarray
    edge: np.ndarray
    material: np.ndarray | None = None
    material_length: np.ndarray | None = None
    bend: np.ndarray | None = None
    bend_dir: np.ndarray | None = None


def _last_moments(acc: np.ndarray, perp: np.ndarray, var_axis: np.ndarray):
    """``(a, r2_all, var_s, count)`` from the last pass' sums (`perp`, `var_axis`: the first moments' fallbacks)."""
    acc = acc.T
    with np.errstate(invalid="ignore", divide="ignore"):
        r2_mid = acc[1, 1:] / acc[0, 1:]
        r2_all = acc[3, 1:] / acc[2, 1:]
        var_s = acc[6, 1:] / acc[4, 1:] - (acc[5, 1:] / acc[4, 1:]) ** 2
    r2_mid = np.where(acc[0, 1:] > 0, r2_mid, perp)
    var_s = np.where(acc[4, 1:] > 0, var_s, var_axis)
    return np.sqrt(2.0 * np.maximum(r2_mid, 0.0)), r2_all, var_s, acc[2, 1:].copy()


def _sector_radius(sec: np.ndarray, a: np.ndarray) -> np.ndarray:
    """The diameter's radius: a low percentile over angular sectors of ``sqrt(2 <r^2>)`` (`a` where a sector is empty).

    Blur-filled wedges along the contacts with neighbours widen the sectors
    they lie in (the fill and the length keep the all-round radius `a`).
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        a_sec = np.sqrt(2.0 * sec[1:, :, 1] / sec[1:, :, 0])
    full = (sec[1:, :, 0] >= 4).all(axis=1)
    return np.where(full, np.percentile(np.where(np.isfinite(a_sec), a_sec, 0.0), SECTOR_QUANTILE, axis=1), a)


def rod_geometry(labels: np.ndarray, n: int | None = None, *, spacing: Sequence[float] = (1.0, 1.0, 1.0),
                 radius_hint: float | None = None, shape: str = "cylinder",
                 init: LabelMoments | None = None) -> RodGeometry:
    """Centre, axis, length and diameter of every label, as rods.

    A first pass gives each label's centroid and principal axis; two more keep
    only voxels within ``1.3 a`` and then ``0.9 a`` of the axis found so far
    (voxels flooded in from a touching neighbour lie near the rod's surface)
    and give the centre and axis; a last pass measures, about that axis, the
    axial variance (length, :func:`length_from_variance`), the mean squared
    distance from the axis on the middle half of the rod (diameter) and the
    bend: a quadratic fitted to the centroids of the voxels within
    :data:`BEND_NEAR` ``a`` of the axis (less those beyond :data:`BEND_CONTACT`
    ``a`` that touch another label) in :data:`BEND_BINS` bins along it. A bend whose curvature
    exceeds :data:`BEND_SIGNIFICANCE` standard errors (from the bins' scatter
    about the fit) and whose sagitta exceeds :data:`BEND_FLOOR` voxel is kept:
    the pass is made again about the fitted centre line, which gives the
    length along it (the arc), the diameter, the centroid and the chord.

    Parameters
    ----------
    labels : (nz, ny, nx) int ndarray
        0 is background; labels ``1..n``.
    n : int, optional
        Highest label (default ``labels.max()``).
    spacing : (dz, dy, dx) sequence of float
        Voxel size, mm.
    radius_hint : float, optional
        Expected rod radius in mm, for the trimming; default: from the first pass.
    shape : {'cylinder', 'spherocylinder'}
        Rod end shape, for the length (:func:`length_from_variance`) and the fill.
    init : LabelMoments, optional
        Moments of the markers the labels were flooded from (rod cores): their
        centroid and axis replace the first two passes, so that voxels flooded
        in from a neighbour never bias the starting axis (used only with
        `radius_hint`).

    Returns
    -------
    RodGeometry
    """
    if n is None:
        n = int(labels.max()) if labels.size else 0
    if init is not None and radius_hint is not None:
        m1 = init
        count = None  # from the last pass
    else:
        m1 = label_moments(labels, n, spacing=spacing)
        count = m1.count
    w, axis = m1.principal()
    perp = np.maximum(w[:, 1] + w[:, 2], 0.0)
    a_est = np.sqrt(2.0 * perp)
    if radius_hint is None:
        good = m1.count > 0
        a_trim = np.full(n, np.median(a_est[good]) if good.any() else 1.0)
    else:
        a_trim = np.full(n, float(radius_hint))
    c1 = m1.centroid

    def project(lab, z, y, x, c, u):
        i = lab - 1
        dz, dy, dx = z - c[i, 0], y - c[i, 1], x - c[i, 2]
        s = dz * u[i, 0] + dy * u[i, 1] + dx * u[i, 2]
        r2 = dz * dz + dy * dy + dx * dx - s * s
        return i, s, r2

    def trimmed(c, u, factor, fallback):
        c = np.where(np.isfinite(c), c, 0.0)
        m = moments_from_sums(_sums(labels, n, spacing, c, u, (factor * a_trim) ** 2))
        bad = m.count < 0.3 * fallback.count
        m.count[bad], m.centroid[bad], m.cov[bad] = fallback.count[bad], fallback.centroid[bad], fallback.cov[bad]
        return m

    # Drop voxels flooded in from touching neighbours: first loosely (1.3 a),
    # then to the inside of the rod (0.9 a), which no contact reaches.
    if init is not None and radius_hint is not None:
        # twice: a core pulled towards a blur-filled contact converges in two steps
        m3 = trimmed(c1, axis, 0.9, m1)
        m3 = trimmed(m3.centroid, m3.principal()[1], 0.9, m3)
    else:
        m2 = trimmed(c1, axis, 1.3, m1)
        _, axis2 = m2.principal()
        m3 = trimmed(m2.centroid, axis2, 0.9, m2)
    _, axis3 = m3.principal()
    c3 = m3.centroid

    # Last pass, about the final axis: axial variance (r < a / 2 for flat
    # ends, r < 1.3 a for round ones) for the length, <r^2> on the middle half
    # for the diameter, <r^2> of all voxels, and the centroids of the voxels
    # within BEND_NEAR a of it (less the contacts' wedges) in bins along it, for
    # the bend. A rod found bent has the pass again about its fitted centre line.
    half = 0.5 * np.sqrt(12.0 * np.maximum(m3.principal()[0][:, 0], 0.0))
    # (r < a / 2 for flat ends: blur rounds the rims of flat ends, not their centres)
    core = 0.5 if shape == "cylinder" else 1.3
    c3f = np.where(np.isfinite(c3), c3, 0.0)
    axis3f = np.ascontiguousarray(np.where(np.isfinite(axis3), axis3, [[1.0, 0.0, 0.0]]))
    e1, e2 = _perpendicular_basis(axis3f)
    lab = np.ascontiguousarray(labels)
    half_bins = np.ascontiguousarray(np.where(np.isfinite(half), half, 0.0))

    def profile(coef, core):
        return _profile_kernel(lab, int(n), float(spacing[0]), float(spacing[1]), float(spacing[2]), c3f, axis3f,
                               e1, e2, np.ascontiguousarray(coef), (1.3 * a_trim) ** 2, (core * a_trim) ** 2,
                               0.5 * half, SECTORS, (BEND_NEAR * a_trim) ** 2, half_bins, BEND_BINS,
                               (BEND_CONTACT * a_trim) ** 2, shape == "cylinder", _chunks())

    floor = BEND_FLOOR * float(max(spacing))
    # about the straight axis, the end bins left out (a bent rod's end faces are tilted
    # to its axis, and their slices lean to the outside of the arc)
    acc, sec, bins = profile(np.zeros((n, 6)), core)
    coef, kappa, se, _ = _bend_fit(bins[1:], half_bins, ends=False)
    arc_half = half_bins - (a_trim if shape == "spherocylinder" else 0.0)
    bent = _bent(kappa, se, half_bins, arc_half, floor)
    if bent.any():
        # about the fitted centre line, every bin (its slices are across the centre line);
        # a flat-ended rod's length from its core weighted smoothly out to BEND_CORE a
        rows = np.flatnonzero(bent) + 1
        acc2, sec2, bins2 = profile(np.where(bent[:, None], coef, 0.0), BEND_CORE if shape == "cylinder" else core)
        acc[rows], sec[rows], bins[rows] = acc2[rows], sec2[rows], bins2[rows]
        coef2, kappa2, se2, _ = _bend_fit(bins[1:], half_bins)
        coef[bent], kappa[bent], se[bent] = coef2[bent], kappa2[bent], se2[bent]
    a, r2_all, var_s, counted = _last_moments(acc, perp, w[:, 0])
    count = counted if count is None else count
    a_diam = _sector_radius(sec, a)
    length = length_from_variance(var_s, a, shape)
    arc_half = 0.5 * length - (a if shape == "spherocylinder" else 0.0)
    bent &= _bent(kappa, se, half_bins, arc_half, floor)
    k = np.hypot(kappa[:, 0], kappa[:, 1])
    sagitta = np.where(bent, _sagitta_from_curvature(k, half_bins, arc_half), 0.0)
    bend_dir = np.zeros((n, 3))
    center, axis = c3, axis3
    if bent.any():
        b = np.flatnonzero(bent)
        with np.errstate(invalid="ignore", divide="ignore"):
            d = -(kappa[b, :1] * e1[b] + kappa[b, 1:] * e2[b]) / k[b, None]
            # the chord through the fitted centre line's ends, and the centroid of the voxels about it
            u = axis3f[b] + coef[b, 1:2] * e1[b] + coef[b, 4:5] * e2[b]
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            m = bins[b + 1].sum(axis=1)
            mean = m[:, 1:] / m[:, :1]
        d -= np.sum(d * u, axis=1, keepdims=True) * u
        bend_dir[b] = d / np.linalg.norm(d, axis=1, keepdims=True)
        center, axis = c3.copy(), axis3.copy()
        center[b] = c3f[b] + mean[:, :1] * axis3f[b] + mean[:, 1:2] * e1[b] + mean[:, 2:3] * e2[b]
        axis[b] = u
    voxel_volume = float(np.prod(spacing))
    with np.errstate(invalid="ignore", divide="ignore"):
        model_volume = np.pi * a * a * length
        if shape == "spherocylinder":
            model_volume = np.pi * a * a * (length - 2 * a) + 4.0 / 3.0 * np.pi * a**3
        fill = count * voxel_volume / model_volume
        residual = np.abs(np.sqrt(2.0 * np.maximum(r2_all, 0.0)) - a) / a
    return RodGeometry(
        center=center, axis=axis, length=length, diameter=2.0 * a_diam, n_voxels=count,
        fill=fill, residual=residual, edge=touches_edge(labels, n), bend=sagitta, bend_dir=bend_dir,
    )
