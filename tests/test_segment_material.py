"""The material stage: rod volumes, lengths and the blur width from the calibrated grey values.

Each test checks against an independent truth: the closed form of a blurred
disk, the moments of a normal distribution, the variance of a uniform rod,
and the true tables of the bundled samples (rendered with partial volumes,
blur, noise, cupping and uint8 clipping).
"""

import math

import numpy as np
import pytest
from scipy import ndimage

from xraypack.analyse.analysis import analyse
from xraypack.compare import match_rods
from xraypack.errors import InputError
from xraypack.rodtable import read_rod_table
from xraypack.samples import DATA
from xraypack.segment import segment_volume
from xraypack.segment.material import (cylinder_profile, diameter_from_volume, fit_blur, growth_width,
                                       material_length, unclip)
from xraypack.segment.table import apply_nominal
from xraypack.volume import read_volume


def test_cylinder_profile_on_the_axis_is_the_closed_form():
    # a 2-D normal about the disk's centre: P(|X| < a) = 1 - exp(-a^2 / (2 sigma^2))
    for a, sigma in [(4.0, 1.5), (2.0, 2.0), (8.0, 0.5)]:
        assert cylinder_profile(0.0, a, sigma) == pytest.approx(1 - math.exp(-a * a / (2 * sigma * sigma)), rel=1e-9)
    # far outside it sees nothing; at the edge of a wide disk, half
    assert cylinder_profile(20.0, 4.0, 1.0) < 1e-12
    assert cylinder_profile(100.0, 100.0, 0.5) == pytest.approx(0.5, abs=0.01)


def test_unclip_restores_the_mean_of_clipped_air():
    rng = np.random.default_rng(1)
    true = rng.normal(12.0, 10.0, 400_000)
    clipped = np.clip(np.rint(true), 0, 255).astype(np.uint8)
    assert clipped.mean() > true.mean() + 0.4  # the clipping biases the mean up (by 0.56 here)
    restored = unclip(clipped, clipped)
    assert restored.mean() == pytest.approx(true.mean(), abs=0.1)
    # a float scan is left as it is
    f = true.astype(np.float32)
    assert np.array_equal(unclip(f, f), f.astype(np.float64))


def test_material_length_takes_the_psf_variance_off():
    L, sigma, vs = 12.8, 1.5, 0.4
    axis = np.array([[0.0, 0.6, 0.8]])
    var = L * L / 12 + (sigma * vs) ** 2  # a uniform rod convolved with the PSF along its axis
    got = material_length(np.array([var]), axis, np.array([3.2]), blur=sigma, spacing=(vs, vs, vs), shape="cylinder")
    assert got[0] == pytest.approx(L, rel=1e-9)
    assert np.isnan(material_length(np.array([var]), axis, np.array([3.2]), blur=math.nan,
                                    spacing=(vs, vs, vs), shape="cylinder")[0])


def test_diameter_from_volume_inverts_the_rod_volumes():
    a, L = 1.6, 12.8
    cyl = math.pi * a * a * L
    sph = math.pi * a * a * (L - 2 * a) + 4 / 3 * math.pi * a ** 3
    assert diameter_from_volume(cyl, L, "cylinder") == pytest.approx(2 * a, rel=1e-9)
    assert diameter_from_volume(sph, L, "spherocylinder") == pytest.approx(2 * a, rel=1e-9)


def test_a_spherocylinder_read_shorter_than_its_material_is_a_sphere():
    """More material than the sphere of diameter L holds: the sphere that holds it (not capped at L)."""
    D = 3.2
    sphere = math.pi * D ** 3 / 6
    for L in (D, 0.95 * D, 0.5 * D):
        assert diameter_from_volume(sphere, L, "spherocylinder") == pytest.approx(D, rel=1e-9)
    # less material than the sphere of diameter L: the spherocylinder of that length
    assert diameter_from_volume(0.9 * sphere, D, "spherocylinder") < D


def test_growth_width_holds_three_sigma():
    assert growth_width(0.5) == 2
    assert growth_width(0.8) == 3
    assert growth_width(1.2) == 4
    assert growth_width(10.0) == 5
    assert growth_width(math.nan) == 3


def _blurred_rods(sigma, a=4.0, seed=0):
    """Parallel z rods of radius `a` voxels on a square lattice, blurred, with noise (air 20, rod 220)."""
    n = 96
    yy, xx = np.mgrid[:n, :n] + 0.5
    img = np.zeros((n, n))
    for cy in range(12, n, 24):
        for cx in range(12, n, 24):
            # supersampled disk: partial voxels
            sub = np.zeros((n, n))
            for dy in np.linspace(-0.375, 0.375, 4):
                for dx in np.linspace(-0.375, 0.375, 4):
                    sub += ((yy + dy - cy) ** 2 + (xx + dx - cx) ** 2 < a * a)
            img += sub / 16
    vol = np.repeat(img[None], 48, axis=0)
    vol = ndimage.gaussian_filter(vol, sigma, mode="nearest")
    vol = 20 + 200 * vol + np.random.default_rng(seed).normal(0, 10, vol.shape)
    return vol


