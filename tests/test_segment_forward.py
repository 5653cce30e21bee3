"""The found rods imaged again (segment.forward): partial volumes, PSF width, registration, deficits.

Truths: a rod's volume pi a^2 L; the axis of a long blurred cylinder holds
``1 - exp(-a^2 / 2 sigma^2)`` of its contrast; rods rendered by the synth
renderer with a known PSF, moved by known amounts or given wrong diameters
before the fit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from xraypack.rodtable import RodTable
from xraypack.segment.forward import forward_fit, pooled_diameters, rods_image, rods_model
from xraypack.segment.material import core_deficits
from xraypack.synth.ct import render_ct
from xraypack.synth.rasterise import render_volume

VS = 0.1          # mm
SHAPE = (60, 48, 48)


def _rods():
    """Four separate rods of D 0.8 mm (8 voxels), L 4 mm, inside SHAPE, in image order (z, y, x) mm."""
    center = np.array([[3.0, 1.3, 1.3], [3.0, 1.3, 3.5], [3.0, 3.5, 1.3], [3.0, 3.5, 3.45]])
    axis = np.array([[1.0, 0.0, 0.0], [0.96, 0.28, 0.0], [0.95, 0.0, 0.3122], [0.9, 0.3, 0.3162]])
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    return center, axis, np.full(4, 4.0), np.full(4, 0.8)


def _volume(center, axis, length, diameter, *, blur, cnr=None, seed=0):
    """The synth renderer's CT volume of the rods (container frame x, y, z = image x, y, z here)."""
    table = RodTable(centers=center[:, ::-1], axes=axis[:, ::-1], lengths=length, diameters=diameter,
                     shape="cylinder", container_radius=100.0, container_height=100.0, source="synthetic")
    return render_ct(table, voxel_size=VS, shape=SHAPE, origin=(0.0, 0.0, 0.0), blur=blur, cnr=cnr,
                     air=0.1, dtype="float32", seed=seed).data.astype(np.float64)


def test_rods_image_holds_each_rods_volume():
    center, axis, length, diameter = _rods()
    img = rods_image(center, axis, length, diameter, shape=SHAPE, spacing=(VS,) * 3, capsule=False)
    truth = 4 * math.pi * 0.4 ** 2 * 4.0
    assert img.sum() * VS ** 3 == pytest.approx(truth, rel=0.005)
    # the same voxels as the synth renderer of the same table
    table = RodTable(centers=center[:, ::-1], axes=axis[:, ::-1], lengths=length, diameters=diameter,
                     shape="cylinder", container_radius=100.0, container_height=100.0, source="synthetic")
    ref = render_volume(table, voxel_size=VS, shape=SHAPE, origin=(0.0, 0.0, 0.0)).data
    assert np.abs(img - ref).max() < 0.02


def test_axis_of_a_blurred_long_cylinder_holds_the_analytic_share():
    a, sigma = 3.0, 1.5                                  # voxels
    center = np.array([[3.0, 2.4, 2.4]])
    axis = np.array([[1.0, 0.0, 0.0]])
    model = rods_model(center, axis, np.array([5.8]), np.array([2 * a * VS]), shape=SHAPE, spacing=(VS,) * 3,
                       capsule=False, sigma=sigma)
    k, j = 30, 24                                        # the axis passes between voxels 23 and 24
    core = np.zeros(SHAPE, dtype=bool)
    core[k - 5:k + 5, j - 1:j + 1, j - 1:j + 1] = True   # the four voxels 0.71 voxel from the axis
    d = core_deficits(model, [((slice(None),) * 3, core)])[0]
    rho = math.sqrt(0.5)
    # the 2-D Gaussian's share of a disk seen from rho off its centre; the voxels' partial volumes add a
    # box of one voxel (variance 1/12) to the PSF
    from xraypack.segment.material import cylinder_profile
    s_eff = math.sqrt(sigma ** 2 + 1 / 12)
    assert d == pytest.approx(float(cylinder_profile(rho, a, s_eff)), abs=0.005)
    assert d == pytest.approx(1 - math.exp(-a * a / (2 * s_eff * s_eff)), abs=0.03)


@pytest.mark.parametrize("blur", [0.8, 1.5])
def test_registration_and_psf_width_from_moved_rods(blur):
    """Rods moved 0.3 voxel off: moved back within 0.06 voxel, the PSF width within 4 %."""
    center, axis, length, diameter = _rods()
    raw = _volume(center, axis, length, diameter, blur=blur, cnr=20.0)
    labels = render_volume(RodTable(centers=center[:, ::-1], axes=axis[:, ::-1], lengths=length,
                                    diameters=diameter, shape="cylinder", container_radius=100.0,
                                    container_height=100.0, source="synthetic"),
                           voxel_size=VS, shape=SHAPE, origin=(0.0, 0.0, 0.0), labels=True)[1].astype(np.int32)
    # the labels' rods moved across their axes by 0.3 voxel
    rng = np.random.default_rng(3)
    moved_c = center.copy()
    for i in range(4):
        e = np.cross(axis[i], rng.normal(size=3))
        moved_c[i] += 0.3 * VS * e / np.linalg.norm(e)
    out = forward_fit(raw, labels, moved_c, axis, length, diameter, spacing=(VS,) * 3, mask=None,
                      capsule=False, start=1.0, width=4)
    assert out["sigma"] == pytest.approx(blur, rel=0.04)
    assert out["moved"] == 4
    lateral = moved_c - center
    before = np.linalg.norm(lateral - (lateral * axis).sum(1)[:, None] * axis, axis=1) / VS
    err = out["center"] - center
    after = np.linalg.norm(err - (err * axis).sum(1)[:, None] * axis, axis=1) / VS
    assert before.min() > 0.29
    assert after.max() < 0.06
    # the rods the image was drawn from draw it again (a caller may let it go and draw it when needed)
    again = rods_image(*out["drawn"], shape=SHAPE, spacing=(VS,) * 3, capsule=False)
    assert np.array_equal(again, out["image"])


