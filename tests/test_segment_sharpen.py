"""Cores from sharpened grey values when the blur fills the wedges between touching rods.

Checked against the closed form of Gaussians composing (a point blurred by
``s`` and sharpened to ``t`` is the point blurred by ``t``) and against the
true table of a packing blurred by half the rod radius.
"""

import math

import numpy as np
import pytest
from scipy import ndimage

from xraypack.compare import match_rods
from xraypack.rodtable import read_rod_table
from xraypack.samples import DATA
from xraypack.segment import segment_volume
from xraypack.segment.sharpen import MARGIN, SHARPEN_ABOVE, TARGET, noise_gain, sharpen, sharpen_plan
from xraypack.synth.ct import render_ct


def test_sharpening_a_blurred_ball_gives_the_target_blur():
    z, y, x = np.mgrid[:48, :48, :48] - 23.5
    ball = (z * z + y * y + x * x < 36).astype(np.float64)
    blurred = ndimage.gaussian_filter(ball, 1.5, truncate=6)
    want = ndimage.gaussian_filter(ball, 1.0, truncate=6)
    got = sharpen(blurred, 1.5, 1.0, balance=1e-6)
    assert np.abs(blurred - want).max() > 0.15            # the two widths differ by this much
    assert np.abs(got - want).max() < 0.01
    assert got.sum() == pytest.approx(ball.sum(), rel=1e-4)   # W(0) = 1: the material stays


def test_noise_gain_of_no_sharpening_is_one():
    # target = width: W = H^2 / (H^2 + balance (1 - H^2)), which is 1 at balance 0
    assert noise_gain(1.5, 1.5, balance=0.0, smoothed=0.7) == pytest.approx(1.0, abs=1e-9)
    assert noise_gain(2.0, 1.0, smoothed=0.7) > 1.0


def test_the_plan_sharpens_only_past_its_share_of_the_radius():
    a = 4.0
    edge = SHARPEN_ABOVE * a / MARGIN
    assert sharpen_plan(0.95 * edge, a) is None
    width, target = sharpen_plan(1.05 * edge, a)
    assert width == pytest.approx(MARGIN * 1.05 * edge) and target == pytest.approx(TARGET * a)
    assert sharpen_plan(math.nan, a) is None


@pytest.mark.slow
def test_a_packing_blurred_by_half_the_rod_radius_is_found_rod_by_rod():
    # the bundled alpha 8 packing at 8 voxels per diameter, blur 2 voxels: the cores of the raw grey
    # values join and break (446 rods found for 232 without sharpening)
    truth = read_rod_table(DATA / "alpha8_narrow.csv")
    vs = float(np.median(truth.diameters)) / 8
    vol = render_ct(truth, voxel_size=vs, blur=2.0, cnr=5.0, wall=3.0, cupping=0.1, air=0.1, dtype="uint8", seed=1)
    res = segment_volume(vol.data, voxel_size=vs, shape=truth.shape)
    assert res.report["sharpen"]["sharpened"]
    s = match_rods(truth, res.table).summary(vs)
    assert s["recall"] >= 0.99 and s["precision"] >= 0.95
