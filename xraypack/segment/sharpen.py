"""Sharpening of a scan whose blur fills the wedges between touching rods, for the rod cores only.

When the PSF width ``s`` (of the smoothed grey values) is a large share of
the rod radius ``a``, the grey value at the contact line of two parallel
touching rods exceeds the value on their axes (at ``s = a / 2`` a rod's axis
holds ``1 - exp(-2)`` = 0.86 of the contrast, the contact about 0.84), so
no grey level keeps the rods' cores apart and the cores of a whole layer
join. Above :data:`SHARPEN_ABOVE` the cores are taken from the grey values
deconvolved to the width ``TARGET a`` by a Wiener-type filter

    W(k) = Ht(k) H(k) / (H(k)^2 + balance (1 - Ht(k)^2)),

``H`` and ``Ht`` the Gaussian transfer functions of the measured and the
target widths: ``W(0) = 1`` (the grey levels of large regions are kept), and
``balance`` bounds the gain where ``H`` is small (the noise). Only the rod
cores (the watershed's markers) come from the sharpened values: the
material, the flood and every grey-value measurement keep the scan's own.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.fft

__all__ = ["SHARPEN_ABOVE", "TARGET", "MARGIN", "BALANCE", "sharpen_plan", "sharpen", "reach", "noise_gain"]

#: PSF width over rod radius above which the cores come from sharpened grey values.
SHARPEN_ABOVE = 0.45
#: Width (over the rod radius) the grey values are sharpened to.
TARGET = 0.3
#: Factor on the measured PSF width. In a dense packing the touching neighbours make the edge
#: profile read the width 13 % low at a blur of 1.5 voxels and 22 % low at 2 (the true width is
#: up to 1.29 times the measured); a filter 10 % too wide changes no rod found, one 20 % too
#: narrow leaves the cores joined and broken.
MARGIN = 1.4
#: Wiener balance of the filter (the noise's power over the image's, per voxel).
BALANCE = 0.01


def sharpen_plan(psf: float, radius: float, *, smoothing: float = 0.0) -> tuple[float, float] | None:
    """``(width, target)`` in voxels when the blur needs the cores sharpened, else None.

    Parameters
    ----------
    psf : float
        The scan's PSF width as measured (:func:`.material.fit_blur`), in
        voxels; it is taken :data:`MARGIN` times wider.
    radius : float
        Rod radius, in voxels.
    smoothing : float
        Width of the denoising's Gaussian, in voxels.

    Returns
    -------
    tuple of float or None
        ``width = hypot(MARGIN psf, smoothing)`` and ``TARGET radius``; None
        when `psf` or `radius` is not finite and positive, or when
        ``width <= SHARPEN_ABOVE radius``.
    """
    if not (math.isfinite(psf) and math.isfinite(radius) and psf > 0 and radius > 0):
        return None
    width = math.hypot(MARGIN * psf, smoothing)
    if width <= SHARPEN_ABOVE * radius:
        return None
    return float(width), float(TARGET * radius)


def reach(sigma: float) -> int:
    """Voxels of context the filter needs on each side (its kernel's reach), for `sigma` in voxels."""
    return int(math.ceil(4.0 * sigma)) + 2


def _k2(shape: tuple) -> np.ndarray:
    """Squared angular frequency (radians per voxel) on the real-FFT grid of `shape`, float32."""
    k = [scipy.fft.fftfreq(n) for n in shape[:-1]] + [scipy.fft.rfftfreq(shape[-1])]
    k2 = np.zeros([len(x) for x in k], dtype=np.float32)
    for ax, x in enumerate(k):
        k2 += ((2 * np.pi * x).astype(np.float32) ** 2).reshape([-1 if a == ax else 1 for a in range(len(k))])
    return k2


def _transfer(k2: np.ndarray, sigma: float, target: float, balance: float) -> np.ndarray:
    """The filter ``W`` at squared frequencies `k2`."""
    h = np.exp(-0.5 * sigma**2 * k2)
    ht = np.exp(-0.5 * target**2 * k2)
    return (ht * h / (h * h + balance * (1.0 - ht * ht))).astype(np.float32)


def sharpen(work: np.ndarray, sigma: float, target: float, *, balance: float = BALANCE,
            workers: int | None = None) -> np.ndarray:
    """Deconvolve `work` from the Gaussian width `sigma` to `target` (voxels), as float32.

    The volume is padded by reflection by :func:`reach` voxels on every side,
    so that the FFT's wrap-around does not reach it.

    Parameters
    ----------
    work : (nz, ny, nx) ndarray
        Grey values.
    sigma, target : float
        Gaussian PSF widths before and after, in voxels (``target < sigma``).
    balance : float
        Wiener balance (:data:`BALANCE`).
    workers : int, optional
        Threads of the FFT (default: the CPUs available to this process).

    Returns
    -------
    (nz, ny, nx) float32 ndarray
    """
    from .distance import available_threads

    workers = available_threads() if workers is None else max(1, int(workers))
    r = reach(sigma)
    padded = np.pad(np.asarray(work, dtype=np.float32), [(min(r, n - 1), min(r, n - 1)) for n in work.shape],
                    mode="reflect")
    f = scipy.fft.rfftn(padded, workers=workers)
    f *= _transfer(_k2(padded.shape), sigma, target, balance)
    out = scipy.fft.irfftn(f, s=padded.shape, workers=workers)
    del f
    crop = tuple(slice(min(r, n - 1), min(r, n - 1) + n) for n in work.shape)
    return np.ascontiguousarray(out[crop], dtype=np.float32)


def noise_gain(sigma: float, target: float, *, balance: float = BALANCE, smoothed: float = 0.0) -> float:
    """How much the filter multiplies the standard deviation of white noise smoothed by `smoothed` voxels.

    Parameters
    ----------
    sigma, target, balance
        As :func:`sharpen`.
    smoothed : float
        Gaussian width (voxels) the noise was smoothed with before (the denoising).

    Returns
    -------
    float
        ``sqrt(mean((W G)^2) / mean(G^2))`` over a 64^3 grid, ``G`` the smoothing's transfer.
    """
    k2 = _k2((64, 64, 64)).astype(np.float64)
    w = _transfer(k2, sigma, target, balance).astype(np.float64)
    g = np.exp(-0.5 * smoothed**2 * k2)
    weight = np.full(w.shape, 2.0)
    weight[..., 0] = 1.0   # the real FFT's half grid: the other half mirrors all but the first plane
    return float(np.sqrt(np.sum(weight * (w * g) ** 2) / np.sum(weight * g**2)))
