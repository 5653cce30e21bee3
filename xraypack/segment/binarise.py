"""Binarise a CT volume: rods (bright) against air, inside the container.

The threshold is Otsu's on the container interior (or hysteresis around it).
Noise is measured first (:func:`measure_noise`); the volume is smoothed with a
small Gaussian only when the measured contrast-to-noise ratio would otherwise
misclassify more than :data:`MAX_FLIP` of the voxels, and the report says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage, special

from ..errors import InputError
from .orient import AFTER_SIGMA, REACH, along_noise_factor, smooth_along

if TYPE_CHECKING:
    from collections.abc import Callable

    from numpy.typing import ArrayLike

__all__ = ["gaussian_noise_factor", "NoiseEstimate", "FlatNoise", "flat_noise", "measure_noise", "binarise",
           "BinariseReport", "sample_voxels",
           "midpoint_threshold", "smooth", "otsu_threshold", "CORE_GREY", "METHODS",
           "choose_thresholds", "apply_thresholds", "material_ratio", "MIN_MATERIAL_RATIO"]

#: Largest acceptable fraction of voxels put on the wrong side of the threshold by noise.
MAX_FLIP = 1e-4
#: Contrast-to-noise ratio aimed at when denoising.
TARGET_CNR = 14.0
#: Voxels used to estimate thresholds and noise (a regular subsample).
SAMPLE = 4_000_000
#: Grey level (fraction of the air-to-rod contrast) of the core binary the markers come from.
CORE_GREY = 0.75
#: Gaussian (voxels) that finds the flat regions, where single voxels show the whole noise.
FLAT_SIGMA = 1.5
#: A voxel is flat when its neighbourhood (:data:`FLAT_SIGMA`) is this share of the contrast off the midpoint.
FLAT_MARGIN = 0.35
#: In-plane Gaussian (voxels) of the local class level a flat voxel's deviation is taken from (cupping, drift).
LEVEL_SIGMA = 10.0
#: Largest lag (voxels, per axis) of the measured noise autocorrelation.
MAX_LAG = 3
#: Largest in-plane side (voxels) of the central window the flat regions are taken from.
FLAT_WINDOW = 320
#: Fewest flat voxels of each class for a flat-region measurement, and their least share of the voxels looked at.
FLAT_MIN = 100
FLAT_MIN_SHARE = 0.01
#: Passes that take the class levels again from the flat voxels' means.
FLAT_PASSES = 3
#: Largest noise correlation (:meth:`FlatNoise.correlation` at 1 voxel; white noise blurred
#: by 0.7 voxel reads 2.7, by 1 voxel 3.6) taken as noise: above it the flat regions' spread is
#: taken as grey-value texture (a real scan of nerve tubes: 4.8) and the residual is kept.
FLAT_MAX_CORRELATION = 3.0


def gaussian_noise_factor(sigma: float) -> float:
    """How much a 3-D Gaussian of `sigma` voxels divides white noise's standard deviation.

    Parameters
    ----------
    sigma : float
        Gaussian width, voxels; 0 or less for no smoothing.

    Returns
    -------
    float
        ``(4 pi)^(3/4) sigma^(3/2)``, or 1 without smoothing.
    """
    return (4 * math.pi) ** 0.75 * sigma**1.5 if sigma > 0 else 1.0


def sample_voxels(data: ArrayLike, mask: ArrayLike | None = None, n: int = SAMPLE) -> np.ndarray:
    """A regular subsample of ``data`` (inside ``mask``) as float64, for statistics.

    Parameters
    ----------
    data : (nz, ny, nx) array_like
        Grey values (or a paged view of them).
    mask : (nz, ny, nx) bool array_like, optional
        Keep only the sampled voxels where it is true.
    n : int
        About how many voxels to sample: every ``round((data.size / n) ** (1/3))``-th
        voxel along each axis.

    Returns
    -------
    (m,) float64 ndarray
        The sampled grey values, flattened.
    """
    step = max(1, int(round((data.size / n) ** (1 / 3))))
    sub = np.asarray(data[::step, ::step, ::step], dtype=np.float64)
    if mask is not None:
        sub = sub[np.asarray(mask[::step, ::step, ::step], dtype=bool)]
    return sub.reshape(-1)


@dataclass
class NoiseEstimate:
    """Measured noise and contrast.

    Attributes
    ----------
    sigma : float
        Noise standard deviation of one voxel (grey values).
    contrast : float
        Material minus air grey value.
    cnr : float
        ``contrast / sigma`` (inf for a noise-free volume).
    threshold : float
        Otsu threshold of the sample.
    source : str
        ``'residual'``: `sigma` from the 6-neighbour residual and `contrast`
        the difference of the Otsu class means; ``'flat'``: both from the flat
        regions (:func:`flat_noise`), which gave the lower CNR with a noise
        correlation up to :data:`FLAT_MAX_CORRELATION`.
    sigma_residual : float
        The 6-neighbour residual's sigma (nan when not measured).
    flat : FlatNoise or None
        The flat-region measurement (None when too few voxels are flat).
    """

    sigma: float
    contrast: float
    cnr: float
    threshold: float
    source: str = "residual"
    sigma_residual: float = float("nan")
    flat: FlatNoise | None = None

    def correlation(self, s: float) -> float:
        """Noise left by a Gaussian of sigma `s` (voxels) over white noise's of the same `sigma`.

        1 for white noise (and without a flat-region measurement); above 1
        when neighbouring voxels share their noise.
        """
        return 1.0 if self.flat is None else self.flat.correlation(s)

    @property
    def flip_fraction(self) -> float:
        """Fraction of voxels that noise moves across a mid-way threshold."""
        return self.flip_fraction_at(0.5)

    def flip_fraction_at(self, level: float) -> float:
        """Fraction of voxels that noise moves across ``air + level * contrast``.

        The nearer class is ``min(level, 1 - level)`` of the contrast away.
        """
        if not math.isfinite(self.cnr):
            return 0.0
        margin = min(level, 1.0 - level) * self.cnr
        return float(0.5 * special.erfc(margin / math.sqrt(2)))


def smooth(data: ArrayLike, sigma: float, *, threads: int | None = None,
           progress: Callable[[int, int], None] | None = None) -> np.ndarray:
    """Gaussian smoothing as float32, in z-slabs on threads.

    Bitwise equal to ``ndimage.gaussian_filter(np.asarray(data, np.float32), sigma)``
    (mode ``'reflect'``): every slab carries a halo of the kernel's radius in z,
    and scipy's filter releases the GIL. Only one slab at a time is converted
    to float32 per thread (no full-volume copy of the input).

    Parameters
    ----------
    data : (nz, ny, nx) array_like
        Grey values.
    sigma : float
        Standard deviation in voxels.
    threads : int, optional
        Default: the CPUs available to this process.
    progress : callable, optional
        Called as ``progress(done, total)`` after each slab (from this thread).

    Returns
    -------
    (nz, ny, nx) float32 ndarray
    """
    from concurrent.futures import ThreadPoolExecutor

    from .distance import available_threads

    nz = data.shape[0]
    threads = available_threads() if threads is None else max(1, int(threads))
    halo = int(4.0 * float(sigma) + 0.5)  # scipy's radius at truncate=4
    step = max(16, -(-nz // (4 * threads)))
    out = np.empty(data.shape, dtype=np.float32)

    def one(k0):
        k1 = min(k0 + step, nz)
        e0, e1 = max(k0 - halo, 0), min(k1 + halo, nz)
        g = ndimage.gaussian_filter(np.asarray(data[e0:e1], dtype=np.float32), sigma)
        out[k0:k1] = g[k0 - e0:k1 - e0]

    starts = range(0, nz, step)
    if threads == 1 or len(starts) == 1:
        done = map(one, starts)
        for k, _ in enumerate(done):
            if progress is not None:
                progress(k + 1, len(starts))
    else:
        with ThreadPoolExecutor(threads) as ex:
            for k, _ in enumerate(ex.map(one, starts)):
                if progress is not None:
                    progress(k + 1, len(starts))
    return out


def otsu_threshold(values: ArrayLike) -> float:
    """Otsu's threshold of a grey-value sample.

    Parameters
    ----------
    values : array_like
        Grey values.

    Returns
    -------
    float
        Grey value (:func:`skimage.filters.threshold_otsu`).
    """
    from skimage.filters import threshold_otsu

    return float(threshold_otsu(values))


def _class_peak(values, bins: int = 128) -> float:
    """Grey value of the histogram peak of one class (smoothed over 2 bins)."""
    hist, edges = np.histogram(values, bins=bins)
    hist = ndimage.gaussian_filter1d(hist.astype(np.float64), 2.0)
    k = int(np.argmax(hist))
    return float(0.5 * (edges[k] + edges[k + 1]))


def midpoint_threshold(values: np.ndarray, otsu: float | None = None, noise: float = 0.0) -> float:
    """Half way between the air and material levels of :func:`class_peaks`.

    On a blurred edge the material surface is where the grey value is half way
    between air and material; Otsu's threshold itself moves towards the
    smaller class (measured: rod diameters +2.7 % at 18 % material, blur 1.5
    voxels), the levels do not.

    Parameters
    ----------
    values, otsu, noise
        As in :func:`class_peaks`.

    Returns
    -------
    float
        Grey value.
    """
    p0, p1 = class_peaks(values, otsu, noise)
    return 0.5 * (p0 + p1)


def class_peaks(values: np.ndarray, otsu: float | None = None, noise: float = 0.0) -> tuple[float, float]:
    """Grey levels ``(air, material)`` of the two Otsu classes.

    Air: the histogram peak of the lower class. Material: the larger of the
    upper class's peak and its 99th percentile less ``2.33 noise`` (the
    plateau, when small or blurred rods never fill a voxel with material, or
    when the tail of the air class swamps the material's peak).

    Parameters
    ----------
    values : (m,) ndarray
        Grey-value sample.
    otsu : float, optional
        Otsu's threshold of `values` (computed when not given).
    noise : float
        Noise standard deviation left in `values` (grey values).

    Returns
    -------
    air, material : float
        Grey values; both the threshold when a class is empty.
    """
    t = otsu_threshold(values) if otsu is None else otsu
    lo, hi = values[values <= t], values[values > t]
    if lo.size == 0 or hi.size == 0:
        return t, t
    top = float(np.percentile(hi, 99)) - 2.33 * noise
    return _class_peak(lo), max(_class_peak(hi), top)


def _gaussian_kernel(s: float, truncate: float) -> np.ndarray:
    """scipy's 1-D Gaussian kernel of sigma `s` (``ndimage.gaussian_filter1d`` of a unit impulse)."""
    r = int(truncate * s + 0.5)
    impulse = np.zeros(2 * r + 1)
    impulse[r] = 1.0
    return ndimage.gaussian_filter1d(impulse, s, truncate=truncate, mode="constant")


