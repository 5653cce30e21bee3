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
with neighbours and widens the sectors they lie in.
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
           "touches_edge"]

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


@numba.njit(parallel=True, cache=True)
def _profile_kernel(labels, n, dz, dy, dx, cen, ax, e1, e2, r2near, r2core, half_mid, nsec, chunks):
    """Per label: [n_mid, sum r2 mid, n_all, sum r2 all, n_core, sum s core, sum s^2 core],
    and per label and angular sector about the axis (basis e1, e2): [n_mid, sum r2 mid]."""
    nz, ny, nx = labels.shape
    chunks = max(1, min(nz, chunks))
    part = np.zeros((chunks, n + 1, 7))
    sec = np.zeros((chunks, n + 1, nsec, 2))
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
                    r2 = pz * pz + py * py + px * px - sp * sp
                    o = part[c, lab]
                    o[2] += 1.0
                    o[3] += r2
                    if r2 <= r2near[q] and abs(sp) < half_mid[q]:
                        o[0] += 1.0
                        o[1] += r2
                        t = np.arctan2(pz * e2[q, 0] + py * e2[q, 1] + px * e2[q, 2],
                                       pz * e1[q, 0] + py * e1[q, 1] + px * e1[q, 2])
                        b = int((t + np.pi) * (nsec / (2.0 * np.pi))) % nsec
                        sec[c, lab, b, 0] += 1.0
                        sec[c, lab, b, 1] += r2
                    if r2 <= r2core[q]:
                        o[4] += 1.0
                        o[5] += sp
                        o[6] += sp * sp
    out = np.zeros((n + 1, 7))
    out_sec = np.zeros((n + 1, nsec, 2))
    for c in range(chunks):
        out += part[c]
        out_sec += sec[c]
    return out, out_sec


#: Angular sectors about a rod's axis for its diameter.
SECTORS = 16
#: Percentile of the sector radii taken as the radius.
SECTOR_QUANTILE = 25.0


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
        Length (mm) from the material's axial variance less the PSF's (:mod:`.material`).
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


def rod_geometry(labels: np.ndarray, n: int | None = None, *, spacing: Sequence[float] = (1.0, 1.0, 1.0),
                 radius_hint: float | None = None, shape: str = "cylinder",
                 init: LabelMoments | None = None) -> RodGeometry:
    """Centre, axis, length and diameter of every label, as rods.

    A first pass gives each label's centroid and principal axis; two more keep
    only voxels within ``1.3 a`` and then ``0.9 a`` of the axis found so far
    (voxels flooded in from a touching neighbour lie near the rod's surface)
    and give the centre and axis; a last pass measures, about that axis, the
    axial variance (length, :func:`length_from_variance`) and the mean squared
    distance from the axis on the middle half of the rod (diameter).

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
    # for the diameter, <r^2> of all voxels.
    half = 0.5 * np.sqrt(12.0 * np.maximum(m3.principal()[0][:, 0], 0.0))
    # (r < a / 2 for flat ends: blur rounds the rims of flat ends, not their centres)
    core = 0.5 if shape == "cylinder" else 1.3
    c3f = np.where(np.isfinite(c3), c3, 0.0)
    e1, e2 = _perpendicular_basis(np.where(np.isfinite(axis3), axis3, [[1.0, 0.0, 0.0]]))
    acc, sec = _profile_kernel(np.ascontiguousarray(labels), int(n), float(spacing[0]), float(spacing[1]),
                               float(spacing[2]), c3f, np.ascontiguousarray(axis3), e1, e2, (1.3 * a_trim) ** 2,
                               (core * a_trim) ** 2, 0.5 * half, SECTORS, _chunks())
    acc = acc.T
    with np.errstate(invalid="ignore", divide="ignore"):
        r2_mid = acc[1, 1:] / acc[0, 1:]
        r2_all = acc[3, 1:] / acc[2, 1:]
        var_s = acc[6, 1:] / acc[4, 1:] - (acc[5, 1:] / acc[4, 1:]) ** 2
    if count is None:
        count = acc[2, 1:].copy()
    r2_mid = np.where(acc[0, 1:] > 0, r2_mid, perp)
    var_s = np.where(acc[4, 1:] > 0, var_s, w[:, 0])
    a = np.sqrt(2.0 * np.maximum(r2_mid, 0.0))
    # The diameter: a low percentile over angular sectors of sqrt(2 <r^2>), since
    # blur-filled wedges along the contacts with neighbours widen the sectors
    # they lie in (the fill and the length keep the all-round radius `a`).
    with np.errstate(invalid="ignore", divide="ignore"):
        a_sec = np.sqrt(2.0 * sec[1:, :, 1] / sec[1:, :, 0])
    full = (sec[1:, :, 0] >= 4).all(axis=1)
    a_diam = np.where(full, np.percentile(np.where(np.isfinite(a_sec), a_sec, 0.0), SECTOR_QUANTILE, axis=1), a)
    length = length_from_variance(var_s, a, shape)
    voxel_volume = float(np.prod(spacing))
    with np.errstate(invalid="ignore", divide="ignore"):
        model_volume = np.pi * a * a * length
        if shape == "spherocylinder":
            model_volume = np.pi * a * a * (length - 2 * a) + 4.0 / 3.0 * np.pi * a**3
        fill = count * voxel_volume / model_volume
        residual = np.abs(np.sqrt(2.0 * np.maximum(r2_all, 0.0)) - a) / a
    return RodGeometry(
        center=c3, axis=axis3, length=length, diameter=2.0 * a_diam, n_voxels=count,
        fill=fill, residual=residual, edge=touches_edge(labels, n),
    )
