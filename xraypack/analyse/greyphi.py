"""The packing fraction of a region straight from a scan's grey values, without segmentation.

Every voxel's grey value ``g`` is turned into a material fraction
``f = (g - a) / (b - a)`` with the air and rod levels ``a``, ``b`` measured
locally (:func:`~xraypack.analyse.greylevels.calibrate`). The PSF moves
material but neither makes nor destroys it, so the mean of ``f`` over a
region is the region's packing fraction, whatever the blur, up to the
material the blur carries across the region's boundary (it cancels where
the packing is alike on both sides; not at a wall or floor, see below).

Regions are those of the analyser (:mod:`xraypack.analyse.profiles`):
co-axial cylinders ``{r < rho, z0 < z < z1}`` and their differences. A
voxel counts with the fraction of its box inside the region (exact in z,
sub-sampled 8 x 8 in x-y where the circle ``r = rho`` crosses it).

Errors (one standard error, 1 sigma) are measurement errors of this scan:
the noise of the voxels (the class residuals, inflated by their correlation
with neighbouring voxels) and the uncertainty of the two level fits,
propagated to the region's mean. ``phi_inf_err_slabs`` is, as for the rod
table, the scatter over slabs of height L in the bulk: the packing's own
variation, not a measurement error.

Known limits: within about two PSF widths of the wall and the floor, the
container's own blurred material (or the rods' blur leaking out into it)
shifts the outermost bins of phi(r) and the first of phi(z); phi_inf, with
its margin of L/2, is far from both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from .greylevels import ContainerFrame, Levels, calibrate, level_basis
from .profiles import Profile, bin_edges

if TYPE_CHECKING:
    import os

    from numpy.typing import ArrayLike

    from ..rodtable import RodTable

__all__ = ["ContainerFrame", "GreyPhi", "grey_phi", "grey_profiles", "frame_from_table", "disk_weights",
           "read_scan_for_table", "grey_for_analysis", "disagreement", "thin_rods", "thin_rods_of_table", "rods_share",
           "BYTES_PER_VOXEL", "DISAGREE_SIGMAS", "PURE_AXIS_SHARE"]

#: Working memory of the calibration per voxel (float32 copies, distance maps, masks; 4 of them the rods' image of
#: :func:`rods_share`, for rods too thin for the blur).
BYTES_PER_VOXEL = 30
#: Sub-samples per voxel edge where a circle crosses a voxel column.
_SUB = 8


def disk_weights(frame: ContainerFrame, shape: tuple[int, ...], rho: float) -> np.ndarray:
    """Fraction of every voxel column's x-y square inside ``r < rho``, shape ``(ny, nx)``.

    Parameters
    ----------
    frame : ContainerFrame
        Voxel size and origin of the volume in the container frame.
    shape : tuple of int
        Shape of the volume; its last two entries are ``(ny, nx)``.
    rho : float
        Radius of the disk (mm); 0 or less gives zeros, infinity ones.

    Returns
    -------
    (ny, nx) ndarray of float64
        Share of each column's square inside the disk (sub-sampled 8 x 8 where the circle crosses it).
    """
    ny, nx = shape[-2:]
    _, dy, dx = frame.voxel_size
    y = frame.centres(1, ny)[:, None]
    x = frame.centres(2, nx)[None, :]
    r = np.hypot(y, x)
    half = 0.5 * math.hypot(dy, dx)
    w = (r < rho).astype(np.float64)
    edge = np.abs(r - rho) < half
    if rho <= 0 or not math.isfinite(rho):
        return np.zeros((ny, nx)) if rho <= 0 else np.ones((ny, nx))
    jj, ii = np.nonzero(edge)
    if len(jj):
        o = (np.arange(_SUB) + 0.5) / _SUB - 0.5
        sy = y[jj, 0][:, None, None] + o[None, :, None] * dy
        sx = x[0, ii][:, None, None] + o[None, None, :] * dx
        w[jj, ii] = (np.hypot(sy, sx) < rho).mean(axis=(1, 2))
    return w


def z_weights(frame: ContainerFrame, nz: int, z0: float, z1: float) -> np.ndarray:
    """Fraction of every slice's thickness inside ``z0 < z < z1``, shape ``(nz,)``.

    Parameters
    ----------
    frame : ContainerFrame
        Voxel size and origin of the volume in the container frame.
    nz : int
        Number of slices.
    z0, z1 : float
        Bounds of the slab (mm, container frame).

    Returns
    -------
    (nz,) ndarray of float64
        Share of each slice's thickness inside the slab, in [0, 1].
    """
    dz = frame.voxel_size[0]
    lo = frame.origin[0] + np.arange(nz) * dz
    return np.clip(np.minimum(lo + dz, z1) - np.maximum(lo, z0), 0.0, None) / dz


@dataclass
class GreyPhi:
    """Grey-value packing fractions of one scan.

    Attributes
    ----------
    phi, phi_err : float
        The whole container ``{r < R, 0 < z < H}``.
    phi_inf, phi_inf_err : float or None
        The bulk ``{d_min >= bulk_margin}``, as the analyser's phi_inf; the
        error is the measurement error (noise and calibration).
    phi_inf_err_slabs : float or None
        The scatter over slabs of height L in the bulk over the root of their
        number (``None`` with fewer than three).
    profiles : dict of str to Profile
        ``phi_z`` and ``phi_r`` on the analyser's bins, each with ``err``.
    levels : Levels
        The calibration.
    """

    phi: float
    phi_err: float
    levels: Levels
    phi_inf: float | None = None
    phi_inf_err: float | None = None
    phi_inf_err_slabs: float | None = None
    bulk_margin: float | None = None
    profiles: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """Scalars for ``summary.json`` (prefixed ``grey_``)."""
        out = {"grey_phi": self.phi, "grey_phi_err": self.phi_err, "grey_phi_inf": self.phi_inf,
               "grey_phi_inf_err": self.phi_inf_err, "grey_phi_inf_err_slabs": self.phi_inf_err_slabs}
        out.update({f"grey_{k}": v for k, v in self.levels.summary().items()})
        return out


class _Accumulator:
    """Sums of the calibrated fraction over co-axial regions, one slice at a time."""

    def __init__(self, g, levels: Levels):
        self.g = g if levels.declipped is None else levels.declipped
        self.lv = levels
        fr = levels.frame
        self.shape = g.shape
        self.zc = fr.centres(0, g.shape[0])
        self.u = (fr.radii(g.shape) / fr.radius) ** 2
        self.w_slice = self.zc / fr.height
        self._disks = {}

    def disk(self, rho):
        key = float(rho)
        if key not in self._disks:
            self._disks[key] = disk_weights(self.lv.frame, self.shape, key)
        return self._disks[key]

    def fractions(self, k):
        """Calibrated material fraction and contrast of slice `k`."""
        a = self.lv.air(self.u, self.w_slice[k])
        c = self.lv.rod(self.u, self.w_slice[k]) - a
        return (self.g[k].astype(np.float64) - a) / c, c

    def run(self, disks, projections):
        """Per-slice sums ``sum_pix W f`` for every radius in `disks`, and z-weighted projections of f.

        `projections` maps a name to z-weights ``(nz,)``; each gives the image
        ``sum_k wz[k] f_k`` (and the same of ``1/c``). Returns
        ``(sums (n_disks, nz), weights (n_disks,), contrast sums, projections)``.
        """
        nz = self.shape[0]
        W = np.stack([self.disk(r) for r in disks])  # (n, ny, nx)
        sums = np.zeros((len(disks), nz))
        csum = np.zeros((len(disks), nz))
        proj = {k: np.zeros(self.shape[1:]) for k in projections}
        for k in range(nz):
            f, c = self.fractions(k)
            sums[:, k] = np.tensordot(W, f, axes=2)
            csum[:, k] = np.tensordot(W, c, axes=2)
            for name, wz in projections.items():
                if wz[k]:
                    proj[name] += wz[k] * f
        return sums, W.reshape(len(disks), -1).sum(axis=1), csum, proj


def _region_error(lv: Levels, phi, contrast, n_eff, u_mean, w_mean) -> float:
    """Noise and calibration error of phi over a region (mean contrast, effective voxel count, mean basis)."""
    if not (contrast > 0 and n_eff > 0):
        return math.nan
    air, rod = lv.air, lv.rod
    noise2 = ((1 - phi) * air.noise**2 * air.correlation + phi * rod.noise**2 * rod.correlation) / n_eff
    basis = level_basis(u_mean, w_mean)
    basis[2] = u_mean**2  # first-order: the mean of u^2 taken as the square of the mean
    cal2 = ((1 - phi) * air.err(basis)) ** 2 + (phi * rod.err(basis)) ** 2
    return float(math.sqrt(max(noise2 + cal2, 0.0)) / contrast)


class _Sums:
    """Per-slice sums of f over disks, and the region totals built from them (with the wall correction)."""

    def __init__(self, acc: _Accumulator, rhos, projection=None):
        lv = acc.lv
        self.lv, self.fr, self.nz = lv, lv.frame, acc.shape[0]
        R = self.fr.radius
        self.reach = lv.reach
        self.eps = lv.reach + max(0.5 * lv.reach, 2 * max(self.fr.voxel_size))
        self.rhos = sorted(set(float(r) for r in rhos) | {R, R + self.reach, R + self.eps})
        proj = {} if projection is None else {"p": projection}
        sums, area, csum, self.proj = acc.run(self.rhos, proj)
        self._s = {r: (sums[i], area[i], csum[i]) for i, r in enumerate(self.rhos)}

    def wz(self, z0, z1):
        return z_weights(self.fr, self.nz, z0, z1)

    def cyl(self, rho, z0, z1):
        """``(sum f, voxels, sum c, sum w^2)`` over ``{r < rho, z0 < z < z1}``."""
        s, a, c = self._s[float(rho)]
        w = self.wz(z0, z1)
        return np.array([w @ s, a * w.sum(), w @ c, a * (w @ w)])

    def _mean_f(self, part):
        return part[0] / part[1] if part[1] > 0 else None

    def region(self, rho, z0, z1):
        """Totals over the region, corrected at the container's wall, floor and top.

        Where the region's side is the wall (``rho >= R``) or its bottom or top
        is at ``z = 0`` or ``H``, the region is widened by ``eps`` (beyond the
        blur's reach) and the material of the outside, uniform at the mean f
        measured in the widening beyond the reach, is taken off: what the blur
        carried across the boundary, either way, is then counted where it
        belongs.
        """
        R, H, eps, reach = self.fr.radius, self.fr.height, self.eps, self.reach
        tiny = 1e-9 * max(R, H)
        tot = self.cyl(rho, z0, z1)
        rho_e = rho
        if rho >= R - tiny:
            rho_e = R + eps
            ring = self.cyl(rho_e, z0, z1) - self.cyl(R + reach, z0, z1)
            f_out = self._mean_f(ring)
            if f_out is not None:
                shell = self.cyl(rho_e, z0, z1) - self.cyl(R, z0, z1)
                tot[0] += shell[0] - f_out * shell[1]
        for at_end, (lo, hi), (mlo, mhi) in ((z0 <= tiny, (z0 - eps, z0), (z0 - eps, z0 - reach)),
                                             (z1 >= H - tiny, (z1, z1 + eps), (z1 + reach, z1 + eps))):
            if not at_end:
                continue
            f_out = self._mean_f(self.cyl(rho_e, mlo, mhi))
            if f_out is not None:
                slab = self.cyl(rho_e, lo, hi)
                tot[0] += slab[0] - f_out * slab[1]
        return tot


def _phi_err(lv, tot, rho, z0, z1):
    """phi of a region's totals ``(sum f, voxels, sum c, sum w^2)`` with its error."""
    total, vol, csum, w2 = (float(v) for v in tot)
    if not vol > 0:
        return math.nan, math.nan
    phi = total / vol
    u_mean = 0.5 * (min(rho, lv.frame.radius) / lv.frame.radius) ** 2
    w_mean = 0.5 * (z0 + z1) / lv.frame.height
    n_eff = vol * vol / w2 if w2 > 0 else 0.0
    return phi, _region_error(lv, phi, csum / vol, n_eff, u_mean, w_mean)


def _check_array(data, frame: ContainerFrame, where: str):
    g = np.asarray(data)
    if g.ndim != 3:
        raise InputError(f"{where}: expected a 3-D (z, y, x) volume, got shape {g.shape}")
    if not np.issubdtype(g.dtype, np.number) or np.iscomplexobj(g):
        raise InputError(f"{where}: grey values must be real numbers, got dtype {g.dtype}")
    if np.issubdtype(g.dtype, np.floating) and not np.isfinite(g).all():
        raise InputError(f"{where}: the volume has NaN or infinite grey values")
    from ..readers.common import check_memory

    check_memory(where, g.size * BYTES_PER_VOXEL, hint="crop the volume to the container")
    return g


def _frame(container, voxel_size, where) -> ContainerFrame:
    if isinstance(container, ContainerFrame):
        if voxel_size is not None and not np.allclose(np.broadcast_to(voxel_size, (3,)), container.voxel_size):
            raise InputError(f"{where}: voxel_size {voxel_size!r} differs from the container frame's "
                             f"{container.voxel_size!r}")
        return container
    if isinstance(container, dict):
        if voxel_size is None:
            raise InputError(f"{where}: a container given as a dict needs voxel_size")
        keys = ("center_yx", "floor", "radius", "height")
        missing = [k for k in keys if k not in container]
        if missing:
            raise InputError(f"{where}: container needs {', '.join(keys)}; missing {', '.join(missing)}")
        return ContainerFrame.from_axis(voxel_size=voxel_size, **{k: container[k] for k in keys})
    raise InputError(f"{where}: container must be a ContainerFrame or a dict, got {type(container).__name__}")


def grey_phi(volume_array: ArrayLike, *, voxel_size: float | tuple[float, float, float] | None = None,
             container: ContainerFrame | dict, region: tuple[float, float, float] | None = None,
             levels: Levels | None = None, table: RodTable | None = None,
             where: str = "volume") -> tuple[float, float, Levels]:
    """phi of one region of a scan from its grey values, with its standard error.

    Parameters
    ----------
    volume_array : (nz, ny, nx) array_like
        Grey values.
    voxel_size : float or (dz, dy, dx), optional
        mm; needed when `container` is a dict.
    container : ContainerFrame or dict
        Where the container is: a :class:`ContainerFrame`, or
        ``{'center_yx': (cy, cx), 'floor': z, 'radius': R, 'height': H}`` in mm
        from the outer corner of voxel ``(0, 0, 0)``, as the segmentation
        measures them.
    region : (rho, z0, z1), optional
        ``{r < rho, z0 < z < z1}`` in the container frame (default the
        interior ``(R, 0, H)``).
    levels : Levels, optional
        A calibration of this volume to reuse (default: :func:`calibrate` it).
    table : RodTable, optional
        The rods found in this volume, in the container frame: when they are
        too thin for the blur (:func:`thin_rods_of_table`), the rod level is
        read through their image (:func:`rods_share`).
    where : str
        How the volume is named in error messages.

    Returns
    -------
    phi, phi_err : float
        The region's packing fraction and its standard error (1 sigma).
    levels : Levels
        The calibration used.

    Raises
    ------
    InputError
        If the volume is not a finite real 3-D array or does not fit in
        memory, the container is malformed, or the region is empty or holds no voxel.
    """
    frame = _frame(container, voxel_size, where)
    g = _check_array(volume_array, frame, where)
    lv = calibrate(g, frame, where=where, rod_share=rods_share(table, frame, g.shape)) if levels is None else levels
    rho, z0, z1 = (frame.radius, 0.0, frame.height) if region is None else map(float, region)
    if not (rho > 0 and z0 < z1):
        raise InputError(f"{where}: region (rho, z0, z1) = {(rho, z0, z1)!r} is empty")
    sums = _Sums(_Accumulator(g, lv), [rho])
    tot = sums.region(rho, z0, z1)
    if not tot[1] > 0:
        raise InputError(f"{where}: region (rho, z0, z1) = {(rho, z0, z1)!r} holds no voxel of the volume")
    phi, err = _phi_err(lv, tot, rho, z0, z1)
    return phi, err, lv


def grey_profiles(volume_array: ArrayLike, frame: ContainerFrame, *, L: float, bin: float, r_max: float,
                  z_range: tuple[float, float], bulk_margin: float, table: RodTable | None = None,
                  where: str = "volume") -> GreyPhi:
    """phi(z), phi(r), phi_inf and the whole container's phi from grey values, on the analyser's bins.

    Parameters
    ----------
    volume_array : (nz, ny, nx) array_like
        Grey values.
    frame : ContainerFrame
        Where the container is.
    L, bin, r_max, z_range, bulk_margin
        As the analyser uses them, in mm (:class:`~xraypack.analyse.Analysis`:
        ``L``, ``bin``, ``options['r_max']``, ``options['z_min'], ['z_max']``
        and the margin actually used, ``bulk_margin``).
    table : RodTable, optional
        The rods found in this volume: as :func:`grey_phi`.
    where : str
        How the volume is named in error messages.

    Returns
    -------
    GreyPhi
        phi and phi_inf with their errors, phi_z and phi_r, and the calibration.

    Raises
    ------
    InputError
        If the volume is not a finite real 3-D array, cannot be calibrated
        (:func:`~xraypack.analyse.greylevels.calibrate`) or holds no voxel of the container.
    """
    g = _check_array(volume_array, frame, where)
    lv = calibrate(g, frame, where=where, rod_share=rods_share(table, frame, g.shape))
    R, H = frame.radius, frame.height
    m = bulk_margin
    z0, z1 = z_range
    acc = _Accumulator(g, lv)
    sums = _Sums(acc, [r_max, R - m], projection=z_weights(frame, g.shape[0], z0, z1))
    ez = bin_edges(H, bin)
    vz = np.array([_phi_err(lv, sums.region(r_max, lo, hi), r_max, lo, hi) for lo, hi in zip(ez[:-1], ez[1:])])
    res = {"phi_z": Profile("phi_z_grey", "z", ez, vz[:, 0], volume=math.pi * r_max**2 * np.diff(ez),
                            err=vz[:, 1]),
           "phi_r": _phi_r(acc, sums, bin_edges(R, bin), z0, z1)}
    phi_inf, phi_inf_err = _phi_err(lv, sums.region(R - m, m, H - m), R - m, m, H - m)
    k = int((H - 2 * m) // L)
    slabs_err = None
    if k >= 3:
        e = m + L * np.arange(k + 1)
        sl = [_phi_err(lv, sums.cyl(R - m, lo, hi), R - m, lo, hi)[0] for lo, hi in zip(e[:-1], e[1:])]
        slabs_err = float(np.std(sl, ddof=1) / math.sqrt(k))
    phi, phi_err = _phi_err(lv, sums.region(R, 0.0, H), R, 0.0, H)
    if not math.isfinite(phi):
        raise InputError(f"{where}: the container holds no voxel of the volume")
    return GreyPhi(phi=phi, phi_err=phi_err, levels=lv, phi_inf=phi_inf, phi_inf_err=phi_inf_err,
                   phi_inf_err_slabs=slabs_err, bulk_margin=m, profiles=res)


def _phi_r(acc: _Accumulator, sums: _Sums, er, z0, z1) -> Profile:
    """phi(r) on annuli `er` over ``z0 < z < z1``, from the z-projection of f (wall-corrected last annulus)."""
    lv, fr = acc.lv, acc.lv.frame
    R = fr.radius
    F = sums.proj["p"]
    wz = sums.wz(z0, z1)
    zs, zs2 = wz.sum(), wz @ wz

    def disk(rho):
        d = acc.disk(rho)
        return np.array([np.sum(d * F), d.sum() * zs, 0.0, d.sum() * zs2])

    cum = [disk(r) for r in er]
    reach, eps = sums.reach, sums.eps
    ring = disk(R + eps) - disk(R + reach)
    if ring[1] > 0:
        shell = disk(R + eps) - disk(R)
        cum[-1] = cum[-1] + np.array([shell[0] - ring[0] / ring[1] * shell[1], 0.0, 0.0, 0.0])
    w_mid = 0.5 * (z0 + z1) / fr.height
    vals, errs = [], []
    for j in range(len(er) - 1):
        t = cum[j + 1] - cum[j]
        u = ((0.5 * (er[j] + er[j + 1])) / R) ** 2
        t[2] = float(lv.contrast(min(u, 1.0), w_mid)) * t[1]
        p, e = _phi_err(lv, t, er[j + 1], z0, z1)
        vals.append(p)
        errs.append(e)
    return Profile("phi_r_grey", "r", er, np.array(vals), volume=math.pi * np.diff(er**2) * (z1 - z0),
                   err=np.array(errs))


def _numbers(text, n, what, where):
    try:
        vals = [float(v) for v in str(text).strip("[]() ").replace(";", ",").split(",")]
    except ValueError:
        raise InputError(f"{where}: {what} {text!r} is not {n} number(s)") from None
    if len(vals) == 1 and n == 3:
        vals = vals * 3
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise InputError(f"{where}: {what} {text!r} is not {n} finite number(s)")
    return vals


def frame_from_table(table: RodTable, *,
                     where: str = "rod table") -> tuple[ContainerFrame, tuple[int, int, int] | None]:
    """The container frame of the volume a rod table was made from or rendered to, and its shape.

    Reads the metadata ``voxel_size`` and ``volume_origin`` (``z0,y0,x0`` mm,
    the outer corner of voxel ``(0, 0, 0)`` in the table's frame), and
    ``volume_shape`` when present (``None`` otherwise).

    Parameters
    ----------
    table : RodTable
        A table in mm with a container.
    where : str, optional
        How the table is named in error messages.

    Returns
    -------
    frame : ContainerFrame
        Voxel size, origin, radius and height of the container (mm).
    shape : (int, int, int) or None
        The volume's ``(nz, ny, nx)``, when the metadata give it.

    Raises
    ------
    InputError
        If the table is periodic, not in mm, lacks ``voxel_size`` or
        ``volume_origin``, has a tilted ``volume_rotation`` or malformed values.
    """
    meta = table.meta
    if table.is_periodic:
        raise InputError(f"{where}: a periodic box has no container to calibrate a scan in")
    for key in ("voxel_size", "volume_origin"):
        if key not in meta:
            raise InputError(f"{where}: no '{key}' in its metadata, so the volume cannot be placed in the "
                             "container frame")
    if str(table.units).lower() not in ("mm", "millimetre", "millimeter"):
        raise InputError(f"{where}: units {table.units!r}; a scan's frame needs a table in mm")
    if "volume_rotation" in meta:
        rot = _numbers(meta["volume_rotation"], 9, "volume_rotation", where)
        if not np.allclose(rot, np.eye(3).ravel(), rtol=0, atol=1e-12):
            raise InputError(f"{where}: its container is tilted in the scan (volume_rotation); the grey-value phi "
                             "is measured in an upright frame only")
    vs = _numbers(meta["voxel_size"], 3, "voxel_size", where)
    origin = _numbers(meta["volume_origin"], 3, "volume_origin", where)
    shape = None
    if "volume_shape" in meta:
        s = _numbers(meta["volume_shape"], 3, "volume_shape", where)
        if not all(v.is_integer() and v > 0 for v in s):
            raise InputError(f"{where}: volume_shape {meta['volume_shape']!r} is not three positive integers")
        shape = tuple(int(v) for v in s)
    return ContainerFrame(tuple(vs), tuple(origin), table.container_radius, table.container_height), shape


def read_scan_for_table(table: RodTable, path: str | os.PathLike, *,
                        where: str | None = None) -> tuple[np.ndarray, ContainerFrame]:
    """Read the scan a rod table was made from or rendered to, checked against the table.

    A table with ``flip_z: True`` has its volume read upside down, as the
    segmentation read it.

    Parameters
    ----------
    table : RodTable
        The table, with its frame in the metadata (:func:`frame_from_table`).
    path : str or os.PathLike
        The volume (any format of :func:`xraypack.volume.read_volume`).
    where : str, optional
        How the volume is named in error messages (default ``volume <path>``).

    Returns
    -------
    data : (nz, ny, nx) ndarray
        The grey values, in the file's dtype.
    frame : ContainerFrame
        The container frame of the volume.

    Raises
    ------
    InputError
        If the table has no frame (``voxel_size``, ``volume_origin``), or the
        volume's shape or voxel size differ from the table's ``volume_shape``
        and ``voxel_size``.
    """
    from ..volume import read_volume

    where = where or f"volume {path}"
    frame, shape = frame_from_table(table)
    flip = str(table.meta.get("flip_z", "False")).strip().lower() == "true"
    vol = read_volume(path, flip_z=flip)
    if shape is not None and tuple(vol.shape) != tuple(shape):
        raise InputError(f"{where}: shape {tuple(vol.shape)} differs from the rod table's volume_shape "
                         f"{tuple(shape)}; not the scan of this table")
    if not np.allclose(vol.voxel_size, frame.voxel_size, rtol=1e-6, atol=0):
        raise InputError(f"{where}: voxel size {tuple(vol.voxel_size)} mm differs from the rod table's voxel_size "
                         f"{tuple(frame.voxel_size)} mm; not the scan of this table")
    return np.asarray(vol.data), frame


def grey_for_analysis(a: object, data: ArrayLike, frame: ContainerFrame, *, table: RodTable | None = None,
                      where: str = "volume") -> GreyPhi:
    """:func:`grey_profiles` on the bins, regions and bulk margin of an :class:`~xraypack.analyse.Analysis`.

    Parameters
    ----------
    a : Analysis
        The rod-table analysis whose bins and regions are used.
    data : (nz, ny, nx) array_like
        Grey values.
    frame : ContainerFrame
        Where the container is.
    table : RodTable, optional
        The rods found in this volume: as :func:`grey_phi`.
    where : str, optional
        How the volume is named in error messages.

    Returns
    -------
    GreyPhi
        As :func:`grey_profiles`.

    Raises
    ------
    InputError
        If the analysis is of a periodic box, or as :func:`grey_profiles`.
    """
    if not a.has_walls:
        raise InputError(f"{where}: a periodic box has no container to measure a grey-value phi in")
    o = a.options
    return grey_profiles(data, frame, L=a.L, bin=a.bin, r_max=o["r_max"], z_range=(o["z_min"], o["z_max"]),
                         bulk_margin=a.bulk_margin, table=table, where=where)


#: Combined standard errors beyond which the grey-value and rod-table phi_inf are said to disagree.
DISAGREE_SIGMAS = 2.0
#: Share of a rod's contrast on its axis below which no voxel holds pure rod (:func:`rods_share` is then used).
PURE_AXIS_SHARE = 0.999


def thin_rods(*, diameter_vox: float, sigma_vox: float) -> str | None:
    """One line when the rods are too thin for the blur to leave a voxel of pure rod, else None.

    A long cylinder of radius ``a`` through a Gaussian PSF of width ``s``
    (the PSF and a voxel's box, ``s^2 = sigma^2 + 1/12``) holds
    ``1 - exp(-a^2 / 2 s^2)`` of its contrast on its axis; below
    :data:`PURE_AXIS_SHARE` the voxels the calibration takes as pure rod are
    not: read as they are, its rod level is low and the grey-value phi high
    (+0.03 at 8 voxels per diameter and a blur of 1.5 voxels, +0.09 at 2), so
    with a found table they are read through the rods' image
    (:func:`rods_share`).

    Parameters
    ----------
    diameter_vox, sigma_vox : float
        The rods' diameter and the PSF width, voxels (NaN: nothing is said).

    Returns
    -------
    str or None
    """
    if not (math.isfinite(diameter_vox) and math.isfinite(sigma_vox) and diameter_vox > 0 and sigma_vox > 0):
        return None
    share = 1.0 - math.exp(-(0.5 * diameter_vox) ** 2 / (2.0 * (sigma_vox ** 2 + 1.0 / 12.0)))
    if share >= PURE_AXIS_SHARE:
        return None
    return (f"the rods ({diameter_vox:.3g} voxels across) are too thin for the blur (PSF sigma {sigma_vox:.3g} "
            f"voxels) to leave a voxel of pure rod (their axes hold {100 * share:.2f} % of the contrast)")


def _rods_sigma_vox(table: RodTable) -> tuple[float, float]:
    """``(sigma, vmax)``: the PSF width (voxels) a found table's metadata give and its largest voxel edge (mm); NaNs."""
    meta = table.meta
    try:
        sigma = float(meta.get("blur_sigma_rods_vox", math.nan))
        if not math.isfinite(sigma):
            sigma = float(meta.get("blur_sigma_vox", math.nan))
        vmax = float(np.asarray(meta.get("voxel_size", math.nan), dtype=np.float64).reshape(-1).max())
    except (TypeError, ValueError):
        return math.nan, math.nan
    return sigma, vmax


def rods_share(table: RodTable | None, frame: ContainerFrame, shape: tuple[int, ...]) -> np.ndarray | None:
    """The share of a pure rod's contrast in each voxel: the found rods' partial volumes through their PSF.

    Only for rods too thin for the blur (:func:`thin_rods_of_table`): their
    axes never reach the rod level, and the calibration reads each rod voxel
    through this share (:func:`~xraypack.analyse.greylevels.calibrate`). The
    rods are drawn as :func:`xraypack.synth.render_volume` draws them and
    blurred by a Gaussian of the table's ``blur_sigma_rods_vox`` (the width
    fitted to the rods' own image). The grey-value phi then takes its rod
    level from the rods found: it still checks how much material lies where,
    not the level.

    Parameters
    ----------
    table : RodTable or None
        The rods found in the volume, in the container frame of `frame`.
    frame : ContainerFrame
        Where the volume's voxels are.
    shape : (nz, ny, nx)
        The volume's shape.

    Returns
    -------
    (nz, ny, nx) float32 ndarray or None
        None without a table, for rods the blur leaves a pure voxel, or a
        table without the PSF width.
    """
    if table is None or not table.n or thin_rods_of_table(table) is None:
        return None
    from scipy import ndimage

    from ..synth.grid import Grid
    from ..synth.rasterise import SLAB, RodArrays, render_slab, table_in_mm

    sigma, vmax = _rods_sigma_vox(table)
    grid = Grid(shape=tuple(int(n) for n in shape), voxel_size=frame.voxel_size, origin=frame.origin)
    rods = RodArrays.from_table(table_in_mm(table))
    out = np.zeros(grid.shape, dtype=np.float32)
    for k0 in range(0, grid.shape[0], SLAB):
        render_slab(rods, grid, k0, min(k0 + SLAB, grid.shape[0]), out[k0:k0 + SLAB], supersample=2)
    return ndimage.gaussian_filter(out, [sigma * vmax / d for d in frame.voxel_size], output=out)


def thin_rods_of_table(table: RodTable) -> str | None:
    """:func:`thin_rods` from a found table's metadata and its median diameter.

    Parameters
    ----------
    table : RodTable
        A found table: its ``voxel_size`` and ``blur_sigma_rods_vox`` (or
        ``blur_sigma_vox``) metadata are used.

    Returns
    -------
    str or None
        The line of :func:`thin_rods`; None for a table without the metadata.
    """
    sigma, vmax = _rods_sigma_vox(table)
    if not table.n or not (math.isfinite(vmax) and vmax > 0):
        return None
    return thin_rods(diameter_vox=float(np.median(table.diameters)) / vmax, sigma_vox=sigma)


def disagreement(a: object) -> str | None:
    """One line when the grey-value and rod-table phi_inf differ by more than their combined errors.

    The combined error is ``sqrt(err_rods^2 + err_grey^2)`` (each as
    reported beside its phi_inf); the line is given beyond
    :data:`DISAGREE_SIGMAS` of it. It also counts the phi(z) and phi(r)
    bins that differ by more than that many of their combined errors.

    Parameters
    ----------
    a : Analysis
        An analysis with its grey-value phi (``a.grey``).

    Returns
    -------
    line : str or None
        The two phi_inf, their difference and the disagreeing bin counts; None
        when they agree or either phi_inf (or the grey analysis) is missing.
    """
    g = a.grey
    if g is None or a.phi_inf is None or g.phi_inf is None:
        return None
    e_r = a.phi_inf_err if a.phi_inf_err is not None else 0.0
    e_g = g.phi_inf_err if g.phi_inf_err is not None and math.isfinite(g.phi_inf_err) else 0.0
    comb = math.hypot(e_r, e_g)
    diff = g.phi_inf - a.phi_inf
    if abs(diff) <= DISAGREE_SIGMAS * comb:
        return None
    counts = []
    for name in ("phi_z", "phi_r"):
        p, q = a.profiles[name], g.profiles[name]
        er = p.err if p.err is not None else np.zeros(len(p.value))
        ce = np.hypot(np.nan_to_num(er), np.nan_to_num(q.err))
        bad = np.abs(q.value - p.value) > DISAGREE_SIGMAS * ce
        counts.append(f"{int(np.nansum(bad))} of {len(bad)} {name} bins")
    return (f"grey-value phi_inf {g.phi_inf:.4f} +- {e_g:.2g} and rod-table phi_inf {a.phi_inf:.4f} +- {e_r:.2g} "
            f"differ by {diff:+.4f}, more than {DISAGREE_SIGMAS:g} combined standard errors ({comb:.2g}); so do "
            f"{' and '.join(counts)}")