def _kernel_autocorrelation(s: float, lag: int) -> np.ndarray:
    """``sum_i g[i] g[i + d]`` of scipy's 1-D Gaussian of sigma `s` (truncate 4), for ``d = -lag..lag``."""
    if s <= 0:
        out = np.zeros(2 * lag + 1)
        out[lag] = 1.0
        return out
    g = _gaussian_kernel(s, 4.0)
    a = np.correlate(g, g, "full")
    c = a.size // 2
    a = np.pad(a, lag)
    return a[c:c + 2 * lag + 1]


@dataclass
class FlatNoise:
    """Noise of single voxels in the flat regions of a volume (:func:`flat_noise`).

    Attributes
    ----------
    sigma : float
        RMS deviation of a flat voxel from its class's local level (grey values).
    contrast : float
        Mean grey value of the flat material voxels minus that of the flat air voxels.
    counts : tuple of int
        Flat ``(air, material)`` voxels.
    rho : (2L+1, 2L+1, 2L+1) ndarray
        Autocorrelation of the deviations at lags ``-L..L`` (z, y, x), 1 at the centre.
    """

    sigma: float
    contrast: float
    counts: tuple
    rho: np.ndarray

    @property
    def cnr(self) -> float:
        """``contrast / sigma`` (inf without noise)."""
        return self.contrast / self.sigma if self.sigma > 0 else math.inf

    def correlation(self, s: float) -> float:
        """Noise left by a Gaussian of sigma `s` over what white noise of the same sigma keeps.

        ``sqrt(sum rho(d) A(d) / A(0))`` over the measured lags, ``A`` the
        autocorrelation of the discrete Gaussian: 1 for white noise, above 1
        for positively correlated noise (lags beyond :data:`MAX_LAG` are not
        counted). The level subtraction makes white noise read a few per cent
        under 1.
        """
        lag = self.rho.shape[0] // 2
        a = _kernel_autocorrelation(s, lag)
        a3 = a[:, None, None] * a[None, :, None] * a[None, None, :]
        return math.sqrt(max(float(np.sum(self.rho * a3)), 0.0) / float(a3[lag, lag, lag]))


