"""Grey value -> material fraction: the air and rod levels of a scan, measured locally.

A CT grey value is, to a good approximation, linear in the material inside
the voxel's point-spread function: ``g = a + (b - a) f``, with ``a`` the air
level, ``b`` the rod level and ``f`` the (blurred) material fraction. The
levels are not constants: cupping makes the material brighter towards the
wall, drift changes both along z, so they are measured where they apply.

Method (:func:`calibrate`):

1. The container interior (``r < R``, ``0 < z < H``) is binarised at the
   Otsu threshold of a regular sample of it, after a Gaussian smoothing
   strong enough for a contrast-to-noise ratio of about 8 (the binary only
   chooses voxels; the levels are means of the raw grey values).
2. The PSF width ``sigma`` (mm) is fitted to the mean raw grey value against
   the signed distance to the binary's surface (an error function).
3. Rod voxels: material farther than ``reach = max(1 voxel, 3.5 sigma)``
   from any air voxel; air voxels: farther than `reach` from any material.
   Both lie farther than `reach` from the wall, the floor and the faces of
   the volume (the wall's blur brightens the rods beside it: at a blur of
   1.5 voxels those voxels took the grey-value phi 0.06 high). Where a class
   has fewer than :data:`MIN_VOXELS`, the reach is lowered down to
   ``2 sigma`` (``Levels.reach_factor`` says how far). Rods too thin for the
   blur have no pure voxel; given the share of the rod contrast each voxel
   holds (``rod_share``: the found rods' image), each rod voxel is read as
   the level it implies.
4. Each level is a least-squares polynomial of ``u = (r/R)^2`` and
   ``w = z/H``: ``1, u, u^2, w, w^2, u w`` (cupping is quadratic in r, drift
   linear in z, and a drift times a cupping gives ``u w``), fitted to the
   means of the class voxels; outside the span of r and z of its voxels a
   level is held at its value at the edge of the span, not extrapolated.
5. An integer volume whose noise is clipped at the dtype's range is first
   corrected (:mod:`xraypack.analyse.greyclip`): each clipped voxel is given
   the mean beyond the clip of a censored normal fitted to the voxels whose
   neighbours have the same mean grey value.

Distances are in mm (anisotropic voxels are fine); ``r`` and ``z`` are those
of the container frame (:class:`ContainerFrame`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage
from scipy.optimize import OptimizeWarning, curve_fit
from scipy.special import erf

from ..errors import InputError
from .greyclip import MIN_CLIPPED, clip_range, clipped_fraction, declip

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["ContainerFrame", "Levels", "LevelFit", "calibrate", "level_basis", "MIN_VOXELS", "REACH_SIGMAS",
           "MIN_ROD_SHARE"]

#: Fewest voxels of a class (air, rod) the levels are fitted to.
MIN_VOXELS = 2000
#: The reach, in PSF standard deviations, beyond which a voxel counts as pure (then lowered to 2).
REACH_SIGMAS = (3.5, 3.0, 2.5, 2.0)
#: Least share of a pure rod's contrast at which a rod voxel is read through the rods' image (``rod_share``).
MIN_ROD_SHARE = 0.5
#: Contrast-to-noise ratio the binary is smoothed to.
TARGET_CNR = 8.0
#: Voxels sampled for the threshold and the PSF fit, and per class for the level fits.
SAMPLE = 1_000_000
#: Voxels per class sampled for their clipped share.
CENSORED_SAMPLE = 200_000


@dataclass(frozen=True)
class ContainerFrame:
    """Where a volume's voxels are in the container frame of a rod table.

    Attributes
    ----------
    voxel_size : (dz, dy, dx)
        mm.
    origin : (z0, y0, x0)
        The outer corner of voxel ``(0, 0, 0)`` in the container frame (mm):
        voxel ``(k, j, i)`` has its centre at
        ``(x0 + (i + 0.5) dx, y0 + (j + 0.5) dy, z0 + (k + 0.5) dz)``.
    radius, height : float
        The container's inner radius R and height H (mm).
    """

    voxel_size: tuple[float, float, float]
    origin: tuple[float, float, float]
    radius: float
    height: float

    def __post_init__(self):
        vs = tuple(float(v) for v in self.voxel_size)
        org = tuple(float(v) for v in self.origin)
        if len(vs) != 3 or not all(math.isfinite(v) and v > 0 for v in vs):
            raise InputError(f"container frame: voxel size must be three positive numbers, got {self.voxel_size!r}")
        if len(org) != 3 or not all(math.isfinite(v) for v in org):
            raise InputError(f"container frame: origin must be three finite numbers, got {self.origin!r}")
        for name in ("radius", "height"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"container frame: {name} must be a positive number, got {v!r}")
        object.__setattr__(self, "voxel_size", vs)
        object.__setattr__(self, "origin", org)

    @classmethod
    def from_axis(cls, *, voxel_size, center_yx, floor: float, radius: float, height: float) -> "ContainerFrame":
        """The frame of a container whose axis is at `center_yx` and floor at `floor`.

        `center_yx` and `floor` are in mm from the outer corner of voxel
        ``(0, 0, 0)`` (the segmentation's volume coordinates).
        """
        vs = np.broadcast_to(np.asarray(voxel_size, dtype=np.float64), (3,))
        cy, cx = (float(v) for v in center_yx)
        return cls(tuple(vs), (-float(floor), -cy, -cx), radius, height)

    def centres(self, axis: int, n: int) -> np.ndarray:
        """Frame coordinate (z, y or x for `axis` 0, 1, 2) of the voxel centres along `axis`."""
        return self.origin[axis] + (np.arange(n) + 0.5) * self.voxel_size[axis]

    def radii(self, shape) -> np.ndarray:
        """``r`` of every voxel column, shape ``(ny, nx)``."""
        y = self.centres(1, shape[1])[:, None]
        x = self.centres(2, shape[2])[None, :]
        return np.hypot(y, x)


def level_basis(u: ArrayLike, w: ArrayLike) -> np.ndarray:
    """The level polynomial's terms ``1, u, u^2, w, w^2, u w`` (last axis).

    Parameters
    ----------
    u : array_like of float
        ``(r/R)^2`` in the container frame.
    w : array_like of float
        ``z/H``; broadcast against `u`.

    Returns
    -------
    (..., 6) ndarray of float64
        The six terms at every point of the broadcast shape.
    """
    u, w = np.broadcast_arrays(np.asarray(u, dtype=np.float64), np.asarray(w, dtype=np.float64))
    return np.stack([np.ones_like(u), u, u * u, w, w * w, u * w], axis=-1)


@dataclass(frozen=True)
class LevelFit:
    """One level as a polynomial of ``u = (r/R)^2`` and ``w = z/H``, with its covariance."""

    coef: np.ndarray
    cov: np.ndarray
    n: int
    noise: float  # standard deviation of the class voxels about the fit (grey units)
    correlation: float  # noise variance inflation of a mean over neighbouring voxels (>= 1)
    u_range: tuple = (0.0, 1.0)  # the span of the voxels fitted: the polynomial is not extrapolated
    w_range: tuple = (0.0, 1.0)

    def __call__(self, u, w) -> np.ndarray:
        return level_basis(np.clip(u, *self.u_range), np.clip(w, *self.w_range)) @ self.coef

    def err(self, basis_mean) -> float:
        """Standard error of the level averaged over a region whose mean basis is `basis_mean`."""
        b = np.asarray(basis_mean, dtype=np.float64)
        return float(math.sqrt(max(b @ self.cov @ b, 0.0)))


@dataclass(frozen=True)
class Levels:
    """The calibration of one volume: air and rod levels, PSF width, how they were measured."""

    frame: ContainerFrame
    air: LevelFit
    rod: LevelFit
    threshold: float
    smoothing: float  # Gaussian sigma (voxels) of the binary's smoothing
    sigma: float  # fitted PSF standard deviation, mm
    reach: float  # mm
    reach_factor: float  # reach / sigma used
    notes: list = field(default_factory=list)
    #: The grey values corrected for clipping at the dtype's range (None: not clipped), float32.
    declipped: np.ndarray | None = field(default=None, repr=False)

    def contrast(self, u, w) -> np.ndarray:
        """``b - a`` at ``(u, w)``."""
        return self.rod(u, w) - self.air(u, w)

    def summary(self) -> dict:
        """Scalars for ``summary.json``: levels at the axis and wall, mid-height, and the method's figures."""
        mid = 0.5
        return {"threshold": self.threshold, "smoothing_voxels": self.smoothing, "psf_sigma": self.sigma,
                "reach": self.reach, "reach_over_sigma": self.reach_factor,
                "air_voxels": self.air.n, "rod_voxels": self.rod.n,
                "air_level_axis": float(self.air(0.0, mid)), "air_level_wall": float(self.air(1.0, mid)),
                "rod_level_axis": float(self.rod(0.0, mid)), "rod_level_wall": float(self.rod(1.0, mid)),
                "air_noise": self.air.noise, "rod_noise": self.rod.noise,
                "notes": "; ".join(self.notes)}


def _uw(frame: ContainerFrame, r, z):
    return (np.asarray(r) / frame.radius) ** 2, np.asarray(z) / frame.height


def _sample_index(n: int, k: int) -> np.ndarray:
    step = max(1, n // k)
    return np.arange(0, n, step)


def _noise_estimate(g: np.ndarray) -> float:
    """Noise standard deviation from neighbouring-voxel differences along x (robust: MAD)."""
    d = np.diff(g[:: max(1, g.shape[0] // 32)].astype(np.float32), axis=2).ravel()
    d = d[_sample_index(d.size, SAMPLE)]
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / math.sqrt(2.0))


def _psf_sigma(g, d_signed, vs_min, where) -> float:
    """PSF standard deviation (mm) from the mean grey value against the signed surface distance."""
    step = 0.5 * vs_min
    k = np.round(d_signed / step).astype(np.int64)
    sel = np.abs(k) <= 16
    k, gs = k[sel] + 16, g[sel]
    n = np.bincount(k, minlength=33)
    s = np.bincount(k, weights=gs, minlength=33)
    ok = n >= 20
    x = (np.arange(33) - 16)[ok] * step
    y = s[ok] / n[ok]
    if ok.sum() < 6:
        raise InputError(f"{where}: too few voxels near the material's surface to measure the blur")

    def model(x, lo, hi, x0, sig):
        return lo + (hi - lo) * 0.5 * (1.0 + erf((x - x0) / (math.sqrt(2.0) * sig)))

    p0 = (y.min(), y.max(), 0.0, vs_min)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizeWarning)
            p, _ = curve_fit(model, x, y, p0=p0, sigma=1.0 / np.sqrt(n[ok]), maxfev=5000,
                             bounds=([-np.inf, -np.inf, -4 * vs_min, 0.05 * vs_min],
                                     [np.inf, np.inf, 4 * vs_min, 8 * vs_min]))
    except (RuntimeError, ValueError):
        return vs_min
    return float(p[3])


def _fit_level(values, u, w, corr: float, what: str, where: str) -> LevelFit:
    """Least-squares polynomial level; terms the voxels do not constrain are left out (coefficient 0)."""
    X = level_basis(u, w)
    keep = np.ones(X.shape[1], bool)
    if np.ptp(u) < 0.2:  # too narrow a span of r: no radial terms
        keep[[1, 2, 5]] = False
    if np.ptp(w) < 0.2:
        keep[[3, 4, 5]] = False
    Xk = X[:, keep]
    coef_k, *_ = np.linalg.lstsq(Xk, values, rcond=None)
    res = values - Xk @ coef_k
    dof = max(len(values) - keep.sum(), 1)
    s2 = float(res @ res) / dof
    try:
        cov_k = np.linalg.inv(Xk.T @ Xk) * s2 * corr
    except np.linalg.LinAlgError:
        raise InputError(f"{where}: the {what} voxels do not determine the {what} level") from None
    coef = np.zeros(X.shape[1])
    coef[keep] = coef_k
    cov = np.zeros((X.shape[1], X.shape[1]))
    cov[np.ix_(keep, keep)] = cov_k
    return LevelFit(coef, cov, len(values), math.sqrt(s2), corr, (float(np.min(u)), float(np.max(u))),
                    (float(np.min(w)), float(np.max(w))))


def _inflation(resid: np.ndarray, mask: np.ndarray) -> float:
    """Variance inflation of a mean from the residuals' correlation with their neighbours (>= 1)."""
    f = 1.0
    for ax in range(3):
        a = [slice(None)] * 3
        b = [slice(None)] * 3
        a[ax], b[ax] = slice(0, -1), slice(1, None)
        both = mask[tuple(a)] & mask[tuple(b)]
        if both.sum() < 100:
            continue
        x, y = resid[tuple(a)][both], resid[tuple(b)][both]
        rho = float(np.mean(x * y) / max(np.mean(x * x), 1e-300))
        f *= 1.0 + 2.0 * min(max(rho, 0.0), 0.95)
    return f


def _class_mask(frame, shape, kind, reach, dist_far, rr, zz_lo, zz_hi):
    """Voxels of one class: farther than `reach` from the other class, in the usable zone."""
    vs = frame.voxel_size
    zc = frame.centres(0, shape[0])
    face = [int(math.ceil(reach / d)) for d in vs]
    zone_z = (zc > zz_lo) & (zc < zz_hi)
    zone_z[: face[0]] = False
    zone_z[shape[0] - face[0]:] = False
    zone_r = rr < frame.radius - reach
    zone_r[: face[1]] = zone_r[shape[1] - face[1]:] = False
    zone_r[:, : face[2]] = zone_r[:, shape[2] - face[2]:] = False
    return (dist_far > reach) & zone_z[:, None, None] & zone_r[None, :, :]


def calibrate(data: ArrayLike, frame: ContainerFrame, *, where: str = "volume",
              rod_share: np.ndarray | None = None) -> Levels:
    """The air and rod levels of a volume as smooth functions of (r, z) (see the module notes).

    Parameters
    ----------
    data : (nz, ny, nx) array_like
        Grey values, any real dtype.
    frame : ContainerFrame
        Where the container is.
    where : str
        How the volume is named in error messages.
    rod_share : (nz, ny, nx) ndarray, optional
        The share of a pure rod's contrast each voxel holds (the rods' partial
        volumes through the PSF): with it, each rod voxel's value ``g`` is read as
        the level ``a + (g - a) / share`` (``a`` the air level there), for rods
        too thin for the blur to leave a voxel of pure rod. Voxels of a share
        below :data:`MIN_ROD_SHARE` are left out.

    Returns
    -------
    Levels
        Air and rod level fits, threshold, smoothing (voxels), PSF sigma and
        reach (mm), notes, and the grey values corrected for clipping (or None).

    Raises
    ------
    InputError
        No container inside the volume, no contrast, too few pure voxels
        of a class (rods too thin for the blur, or no air between them), too
        few surface voxels for the blur, or a rod level not above the air level.
    """
    import edt
    from skimage.filters import threshold_otsu

    g = np.asarray(data)
    shape = g.shape
    vs = frame.voxel_size
    rr = frame.radii(shape)
    zc = frame.centres(0, shape[0])
    inside = (zc > 0) & (zc < frame.height)
    if not inside.any() or not (rr < frame.radius).any():
        raise InputError(f"{where}: the container (R = {frame.radius:.4g}, H = {frame.height:.4g} mm) "
                         "does not overlap the volume")
    noise = _noise_estimate(g[inside])
    interior = inside[:, None, None] & (rr < frame.radius)[None]
    idx = np.flatnonzero(interior.ravel())
    sample = g.ravel()[idx[_sample_index(idx.size, SAMPLE)]].astype(np.float64)
    if np.ptp(sample) == 0:
        raise InputError(f"{where}: the container interior has one grey value; no contrast to calibrate")
    t0 = float(threshold_otsu(sample))
    contrast0 = float(sample[sample >= t0].mean() - sample[sample < t0].mean())
    cnr = contrast0 / noise if noise > 0 else math.inf
    # Smooth the binary's input until a mean over the kernel has CNR ~ TARGET_CNR.
    smoothing = 0.0 if cnr >= TARGET_CNR else min((TARGET_CNR / cnr) ** (2.0 / 3.0) / (2.0 * math.sqrt(math.pi)), 2.0)
    work = ndimage.gaussian_filter(g.astype(np.float32), smoothing) if smoothing > 0 else g
    ssample = np.asarray(work).ravel()[idx[_sample_index(idx.size, SAMPLE)]].astype(np.float64)
    threshold = float(threshold_otsu(ssample))
    binary = np.asarray(work) > threshold
    del work
    d_in = edt.edt(binary, anisotropy=vs, black_border=False, parallel=1)
    d_out = edt.edt(~binary, anisotropy=vs, black_border=False, parallel=1)
    half = 0.5 * min(vs)
    signed = np.where(binary, d_in - half, half - d_out)
    sel = idx[_sample_index(idx.size, SAMPLE)]
    sigma = _psf_sigma(g.ravel()[sel].astype(np.float64), signed.ravel()[sel], min(vs), where)
    del signed
    notes = []
    for factor in REACH_SIGMAS:
        reach = max(min(vs), factor * sigma)
        rod_mask = _class_mask(frame, shape, "rod", reach + half, d_in, rr, reach, frame.height) & binary
        air_mask = _class_mask(frame, shape, "air", reach + half, d_out, rr, reach, math.inf) & ~binary
        n_rod, n_air = int(rod_mask.sum()), int(air_mask.sum())
        if n_rod >= MIN_VOXELS and n_air >= MIN_VOXELS:
            break
    else:
        which = "rod" if n_rod < MIN_VOXELS else "air"
        raise InputError(f"{where}: only {min(n_rod, n_air)} {which} voxels lie {REACH_SIGMAS[-1]:g} PSF widths "
                         f"(sigma {sigma:.3g} mm) from the other material; the blur is too wide to measure the "
                         f"{which} level")
    if factor != REACH_SIGMAS[0]:
        notes.append(f"reach lowered to {factor:g} sigma (few pure voxels)")
    del d_in, d_out
    declipped = _declip(g, {"air": air_mask, "rod": rod_mask}, notes)
    src = g if declipped is None else declipped
    fits = {}
    for what, mask in (("air", air_mask), ("rod", rod_mask)):
        k, j, i = np.nonzero(mask)
        take = _sample_index(len(k), SAMPLE)
        k, j, i = k[take], j[take], i[take]
        vals = src[k, j, i].astype(np.float64)
        u, w = _uw(frame, rr[j, i], zc[k])
        if what == "rod" and rod_share is not None:
            share = np.asarray(rod_share[k, j, i], dtype=np.float64)
            ok = share >= MIN_ROD_SHARE
            k, j, i, u, w, share = k[ok], j[ok], i[ok], u[ok], w[ok], share[ok]
            air = fits["air"](u, w)
            vals = air + (vals[ok] - air) / share
        first = _fit_level(vals, u, w, 1.0, what, where)
        resid = np.zeros(shape, dtype=np.float32)
        resid[k, j, i] = vals - first(u, w)
        sub = np.zeros(shape, bool)
        sub[k, j, i] = True
        fits[what] = _fit_level(vals, u, w, _inflation(resid, sub), what, where)
        del resid, sub
    if rod_share is not None:
        notes.append("rod level read through the rods' image (rods too thin for the blur)")
    if not np.all(fits["rod"].coef[:1] > fits["air"].coef[:1]):
        raise InputError(f"{where}: the rod level is not above the air level; is the material darker than air?")
    return Levels(frame, fits["air"], fits["rod"], threshold, smoothing, sigma, reach, reach / sigma, notes,
                  declipped)


def _declip(g, masks, notes):
    """The volume corrected for clipping at its dtype's range, or None when no class is clipped."""
    rng = clip_range(g.dtype)
    if rng is None:
        return None
    shares = {}
    for what, mask in masks.items():
        k, j, i = np.nonzero(mask)
        take = _sample_index(len(k), CENSORED_SAMPLE)
        shares[what] = clipped_fraction(g[k[take], j[take], i[take]], rng)
    if max(max(f) for f in shares.values()) <= MIN_CLIPPED:
        return None
    notes.append(f"grey values clipped at the dtype's range {rng[0]:g}..{rng[1]:g} "
                 f"({100 * shares['air'][0]:.3g} % of the air voxels at the bottom, {100 * shares['rod'][1]:.3g} % "
                 f"of the rod voxels at the top): each clipped voxel given the mean beyond the clip of its "
                 f"group's censored normal")
    return declip(g, rng)