@pytest.mark.parametrize("sigma", [0.6, 1.0, 1.5])
def test_fit_blur_finds_the_psf_of_blurred_rods(sigma):
    vol = _blurred_rods(sigma)
    got = fit_blur(vol, vol > 120, air=20.0, rod=220.0)
    eff = math.hypot(sigma, math.sqrt(1 / 12))  # the voxels' own integration adds 1/12
    # rods along the grid's axes are the hard case of the distance-based profile: within 20 %
    assert got["sigma"] == pytest.approx(eff, rel=0.2)


@pytest.mark.parametrize("blur", [0.8, 1.5])
def test_fit_blur_deficit_is_the_rods_share_on_their_axes(blur):
    """The fitted share of the contrast on the rods' axes against the true one of a rendered packing."""
    from xraypack.synth.ct import FULL_SCALE, render_ct
    from xraypack.synth.grid import default_grid

    truth = read_rod_table(DATA / "alpha4.csv")
    vs = 0.4
    vol, lab = render_ct(truth, voxel_size=vs, blur=blur, cnr=20, air=0.1, dtype="uint8", seed=2, labels=True)
    air, rod = 0.1 * FULL_SCALE["uint8"], FULL_SCALE["uint8"]
    got = fit_blur(vol.data, vol.data > 0.5 * (air + rod), air=air, rod=rod)
    # the truth: voxels within 1.5 voxels of a rod's axis, away from its ends
    origin = np.asarray(default_grid(truth, vs).origin)
    k, j, i = np.nonzero(lab)
    idx = lab[k, j, i].astype(int) - 1
    p = np.column_stack([i, j, k]) * vs + vs / 2 + origin[::-1]  # x, y, z in the table's frame
    d = p - truth.centers[idx]
    t = np.einsum("ni,ni->n", d, truth.axes[idx])
    rho = np.linalg.norm(d - t[:, None] * truth.axes[idx], axis=1) / vs
    on_axis = (rho < 1.5) & (np.abs(t) < 0.5 * truth.lengths[idx] - 3 * vs)
    share = (vol.data[k, j, i][on_axis].astype(float).mean() - air) / (rod - air)
    assert got["deficit"] == pytest.approx(share, abs=0.03)


@pytest.fixture(scope="module")
def alpha8():
    v = read_volume(DATA / "alpha8_narrow.tif")
    truth = read_rod_table(DATA / "alpha8_narrow.csv")
    res = segment_volume(v.data, voxel_size=v.voxel_size, shape=truth.shape, grey_check=True)
    return v, truth, res


def test_material_sizes_of_the_realistic_sample(alpha8):
    # 8 voxels per diameter, blur, CNR 5, rings, cupping 0.15, drift, air above 0, uint8
    v, truth, res = alpha8
    found = res.table
    m = match_rods(truth, found)
    assert m.recall == 1.0 and m.n_found == truth.n
    # the label's own diameter is biased by the blur and the threshold; the material's is not
    geo = np.median(found.columns["diameter_geometric"]) / np.median(truth.diameters) - 1
    eff = np.median(found.diameters) / np.median(truth.diameters) - 1
    assert abs(eff) < 0.005 < abs(geo)
    assert abs(np.median(found.lengths) / np.median(truth.lengths) - 1) < 0.01
    assert found.meta["diameter_from"].startswith("material volume")
    assert 0.6 < found.meta["blur_sigma_vox"] < 1.1  # rendered at 0.8 voxel (plus the voxels' own 0.29)


def test_phi_inf_of_the_realistic_sample_within_the_paper_error_bar(alpha8):
    v, truth, res = alpha8
    assert analyse(res.table, n_boot=0).phi_inf == pytest.approx(analyse(truth, n_boot=0).phi_inf, abs=0.002)


def test_grey_check_agrees_on_the_sample(alpha8):
    v, truth, res = alpha8
    g = res.report["grey_check"]
    assert g["agree"], g
    assert g["phi_grey"] == pytest.approx(g["phi_table"], abs=0.006)
    assert res.table.meta["phi_grey_agrees"] is True


def test_grey_check_catches_rods_of_the_wrong_size(alpha8):
    from xraypack.segment import greycheck
    from xraypack.segment.container import Container

    v, truth, res = alpha8
    c = res.report["container"]
    cont = Container(center=(c["center_y"], c["center_x"]), radius=c["radius"], floor=c["floor"])
    fat = apply_nominal(res.table, diameter=1.1 * float(np.median(truth.diameters)), length=None)
    out = greycheck.grey_check(v.data, v.voxel_size, cont, res.table.container_height, fat)
    assert not out["agree"] and "differ" in out["why"]