def flat_noise(data: ArrayLike, mask: ArrayLike | None = None) -> FlatNoise | None:
    """Single-voxel noise, contrast and noise autocorrelation in the flat regions of a few central slabs.

    The 6-neighbour residual of :func:`measure_noise` reads correlated noise
    (neighbours sharing it) too low, and so does its edge test on noise that
    is large or clipped at the ends of the grey range. Here a voxel is flat
    when its neighbourhood (a Gaussian of :data:`FLAT_SIGMA` without the
    voxel's own 3 x 3 x 3 cube, which shares its noise) lies
    :data:`FLAT_MARGIN` of the contrast or more from the midpoint of the class
    levels: the neighbourhoods' class peaks (:func:`class_peaks`), then
    :data:`FLAT_PASSES` times the means of the flat voxels. A flat voxel's
    deviation from the in-plane local level of its class's flat voxels (a
    Gaussian of :data:`LEVEL_SIGMA`, without the voxel) is its noise. The
    autocorrelation of the deviations over the pairs of flat voxels (lags up
    to :data:`MAX_LAG`) says how much of it a Gaussian removes. The slabs are
    :data:`FLAT_WINDOW` voxels across at most, about the centre.

    Parameters
    ----------
    data : (nz, ny, nx) array_like
        Grey values (or a paged view of them).
    mask : (nz, ny, nx) bool array_like, optional
        Container interior.

    Returns
    -------
    FlatNoise or None
        None when fewer than :data:`FLAT_MIN` voxels of either class, or under
        :data:`FLAT_MIN_SHARE` of the voxels looked at, are flat (fibres a few
        voxels across leave no flat matrix).
    """
    nz, ny, nx = data.shape
    lag = MAX_LAG
    hr = int(3.0 * FLAT_SIGMA + 0.5)
    half = hr + lag
    y0, x0 = max(0, (ny - FLAT_WINDOW) // 2), max(0, (nx - FLAT_WINDOW) // 2)
    win = (slice(y0, y0 + FLAT_WINDOW), slice(x0, x0 + FLAT_WINDOW))
    if nz >= 2 * half + 1:
        picks = sorted({max(half, min(nz - 1 - half, int(f * nz))) for f in (0.25, 0.5, 0.75)})
        blocks = [(k - half, k + half + 1) for k in picks]
    else:
        blocks = [(0, nz)]
    k1 = _gaussian_kernel(FLAT_SIGMA, 3.0)
    inner = k1[hr - 1:hr + 2]                  # the weights of the voxel's 3 x 3 x 3 cube
    g0 = float(inner.sum() ** 3)
    parts = []
    for b0, b1 in blocks:
        blk = np.asarray(data[(slice(b0, b1),) + win], dtype=np.float32)
        i0, i1 = (half - lag, half + lag + 1) if b1 - b0 > 2 * half else (0, b1 - b0)
        raw = blk[i0:i1].astype(np.float64)
        cube = blk
        for ax in range(3):
            cube = ndimage.correlate1d(cube, inner, axis=ax, mode="reflect")
        near = (ndimage.gaussian_filter(blk, FLAT_SIGMA, truncate=3.0)[i0:i1] - cube[i0:i1]) / (1.0 - g0)
        inside = (np.ones(raw.shape, dtype=bool) if mask is None
                  else np.asarray(mask[(slice(b0 + i0, b0 + i1),) + win], dtype=bool))
        parts.append((raw, near, inside))
    nears = np.concatenate([near[inside] for _, near, inside in parts])
    raws = np.concatenate([raw[inside] for raw, _, inside in parts])
    least = max(FLAT_MIN, int(FLAT_MIN_SHARE * nears.size))
    air, mat = class_peaks(nears)
    for _ in range(FLAT_PASSES):
        # the levels again, as the means of the flat voxels: a tight packing
        # smooths its narrow gaps above the air level, and the first peaks with them
        if not mat > air:
            return None
        mid, con = 0.5 * (air + mat), mat - air
        lo, hi = nears < mid - FLAT_MARGIN * con, nears > mid + FLAT_MARGIN * con
        if lo.sum() < least or hi.sum() < least:
            return None
        air, mat = float(raws[lo].mean()), float(raws[hi].mean())
    if not mat > air:
        return None
    mid, con = 0.5 * (air + mat), mat - air
    g_own = 1.0 / (2.0 * math.pi * LEVEL_SIGMA**2)   # the voxel's own weight in the 2-D level Gaussian
    lv = (0.0, LEVEL_SIGMA, LEVEL_SIGMA)
    levels, num, den = ([], []), 0.0, 0.0
    for raw, near, inside in parts:
        dev = np.zeros_like(raw)
        flat = np.zeros(raw.shape, dtype=bool)
        for cls, sel in enumerate((inside & (near < mid - FLAT_MARGIN * con),
                                   inside & (near > mid + FLAT_MARGIN * con))):
            w = sel.astype(np.float64)
            tot = ndimage.gaussian_filter(raw * w, lv, truncate=3.0) - g_own * raw * w
            cnt = ndimage.gaussian_filter(w, lv, truncate=3.0) - g_own * w
            ok = sel & (cnt > 1e-3)
            dev[ok] = raw[ok] - tot[ok] / cnt[ok]
            flat |= ok
            levels[cls].append(raw[ok])
        # autocovariance over pairs of flat voxels (FFT, zero-padded by the largest lag)
        shp = [n + lag for n in raw.shape]
        axes = (0, 1, 2)
        f = np.fft.rfftn(dev * flat, shp, axes=axes)
        fm = np.fft.rfftn(flat.astype(np.float64), shp, axes=axes)
        idx = np.r_[0:lag + 1, -lag:0]
        pick = np.ix_(idx, idx, idx)
        num = num + np.fft.irfftn(f * np.conj(f), shp, axes=axes)[pick]
        den = den + np.rint(np.fft.irfftn(fm * np.conj(fm), shp, axes=axes)[pick])
    lo, hi = np.concatenate(levels[0]), np.concatenate(levels[1])
    if lo.size < least or hi.size < least:
        return None
    cov = np.fft.fftshift(num / np.maximum(den, 1.0))
    var = float(cov[lag, lag, lag])
    if var > 0:
        rho = cov / var
    else:
        rho = np.zeros(cov.shape)
        rho[lag, lag, lag] = 1.0
    return FlatNoise(sigma=math.sqrt(max(var, 0.0)), contrast=float(hi.mean() - lo.mean()),
                     counts=(int(lo.size), int(hi.size)), rho=rho)


def measure_noise(data: ArrayLike, mask: ArrayLike | None = None, *, where: str = "volume") -> NoiseEstimate:
    """Noise, contrast and Otsu threshold of a volume.

    The noise is the robust (MAD) spread of the difference between each voxel
    and the mean of its 6 face neighbours, scaled to one voxel's noise
    (``sqrt(1 + 1/6)``) and taken on the voxels of each Otsu class away from
    edges, so that smooth grey-value ramps (blur) do not count as noise; the
    contrast is the difference of the Otsu class means. When the flat regions
    (:func:`flat_noise`) give a lower CNR (correlated noise, or noise so large
    that the classes overlap and clip), their sigma and contrast are taken,
    unless their noise correlation is over :data:`FLAT_MAX_CORRELATION`.

    Parameters
    ----------
    data : (nz, ny, nx) array_like
        Grey values (or a paged view of them).
    mask : (nz, ny, nx) bool array_like, optional
        Container interior.
    where : str
        What the volume is, for the messages.

    Returns
    -------
    NoiseEstimate
        Sigma 0 (CNR inf) when fewer than 100 voxels are away from edges.

    Raises
    ------
    InputError
        If no voxel is inside the mask, or the volume (inside the mask) has a
        single grey value.
    """
    values = sample_voxels(data, mask)
    if values.size == 0:
        raise InputError(f"{where}: no voxels inside the container")
    lo, hi = float(values.min()), float(values.max())
    if not hi > lo:
        raise InputError(f"{where}: has no contrast (every voxel is {lo:g})")
    thr = otsu_threshold(values)
    c0, c1 = values[values <= thr].mean(), values[values > thr].mean()
    contrast = float(c1 - c0)
    # Noise from a few central slabs (cheap) of 3 slices each.
    nz = data.shape[0]
    picks = sorted({max(1, min(nz - 2, int(f * nz))) for f in (0.25, 0.5, 0.75)}) if nz >= 3 else []
    resid = []
    for k in picks:
        blk = np.asarray(data[k - 1:k + 2], dtype=np.float64)
        c = blk[1, 1:-1, 1:-1]
        nb = (blk[0, 1:-1, 1:-1] + blk[2, 1:-1, 1:-1] + blk[1, :-2, 1:-1] + blk[1, 2:, 1:-1]
              + blk[1, 1:-1, :-2] + blk[1, 1:-1, 2:]) / 6.0
        r = c - nb
        # away from edges: the neighbourhood is on one side of the threshold
        keep = np.abs(nb - thr) > 0.35 * contrast
        if mask is not None:
            keep &= np.asarray(mask[k, 1:-1, 1:-1], dtype=bool)
        resid.append(r[keep])
    r = np.concatenate(resid) if resid else np.zeros(0)
    if r.size < 100:
        sigma = 0.0
    else:
        sigma = float(1.4826 * np.median(np.abs(r - np.median(r))) / math.sqrt(1 + 1 / 6))
    cnr = contrast / sigma if sigma > 0 else math.inf
    flat = flat_noise(data, mask) if nz >= 3 else None
    if flat is not None and flat.cnr < cnr and flat.correlation(1.0) <= FLAT_MAX_CORRELATION:
        return NoiseEstimate(sigma=flat.sigma, contrast=flat.contrast, cnr=flat.cnr, threshold=thr, source="flat",
                             sigma_residual=sigma, flat=flat)
    return NoiseEstimate(sigma=sigma, contrast=contrast, cnr=cnr, threshold=thr, sigma_residual=sigma, flat=flat)


@dataclass
class BinariseReport:
    """What :func:`binarise` measured and decided.

    Attributes
    ----------
    threshold : float
        Grey value of the rod/air threshold (of the smoothed volume).
    method : str
        One of :data:`METHODS`.
    noise_sigma, contrast, cnr : float
        As in :class:`NoiseEstimate` (of the unsmoothed volume).
    denoise_sigma : float
        Gaussian smoothing, voxels (0 for none).
    decision : str
        One line: whether and why the volume was smoothed.
    along : bool
        Smoothed along the local axes (:mod:`.orient`), not by a Gaussian alone.
    core_threshold : float
        Grey value of the core binary (nan without a core level).
    peaks : tuple of float
        ``(air, material)`` grey levels (:func:`class_peaks`).
    noise_from : str
        ``'residual'`` or ``'flat'`` (:attr:`NoiseEstimate.source`).
    noise_sigma_residual : float
        The 6-neighbour residual's sigma (grey values).
    noise_sigma_flat : float
        Single-voxel sigma in the flat regions (nan when too few voxels are flat).
    noise_correlation : float
        Noise left by a Gaussian of sigma 1 voxel over what white noise of the
        same sigma keeps (:meth:`FlatNoise.correlation`; 1 white, nan unmeasured).
    material_ratio : float
        The sample's material by its mean grey value between the two levels
        over its share above the threshold (:func:`material_ratio`): 1 to
        within about 0.1 when the air level is pure air's.
    """

    threshold: float
    method: str
    noise_sigma: float
    contrast: float
    cnr: float
    denoise_sigma: float
    decision: str
    along: bool = False                # smoothed along the local axes (:mod:`.orient`), not by a Gaussian
    core_threshold: float = float("nan")
    peaks: tuple = (float("nan"), float("nan"))
    noise_from: str = "residual"
    noise_sigma_residual: float = float("nan")
    noise_sigma_flat: float = float("nan")
    noise_correlation: float = float("nan")
    material_ratio: float = float("nan")

    def as_dict(self) -> dict:
        """The fields as a dict (a copy)."""
        return dict(self.__dict__)


def denoise_decision(noise: NoiseEstimate, denoise: str | bool | float | None = "auto",
                     core_level: float | None = None) -> tuple[float, str]:
    """Gaussian sigma (voxels, 0 for none) and a one-line reason, from the measured noise.

    ``'auto'`` smooths only when noise would flip more than :data:`MAX_FLIP` of
    the voxels at the midpoint or at `core_level`, whichever is nearer a class;
    ``False``/``None``/0 never; a number is that sigma; ``'along'`` smooths
    along the local axes of the objects (:func:`.orient.smooth_along`), then
    by a Gaussian of :data:`.orient.AFTER_SIGMA`.

    Parameters
    ----------
    noise : NoiseEstimate
        Of the unsmoothed volume.
    denoise : 'auto', 'along', bool, float or None
        As in :func:`binarise`.
    core_level : float, optional
        Level of the core binary (fraction of the contrast).

    Returns
    -------
    sigma : float
        Gaussian sigma, voxels (0 for none).
    decision : str
        One line.
    """
    sigma = 0.0
    if denoise == "along":
        sigma = AFTER_SIGMA
        decision = (f"denoised along the objects' axes (measured CNR {noise.cnr:.1f}): each voxel averaged "
                    f"over {2 * REACH + 1} voxels of its local axis, then a Gaussian of sigma {sigma:.2f} voxel")
    elif denoise == "auto":
        # Every threshold used must be safe from noise: the midpoint, and the
        # core level (nearer the material peak, so it needs a higher CNR).
        levels = [0.5] + ([core_level] if core_level is not None else [])
        level = min(levels, key=lambda v: min(v, 1.0 - v))
        flip = noise.flip_fraction_at(level)
        if flip > MAX_FLIP:
            # Aim at the CNR that keeps that level's flips below MAX_FLIP, at least TARGET_CNR.
            need = max(TARGET_CNR, float(special.erfcinv(2 * MAX_FLIP)) * math.sqrt(2) / min(level, 1 - level))
            # the Gaussian s whose gaussian_noise_factor(s) is need / cnr
            s = (need / noise.cnr / gaussian_noise_factor(1.0)) ** (2 / 3)
            if noise.source == "flat":
                # correlated noise: a Gaussian leaves correlation(s) times more (never taken as less)
                grid = np.arange(0.7, 3.0 + 1e-9, 0.05)
                ok = [g for g in grid if g >= s * max(1.0, noise.correlation(g)) ** (2 / 3)]
                s = max(s, ok[0] if ok else 3.0)
            sigma = float(min(max(s, 0.7), 3.0))
            decision = (f"denoised: measured CNR {noise.cnr:.1f}{_flat_note(noise)} would misclassify "
                        f"{flip:.1e} of voxels at the {level:g} level; Gaussian sigma {sigma:.2f} voxel")
        else:
            decision = f"not denoised: measured CNR {noise.cnr:.1f}{_flat_note(noise)} is enough"
    elif denoise is False or denoise is None or denoise == 0:
        decision = "not denoised (option)"
    else:
        sigma = float(denoise)
        decision = f"denoised (option): Gaussian sigma {sigma:.2f} voxel"
    return sigma, decision


def _flat_note(noise: NoiseEstimate) -> str:
    """`` (flat regions; ...)`` when the flat regions gave the CNR, else empty."""
    if noise.source != "flat" or not math.isfinite(noise.sigma_residual) or noise.sigma_residual <= 0:
        return ""
    return (f" (single voxels in flat regions; the neighbour residual reads sigma {noise.sigma_residual:.3g}, "
            f"{noise.sigma / noise.sigma_residual:.2f}x less, noise correlation {noise.correlation(1.0):.2f})")


def threshold_from_sample(values: np.ndarray, otsu: float, noise: NoiseEstimate, sigma: float, method: str, *,
                          along: bool = False) -> tuple[float, tuple[float, float]]:
    """The threshold of `method` and the two class peaks, from a grey-value sample.

    `otsu` is Otsu's threshold of `values`; `sigma` the Gaussian smoothing
    (voxels, 0 for none) the sample went through, which leaves ``noise.sigma``
    reduced as white noise through a Gaussian; `along`, after the line average
    of :func:`.orient.smooth_along`.

    Parameters
    ----------
    values : (m,) ndarray
        Grey-value sample (of the smoothed volume).
    otsu : float
        Otsu's threshold of `values`.
    noise : NoiseEstimate
        Of the unsmoothed volume.
    sigma : float
        Gaussian smoothing of the sample, voxels.
    method : str
        ``'otsu'``: the threshold is `otsu`; otherwise the midpoint of the peaks.
    along : bool
        The sample was also averaged along the local axes.

    Returns
    -------
    threshold : float
    peaks : (float, float)
        ``(air_peak, rod_peak)`` grey values.
    """
    noise_left = noise.sigma / gaussian_noise_factor(sigma)
    if along:
        noise_left /= along_noise_factor()
    peaks = class_peaks(values, otsu, noise_left)
    thr = otsu if method == "otsu" else 0.5 * (peaks[0] + peaks[1])
    return thr, peaks


#: Binarisation methods (see :func:`binarise`).
METHODS = ("midpoint", "otsu", "hysteresis")


def choose_thresholds(data: ArrayLike, mask: ArrayLike | None = None, *, method: str = "midpoint",
                      denoise: str | bool | float | None = "auto", where: str = "volume",
                      core_level: float | None = CORE_GREY,
                      smoothed_sample: Callable[[float], np.ndarray] | None = None) -> BinariseReport:
    """The noise, the denoising and the thresholds of a volume (see :func:`binarise`).

    Parameters
    ----------
    data : (nz, ny, nx) array_like
        Grey values (or a paged view of them).
    mask : array_like, optional
        Container interior (indexable like `data`).
    method, denoise, where, core_level
        As in :func:`binarise`.
    smoothed_sample : callable, optional
        ``smoothed_sample(sigma)``: the regular subsample (:func:`sample_voxels`)
        of the volume smoothed with `sigma`; default: smooth the whole volume.

    Returns
    -------
    BinariseReport

    Raises
    ------
    InputError
        For an unknown `method`, or as :func:`measure_noise`.
    """
    if method not in METHODS:
        raise InputError(f"threshold: {method!r} is not 'midpoint', 'otsu' or 'hysteresis'")
    noise = measure_noise(data, mask, where=where)
    sigma, decision = denoise_decision(noise, denoise, core_level)
    along = denoise == "along"
    if sigma > 0 or along:
        if smoothed_sample is not None:
            values = smoothed_sample(sigma)
        else:
            values = sample_voxels(smooth(smooth_along(data) if along else data, sigma), mask)
        thr = otsu_threshold(values)
    else:
        values = sample_voxels(data, mask)
        thr = noise.threshold
    thr, peaks = threshold_from_sample(values, thr, noise, sigma, method, along=along)
    rep = BinariseReport(threshold=thr, method=method, noise_sigma=noise.sigma, contrast=noise.contrast,
                         cnr=noise.cnr, denoise_sigma=sigma, decision=decision, along=along,
                         peaks=(float(peaks[0]), float(peaks[1])), noise_from=noise.source,
                         noise_sigma_residual=noise.sigma_residual,
                         noise_sigma_flat=math.nan if noise.flat is None else noise.flat.sigma,
                         noise_correlation=math.nan if noise.flat is None else noise.flat.correlation(1.0))
    if core_level is not None:
        rep.core_threshold = float(peaks[0] + core_level * (peaks[1] - peaks[0]))
    rep.material_ratio = material_ratio(values, thr, peaks)
    return rep


#: :func:`material_ratio` below which the air level is not pure air's (warned of): 0.99-1.13 on the bundled
#: samples and the phi benchmark's scenes within its targets; 0.31 for the spheres' table at 8 voxels per
#: diameter (whose pores are narrower than the blur), 0.05 at a blur of 2.5 voxels.
MIN_MATERIAL_RATIO = 0.7


def material_ratio(values: np.ndarray, threshold: float, peaks: tuple[float, float]) -> float:
    """The material of a grey-value sample by its mean over its share above `threshold`.

    A blur moves material but keeps the mean grey value, so ``(mean - air) /
    (material - air)`` is the sample's material fraction whatever the blur;
    the share above the midpoint threshold is nearly the same (within about
    10 %). When no voxel of the sample is pure air (pores narrower than the
    blur), the air peak is that of the mixed voxels: it lies high, the mean
    reads little material and the ratio falls far below 1.

    Parameters
    ----------
    values : (m,) ndarray
        Grey-value sample (of the smoothed volume: the mean is kept).
    threshold : float
        The rod/air threshold.
    peaks : (float, float)
        ``(air, material)`` grey levels.

    Returns
    -------
    float
        NaN when the levels are not ordered or nothing is above the threshold.
    """
    air, mat = float(peaks[0]), float(peaks[1])
    above = float(np.mean(values > threshold)) if values.size else 0.0
    if not (mat > air and above > 0):
        return float("nan")
    return float((np.mean(values, dtype=np.float64) - air) / (mat - air) / above)


def apply_thresholds(work: ArrayLike, *, method: str, threshold: float, core_threshold: float, contrast: float,
                     mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(binary, core)``: rod material of smoothed grey values, and the part above the core level.

    ``'hysteresis'`` keeps a voxel above ``threshold - contrast / 4`` when it is
    connected to one above ``threshold + contrast / 4``. Outside `mask` is background.

    Parameters
    ----------
    work : (nz, ny, nx) array_like
        Grey values (smoothed as decided).
    method : str
        One of :data:`METHODS`.
    threshold, core_threshold : float
        Grey values (:class:`BinariseReport`).
    contrast : float
        Material minus air grey value.
    mask : (nz, ny, nx) bool ndarray, optional
        Container interior.

    Returns
    -------
    binary : (nz, ny, nx) bool ndarray
        Rod material.
    core : (nz, ny, nx) bool ndarray
        The voxels of `binary` above `core_threshold`.
    """
    if method != "hysteresis":
        binary = np.asarray(work > threshold)
    else:
        from skimage.filters import apply_hysteresis_threshold

        q = 0.25 * contrast
        binary = apply_hysteresis_threshold(np.asarray(work), threshold - q, threshold + q)
    if mask is not None:
        binary &= mask
    core = np.asarray(work > core_threshold) & binary
    return binary, core


def binarise(data: ArrayLike, mask: np.ndarray | None = None, *, method: str = "midpoint",
             denoise: str | bool | float | None = "auto", where: str = "volume", core_level: float | None = None,
             progress: Callable[[int, int], None] | None = None
             ) -> tuple[np.ndarray, BinariseReport] | tuple[np.ndarray, np.ndarray, BinariseReport]:
    """Rod material as a boolean volume.

    Parameters
    ----------
    data : (nz, ny, nx) ndarray
        Grey values (rods bright).
    mask : (nz, ny, nx) bool ndarray, optional
        Container interior; outside is background.
    method : {'midpoint', 'otsu', 'hysteresis'}
        ``'midpoint'`` (default): half way between the grey-value peaks of the
        two Otsu classes (:func:`midpoint_threshold`); ``'otsu'``: Otsu's
        threshold itself; ``'hysteresis'``: between the thresholds a quarter
        of the contrast below and above the midpoint (a voxel above the low one
        counts when it is connected to one above the high one).
    denoise : 'auto', 'along', bool or float
        ``'auto'``: Gaussian smoothing only when the measured noise would flip
        more than :data:`MAX_FLIP` of the voxels; ``False``: never; a float: that
        smoothing sigma in voxels; ``'along'``: averaged along the objects'
        local axes (:func:`.orient.smooth_along`, for fibres).
    where : str
        What the volume is, for the messages.
    core_level : float, optional
        Also return the *core* binary: voxels above ``air + core_level *
        (material - air)`` (class peaks). Blur fills the wedge between touching
        rods to about half contrast; a higher level leaves the wedge out, so
        that the distance map of the core binary has deep necks between rods.
    progress : callable, optional
        Called as ``progress(done, total)``: per slab of the smoothing (when
        there is one), then once when the thresholds are applied.

    Returns
    -------
    binary : (nz, ny, nx) bool ndarray
    core : (nz, ny, nx) bool ndarray, only with `core_level`
        `binary` itself when no voxel reaches the core level.
    report : BinariseReport

    Raises
    ------
    InputError
        When no voxel inside the container is above the threshold, or as
        :func:`choose_thresholds`.
    """
    smoothed = {}

    def smoothed_sample(sigma):
        prog = None if progress is None else (lambda k, n: progress(k, n + 1))
        smoothed["work"] = smooth(smooth_along(data) if denoise == "along" else data, sigma, progress=prog)
        return sample_voxels(smoothed["work"], mask)

    rep = choose_thresholds(data, mask, method=method, denoise=denoise, where=where, core_level=core_level,
                            smoothed_sample=smoothed_sample)
    work = smoothed.get("work", data)
    binary, core = apply_thresholds(work, method=method, threshold=rep.threshold, core_threshold=rep.core_threshold,
                                    contrast=rep.contrast, mask=mask)
    if not binary.any():
        raise InputError(f"{where}: no voxel is above the threshold {rep.threshold:g} inside the container")
    if progress is not None:
        progress(1, 1)
    if core_level is None:
        return binary, rep
    if not core.any():
        core = binary
    return binary, core, rep
