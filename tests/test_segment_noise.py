"""The noise estimate on correlated noise: white noise blurred by a known Gaussian."""

import math

import numpy as np
import pytest
from scipy import ndimage

from xraypack.segment.binarise import CORE_GREY, denoise_decision, measure_noise

SIGMA = 0.25          # single-voxel noise, rod contrast 1: CNR 4


def _kernel(s):
    """scipy's 1-D Gaussian of sigma `s` (truncate 4)."""
    r = int(4 * s + 0.5)
    g = np.exp(-0.5 * (np.arange(-r, r + 1) / s) ** 2)
    return g / g.sum()


def _rods_in_noise(blur, seed=0, shape=(40, 96, 96), sigma=SIGMA):
    """Rods along z (radius 8 voxels, grey 1 in air 0) plus white noise blurred by `blur`, `sigma` per voxel.

    Returns the volume and the white noise's sigma before the blur.
    """
    img = np.zeros(shape, np.float32)
    yy, xx = np.mgrid[:shape[1], :shape[2]]
    for cy in range(12, shape[1], 24):
        for cx in range(12, shape[2], 24):
            img[:, (yy - cy) ** 2 + (xx - cx) ** 2 < 64] = 1.0
    white = np.random.default_rng(seed).standard_normal(shape)
    # a separable Gaussian keeps sum(g**2) per axis of the white noise's variance
    sw = sigma / math.sqrt(np.sum(_kernel(blur) ** 2) ** 3) if blur > 0 else sigma
    noise = ndimage.gaussian_filter(white, blur) if blur > 0 else white
    return img + (sw * noise).astype(np.float32), sw


def _left_after(s, blur, sw):
    """Noise standard deviation left by a Gaussian of `s` after the blur (exact, discrete)."""
    k = np.convolve(_kernel(blur), _kernel(s)) if blur > 0 else _kernel(s)
    return sw * np.sum(k ** 2) ** 1.5


def test_single_voxel_noise_of_blurred_white_noise():
    data, sw = _rods_in_noise(0.7)
    est = measure_noise(data)
    # neighbours share the noise: the 6-neighbour residual reads it half as large
    assert est.sigma_residual < 0.6 * SIGMA
    assert est.source == "flat"
    assert est.sigma == pytest.approx(SIGMA, rel=0.05)
    assert est.contrast == pytest.approx(1.0, rel=0.05)
    # a Gaussian of 1 voxel leaves 2.8x what white noise of that sigma would keep
    truth = _left_after(1.0, 0.7, sw) / _left_after(1.0, 0.0, SIGMA)
    assert est.correlation(1.0) == pytest.approx(truth, rel=0.1)
    # so auto smooths until the core level is safe: smoothed CNR near the 14.9 it needs
    s, decision = denoise_decision(est, "auto", CORE_GREY)
    assert "flat regions" in decision
    assert 1.0 / _left_after(s, 0.7, sw) > 0.9 * 14.9


def test_white_noise_reads_the_same_both_ways():
    data, _ = _rods_in_noise(0.0, seed=1, sigma=0.4)
    est = measure_noise(data)
    assert est.flat.sigma == pytest.approx(0.4, rel=0.03)
    assert est.sigma_residual == pytest.approx(0.4, rel=0.05)
    assert est.correlation(1.0) == pytest.approx(1.0, abs=0.06)
    # CNR 2.5: white noise's Gaussian for a smoothed CNR of 14.88 (the core level's)
    s, _ = denoise_decision(est, "auto", CORE_GREY)
    assert s == pytest.approx((14.88 / 2.5 / (4 * math.pi) ** 0.75) ** (2 / 3), abs=0.05)


def _short_rods(cnr, shape=(40, 72, 72)):
    """Nine rods along z (radius 6 voxels, 28 long, grey 1 in air 0) plus white noise of sigma ``1 / cnr``."""
    img = np.zeros(shape, np.float32)
    yy, xx = np.mgrid[:shape[1], :shape[2]]
    for cy in range(12, shape[1], 24):
        for cx in range(12, shape[2], 24):
            img[6:34, (yy - cy) ** 2 + (xx - cx) ** 2 < 36] = 1.0
    return img + np.random.default_rng(0).normal(0.0, 1.0 / cnr, shape).astype(np.float32)


@pytest.mark.parametrize("cnr", [0.8, 4.0])
def test_noise_below_the_limit_is_warned(cnr):
    from xraypack.segment import segment_volume
    from xraypack.segment.pipeline import MIN_CNR

    rep = segment_volume(_short_rods(cnr), voxel_size=0.1).report
    lim = rep["noise_limit"]
    assert lim["cnr"] == pytest.approx(cnr, rel=0.1)   # the CNR built in
    low = [w for w in rep["warnings"] if "contrast-to-noise ratio" in w]
    assert lim["enough"] == (cnr >= MIN_CNR)
    assert len(low) == (cnr < MIN_CNR)
    if low:
        assert f"{lim['cnr']:.2f}" in low[0] and "more dose" in low[0]


def test_material_ratio_is_one_for_pure_levels_and_falls_when_the_air_level_is_mixed():
    from xraypack.segment.binarise import material_ratio

    rng = np.random.default_rng(0)
    values = np.where(rng.random(100_000) < 0.4, 150.0, 20.0)   # 40 % material, two pure levels
    assert material_ratio(values, 85.0, (20.0, 150.0)) == pytest.approx(1.0, abs=1e-12)
    # blurred: the levels mixed evenly about the threshold keep the mean (and so the ratio)
    mixed = np.concatenate([values, np.full(1000, 85.0 - 10.0), np.full(1000, 85.0 + 10.0)])
    assert material_ratio(mixed, 85.0, (20.0, 150.0)) == pytest.approx(1.0, abs=0.02)
    # an air level read from mixed voxels (no pure air): the mean holds a small share of the material
    assert material_ratio(values, 110.0, (70.0, 150.0)) < 0.7
    assert math.isnan(material_ratio(values, 85.0, (150.0, 20.0)))