def test_nominal_sizes_replace_the_measured_ones(alpha8):
    v, truth, res = alpha8
    D, L = float(np.median(truth.diameters)), float(np.median(truth.lengths))
    nom = apply_nominal(res.table, diameter=D, length=L)
    assert np.all(nom.diameters == D)
    whole = nom.columns["edge"] == 0
    assert np.all(nom.lengths[whole] == L)
    assert np.array_equal(nom.lengths[~whole], res.table.lengths[~whole])
    assert np.array_equal(nom.columns["diameter_measured"], res.table.diameters)
    assert nom.meta["sizes"].startswith("nominal diameter and length")
    assert analyse(nom, n_boot=0).phi_inf == pytest.approx(analyse(truth, n_boot=0).phi_inf, abs=0.002)


def test_nominal_without_sizes_is_refused():
    v = read_volume(DATA / "alpha4.tif")
    with pytest.raises(InputError, match="nominal: needs rod_diameter"):
        segment_volume(v.data, voxel_size=v.voxel_size, nominal=True)


def test_cylinder_profile_matches_a_rendered_disk():
    # an independent check of the closed form: a supersampled disk blurred numerically
    a, sigma, n = 6.0, 1.5, 81
    yy, xx = (np.mgrid[:n * 4, :n * 4] + 0.5) / 4 - n / 2
    disk = (yy ** 2 + xx ** 2 < a * a).astype(float)
    img = ndimage.gaussian_filter(disk, sigma * 4).reshape(n, 4, n, 4).mean(axis=(1, 3))
    r = np.hypot(*(np.mgrid[:n, :n] + 0.5 - n / 2))
    for rho in (0.0, 4.0, 6.0, 8.0):
        k = np.argmin(np.abs(r - rho))
        # the voxel average adds 1/12 of a voxel^2 of variance
        want = cylinder_profile(r.flat[k], a, math.hypot(sigma, math.sqrt(1 / 12)))
        assert img.flat[k] == pytest.approx(want, abs=0.02)


@pytest.mark.parametrize("split, given_rod", [(True, 1.0), (True, 0.75), (False, 1.0)])
def test_a_rod_lying_on_the_floor_keeps_the_blur_it_carries_into_it(split, given_rod):
    """A rod of D 8 voxels on a floor, blur 0.8: its volume pi a^2 L within 0.6 % when the material is split by
    the rod's and the floor's grey values (-0.5 %; -0.3 % for the same rod 1.5 voxels above the floor), also when
    the rod level given is a histogram's peak below the rod material (0.75 for 1: the rod's contrast is solved
    for); the floor taking part as a label, the rod loses the blur it carries below the floor (-1.9 %)."""
    from scipy import special

    from xraypack.rodtable import RodTable
    from xraypack.segment.forward import rods_model
    from xraypack.segment.material import material_volumes
    from xraypack.synth.ct import render_ct
    from xraypack.synth.rasterise import render_volume

    vs, blur, D, L = 0.1, 0.8, 0.8, 4.0
    shape, origin = (24, 40, 56), (-1.0, -2.0, -2.8)          # the floor top (z = 0) on a voxel face
    table = RodTable(centers=[[0.0, 0.0, 0.4]], axes=[[1.0, 0.0, 0.0]], lengths=[L], diameters=[D],
                     shape="cylinder", container_radius=50.0, container_height=2.0, source="synthetic")
    raw = render_ct(table, voxel_size=vs, shape=shape, origin=origin, wall=1.0, blur=blur, air=0.1,
                    dtype="float32").data.astype(np.float64)
    labels = render_volume(table, voxel_size=vs, shape=shape, origin=origin, labels=True)[1].astype(np.int32)
    z = (np.arange(shape[0]) + 0.5) * vs + origin[0]
    mask = np.broadcast_to((z > 0)[:, None, None], shape)
    # image order, volume corner at 0
    center = np.array([[0.4 - origin[0], 0.0 - origin[1], 0.0 - origin[2]]])
    axis = np.array([[0.0, 0.0, 1.0]])
    model = rods_model(center, axis, np.array([L]), np.array([D]), shape=shape, spacing=(vs,) * 3,
                       capsule=False, sigma=blur)
    s_eff = math.hypot(blur, 1 / math.sqrt(12)) * vs             # the floor's partial volumes add a voxel's box
    floor = np.broadcast_to((0.5 * special.erfc(z / (math.sqrt(2) * s_eff)))[:, None, None], shape)
    floor = np.ascontiguousarray(floor, dtype=np.float32)       # wall level = rod level: one rod contrast
    # the container's grey values above the air: wall level = rod level, contrast 0.9
    vol, _ = material_volumes(raw, labels, 1, binary=(raw > 0.55) & mask, mask=mask, width=3, air=0.1,
                              rod=given_rod, spacing=(vs,) * 3, center=center, axis=axis, model=model,
                              container=0.9 * floor if split else None, mid_half=np.array([1.2]))
    truth = math.pi * (D / 2) ** 2 * L
    if split:
        assert vol[0] == pytest.approx(truth, rel=0.006)
    else:
        assert vol[0] < 0.99 * truth