@pytest.mark.parametrize("wrong", [0.97, 1.03])
def test_the_width_and_the_diameters_scale_are_fitted_together(wrong):
    """Labels' diameters 3 % off: the scale fitted brings them back within 1 %, the width within 3 % (at 1.5)."""
    center, axis, length, diameter = _rods()
    raw = _volume(center, axis, length, diameter, blur=1.5, cnr=20.0, seed=4)
    labels = render_volume(RodTable(centers=center[:, ::-1], axes=axis[:, ::-1], lengths=length,
                                    diameters=diameter, shape="cylinder", container_radius=100.0,
                                    container_height=100.0, source="synthetic"),
                           voxel_size=VS, shape=SHAPE, origin=(0.0, 0.0, 0.0), labels=True)[1].astype(np.int32)
    out = forward_fit(raw, labels, center, axis, length, wrong * diameter, spacing=(VS,) * 3, mask=None,
                      capsule=False, start=1.0, width=5)
    assert wrong * out["scale"] == pytest.approx(1.0, abs=0.01)
    assert out["sigma"] == pytest.approx(1.5, rel=0.03)


def test_a_clipped_scan_keeps_the_psf_width():
    """Air at 0.1 of the scale with noise of 0.18: a third of the air voxels clip at 0; the width stays."""
    center, axis, length, diameter = _rods()
    raw = _volume(center, axis, length, diameter, blur=1.5, cnr=5.0, seed=2)
    clipped = np.clip(raw, 0.0, None)
    assert np.count_nonzero(clipped == 0) > 0.1 * raw.size
    labels = ndimage.label(ndimage.gaussian_filter(clipped, 1.0) > 0.55)[0]
    # the labels' numbering is the components' order: map them to the rods by their centroids
    cent = np.array(ndimage.center_of_mass(labels > 0, labels, range(1, labels.max() + 1)))
    order = [int(np.argmin(np.linalg.norm((cent + 0.5) * VS - c, axis=1))) for c in center]
    lut = np.zeros(labels.max() + 1, dtype=np.int32)
    lut[np.array(order) + 1] = np.arange(1, 5)
    out = forward_fit(clipped, lut[labels], center, axis, length, diameter, spacing=(VS,) * 3, mask=None,
                      capsule=False, start=1.0, width=5)
    assert out["sigma"] == pytest.approx(1.5, rel=0.04)


@pytest.mark.parametrize("mu", [-2.0, 3.0, 20.0])
def test_a_clipped_voxel_is_given_the_mean_below_the_clip_of_its_own_expected_value(mu):
    """Against draws: the values of a normal that an integer scan rounds to its lowest grey value, 0."""
    from xraypack.segment.material import clipped_mean

    rng = np.random.default_rng(5)
    x = rng.normal(mu, 8.0, 2_000_000)
    below = x[np.rint(x) <= 0]
    assert float(clipped_mean(np.float64(mu), 0.0, 8.0)) == pytest.approx(below.mean(), abs=0.05)


def test_rods_of_one_size_are_pooled_to_it():
    """Diameters of one true size with errors se: the pooled ones err by far less than se."""
    rng = np.random.default_rng(3)
    se = np.full(200, 0.03)
    d = 1.0 + rng.normal(0.0, 0.03, se.size)
    pooled, info = pooled_diameters(d, se)
    assert np.sqrt(np.mean((pooled - 1.0) ** 2)) < 0.3 * 0.03
    assert info["tau"] < 0.01   # the spread left over the errors: about none
    assert info["error"] == pytest.approx(0.03)


@pytest.mark.parametrize("minority", [100, 20, 5])
def test_a_mixture_of_sizes_is_pooled_size_by_size(minority):
    """100 rods of 1.0 mm and 100, 20 or 5 of 1.3 mm, fitted to 0.01 mm: each size is pooled to its own (the
    robust spread of all of them reads about the errors alone with 20), and 5 rods, too few, keep their own."""
    rng = np.random.default_rng(4)
    true = np.repeat([1.0, 1.3], [100, minority])
    d = true + rng.normal(0.0, 0.01, true.size)
    pooled, info = pooled_diameters(d, np.full(true.size, 0.01))
    big = true > 1.1
    for size in (big, ~big):
        assert np.sqrt(np.mean((pooled[size] - true[size]) ** 2)) < (0.5 if size.sum() >= 10 else 1.01) * 0.01
    assert info["sizes"] == (2 if minority >= 10 else 1)
    assert info["median"] == pytest.approx(1.0, abs=0.005) and info["tau"] < 0.01
    if minority < 10:
        np.testing.assert_array_equal(pooled[big], d[big])


def test_too_few_or_unfitted_rods_are_not_pooled():
    d = np.array([1.0, 1.1, 0.9, 1.05, np.nan])
    pooled, info = pooled_diameters(d, np.full(5, 0.05))
    np.testing.assert_array_equal(pooled, d)
    assert math.isnan(info["tau"])
    d = np.linspace(0.9, 1.1, 30)
    se = np.full(30, 0.05)
    se[0] = np.nan   # not fitted: kept as it is
    pooled, _ = pooled_diameters(d, se)
    assert pooled[0] == d[0] and np.ptp(pooled[1:]) < np.ptp(d[1:])