def test_pairwise_sum_in_blocks_is_numpys_sum(monkeypatch):
    import xraypack.segment.material as material

    monkeypatch.setattr(material, "SUM_BLOCK", 1000)
    a = np.random.default_rng(3).random(123_457) * 1e3
    assert material._pairwise_sum(lambda lo, hi: a[lo:hi], a.size) == float(np.sum(a))


def test_contrast_field_recovers_cupping_from_noisy_rods_and_leaves_out_hollow_ones():
    """Rods' own contrasts scattered by 4 % about a cupped field (1 + 0.1 r^2 / R^2, off centre, drifting 3 % in z),
    and 5 % of them read 30 % low (hollow, or joined): the field is the true one to 0.5 % rms (the noise of six
    terms fitted to 400 rods is 0.4 %), 1.5 % at worst."""
    from xraypack.segment.material import contrast_field

    rng = np.random.default_rng(7)
    n, extent = 400, np.array([40.0, 30.0, 30.0])
    center = rng.random((n, 3)) * extent
    r2 = (center[:, 1] - 14.0) ** 2 + (center[:, 2] - 16.5) ** 2
    true = 120.0 * (1 + 0.1 * r2 / 15.0**2) * (1 + 0.03 * (center[:, 0] / 40.0 - 0.5))
    weight = rng.integers(150, 400, n).astype(float)
    own = true * (1 + rng.normal(0.0, 0.04 * np.sqrt(250.0 / weight)))
    bad = rng.random(n) < 0.05
    own[bad] *= 0.7
    own[:10] = np.nan                                  # rods with too few axis voxels take the field too
    field = contrast_field(own, weight, center, extent=extent, fallback=np.full(n, 100.0))
    err = field / true - 1
    assert np.sqrt(np.mean(err**2)) < 0.005 and np.max(np.abs(err)) < 0.015
    assert np.std(own[~bad & np.isfinite(own)] / true[~bad & np.isfinite(own)] - 1) > 0.03   # the scatter was there


def test_contrast_field_of_few_rods_is_one_level_or_their_own():
    from xraypack.segment.material import contrast_field

    center = np.array([[1.0, 2.0, 3.0], [5.0, 2.0, 1.0], [3.0, 3.0, 3.0], [2.0, 1.0, 4.0], [4.0, 4.0, 4.0],
                       [1.0, 1.0, 1.0]])
    own = np.array([100.0, 102.0, 98.0, 101.0, 99.0, np.nan])
    weight = np.array([200.0, 200.0, 200.0, 200.0, 200.0, 0.0])
    field = contrast_field(own, weight, center, extent=(6.0, 6.0, 6.0), fallback=np.full(6, 50.0))
    assert field == pytest.approx(np.full(6, 100.0))   # six rods: one level, the mean, for the one without too
    three = contrast_field(own[:3], weight[:3], center[:3], extent=(6.0, 6.0, 6.0), fallback=np.full(3, 50.0))
    assert three == pytest.approx(own[:3])               # too few for a level: each keeps its own


def test_the_slab_rod_level_is_read_above_the_far_air_not_the_given_one():
    """A block whose deep voxels read 0.8 of the contrast (deficit 0.8) sets the slab's rod level; a cube of 27
    voxels, too few axis voxels to read its own, takes it: its volume is 27 voxels exactly when the level is read
    above the far air (0.1), 2.5 % more when above the given air (a histogram's peak, 0.2)."""
    from xraypack.segment.material import material_volumes

    vs, air, contrast = 0.1, 0.1, 1.0
    raw = np.full((40, 40, 70), air)
    labels = np.zeros(raw.shape, dtype=np.int32)
    raw[10:30, 10:30, 10:30], labels[10:30, 10:30, 10:30] = air + 0.8 * contrast, 1
    raw[18:21, 18:21, 50:53], labels[18:21, 18:21, 50:53] = air + contrast, 2
    vol = material_volumes(raw, labels, 2, binary=labels > 0, mask=None, width=2, air=air + 0.1 * contrast,
                           rod=air + contrast, spacing=(vs,) * 3, deficit=0.8)
    assert vol[1] == pytest.approx(27 * vs**3, rel=1e-9)
