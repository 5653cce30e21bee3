"""The grey-value phi against the truth: the true tables of rendered volumes, and analytic cases."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from conftest import ROOT, SAMPLE_VOLUMES
from xraypack.analyse import analyse
from xraypack.analyse.greyclip import censored_fit, declip
from xraypack.analyse.greyphi import (ContainerFrame, disk_weights, frame_from_table, grey_for_analysis, grey_phi,
                                      read_scan_for_table)
from xraypack.errors import InputError
from xraypack.rodtable import read_rod_table
from xraypack.samples import DATA
from xraypack.synth import default_grid, deposit, render_ct


def run(*args):
    return subprocess.run([sys.executable, "-m", "xraypack", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def alpha4():
    """The bundled alpha = 4 sample (uint8, clipped air, blur 0.7, CNR 8) and its true table's analysis."""
    table = read_rod_table(SAMPLE_VOLUMES / "alpha4.csv")
    a = analyse(table, n_boot=0)
    a.grey = grey_for_analysis(a, *read_scan_for_table(table, SAMPLE_VOLUMES / "alpha4.tif"))
    return a


def test_sample_grey_phi_inf_within_0_003_of_the_true_table(alpha4):
    g = alpha4.grey
    assert abs(g.phi_inf - alpha4.phi_inf) < 0.003
    assert abs(g.phi - alpha4.phi) < 0.003
    assert 0 < g.phi_inf_err < 0.005


def test_sample_grey_profiles_follow_the_true_bins(alpha4):
    for name in ("phi_z", "phi_r"):
        grey, true = alpha4.grey.profiles[name].value, alpha4.profiles[name].value
        assert grey.shape == true.shape
        # bins of L/10 (3.2 voxels): the blur and the noise leave a few thousandths per bin
        assert np.median(np.abs(grey - true)) < 0.01


@pytest.fixture(scope="module")
def cupped_scene():
    """A deposited packing rendered with strong cupping, drift and blur (float32: nothing clipped)."""
    t = deposit(alpha=3, diameter=2.0, radius=6.0, height=9.0, seed=3, settle=20)
    kw = dict(wall=2.5, blur=1.5, cnr=4.0, air=0.1, cupping=0.15, drift=0.1, dtype="float32")
    vol = render_ct(t, voxel_size=0.125, seed=2, **kw)
    grid = default_grid(t, 0.125, wall=2.5)
    frame = ContainerFrame(vol.voxel_size, grid.origin, t.container_radius, t.container_height)
    return t, np.asarray(vol.data), frame


def test_cupping_drift_and_blur_cancel_in_the_interior_phi(cupped_scene):
    t, data, frame = cupped_scene
    phi, err, levels = grey_phi(data, container=frame)
    # the truth: the table's rods over the container (16 voxels per diameter, blur 1.5 voxels)
    assert abs(phi - t.packing_fraction()) < 0.003
    assert 0 < err < 0.003
    # the levels measured locally: the rod level rises by the rendered cupping, 0.15 (r / R_out)^2
    s = levels.summary()
    assert s["rod_level_axis"] == pytest.approx(0.1 + 0.9, abs=0.02)
    assert s["rod_level_wall"] == pytest.approx(0.1 + 0.9 * (1 + 0.15 * (6.0 / 8.5) ** 2), abs=0.03)


def test_the_segmentation_call_with_a_dict_container_is_the_frame(cupped_scene):
    t, data, frame = cupped_scene
    z0, y0, x0 = frame.origin
    box = {"center_yx": (-y0, -x0), "floor": -z0, "radius": frame.radius, "height": frame.height}
    a = grey_phi(data, voxel_size=frame.voxel_size, container=box)
    b = grey_phi(data, container=frame)
    assert a[0] == pytest.approx(b[0], abs=1e-12)


def test_disk_weights_cover_the_disk_area():
    frame = ContainerFrame((1.0, 0.3, 0.3), (0.0, -6.0, -6.0), 5.0, 3.0)
    for rho in (0.7, 2.345, 5.0):
        w = disk_weights(frame, (1, 40, 40), rho)
        # 8 x 8 sub-samples in the voxels the circle crosses: a few 1e-3 of a small disk
        assert w.sum() * 0.09 == pytest.approx(math.pi * rho**2, rel=5e-3)


def test_censored_fit_recovers_a_clipped_normal():
    rng = np.random.default_rng(1)
    x = 12.0 + 20.0 * rng.standard_normal(200_000)
    stored = np.clip(np.rint(x), 0, 255)
    assert np.mean(stored) > 14.0  # clipping biases the plain mean
    coef, s = censored_fit(stored, np.ones((len(x), 1)), (0.0, 255.0))
    assert coef[0] == pytest.approx(12.0, abs=0.15)
    assert s == pytest.approx(20.0, rel=0.01)


def test_declip_restores_the_mean_of_clipped_air_and_of_a_blurred_edge():
    from scipy.special import ndtr

    rng = np.random.default_rng(2)
    for mu in (15.0, 40.0):
        g = np.clip(np.rint(mu + 22.5 * rng.standard_normal((30, 50, 50))), 0, 255).astype(np.uint8)
        assert abs(declip(g, (0.0, 255.0)).mean() - mu) < 0.15
    # air 15 and material 150 across a plane blurred by 1 voxel, noise 27 (CNR 5): a third of the air is clipped
    x = np.arange(64) - 31.5
    level = np.broadcast_to(15.0 + 135.0 * ndtr(x / 1.0), (40, 64, 64))
    noisy = np.rint(level + 27.0 * rng.standard_normal(level.shape))
    g = np.clip(noisy, 0, 255).astype(np.uint8)
    assert g.mean() - noisy.mean() > 2.0  # the stored mean is biased by the clipping
    # against the same noise unclipped (its own mean is 0.07 from the level's)
    assert abs(declip(g, (0.0, 255.0)).mean() - noisy.mean()) < 0.05


def test_a_table_without_a_frame_or_with_another_shape_is_refused(tmp_path):
    table = read_rod_table(SAMPLE_VOLUMES / "alpha4.csv")
    bare = replace(table, meta={k: v for k, v in table.meta.items() if k != "volume_origin"})
    with pytest.raises(InputError, match="no 'volume_origin'"):
        frame_from_table(bare)
    with pytest.raises(InputError, match="differs from the rod table's volume_shape"):
        read_scan_for_table(table, SAMPLE_VOLUMES / "spheres.tif")
    other = table.with_meta(voxel_size=0.5)
    with pytest.raises(InputError, match="voxel size .* differs from the rod table's voxel_size"):
        read_scan_for_table(other, SAMPLE_VOLUMES / "alpha4.tif")


def test_profiles_volume_mismatch_is_one_line_exit_2_nothing_written(tmp_path):
    out = tmp_path / "p"
    p = run("profiles", SAMPLE_VOLUMES / "alpha4.csv", "--volume", SAMPLE_VOLUMES / "spheres.tif", "-o", out)
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and "volume_shape" in p.stderr
    assert not out.exists()


def test_profiles_volume_columns_and_the_disagreement_line(tmp_path):
    table = read_rod_table(SAMPLE_VOLUMES / "alpha4.csv")
    out = tmp_path / "true"
    p = run("profiles", SAMPLE_VOLUMES / "alpha4.csv", "--volume", SAMPLE_VOLUMES / "alpha4.tif", "-o", out,
            "--no-plots", "--bootstrap", "0")
    assert p.returncode == 0, p.stderr
    assert "differ by" not in p.stderr
    head = (out / "phi_z.csv").read_text().splitlines()[0].split(",")
    assert head[:6] == ["z", "phi", "z_over_L", "z_lo", "z_hi", "phi_err"] and head[6:] == ["phi_grey", "phi_grey_err"]
    s = json.loads((out / "summary.json").read_text())
    assert abs(s["grey_phi_inf"] - s["phi_inf"]) < 0.003
    # rods found 5 % too thin (as a blurred segmentation finds them): 10 % less material in the table
    thin = replace(table, diameters=0.95 * table.diameters)
    thin_csv = thin.write(tmp_path / "thin.csv")
    p = run("profiles", thin_csv, "--volume", SAMPLE_VOLUMES / "alpha4.tif", "-o", tmp_path / "thin",
            "--no-plots", "--bootstrap", "0")
    assert p.returncode == 0, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if "differ by" in ln]
    assert len(lines) == 1 and "grey-value phi_inf" in lines[0]


def test_rods_too_thin_for_the_blur_are_said_to_bias_the_grey_phi():
    """The axis of a blurred cylinder holds 1 - exp(-a^2 / 2 s^2) of its contrast (s^2 = sigma^2 + 1/12): at 8
    voxels per diameter a blur of 0.8 voxel leaves pure rod (1 - 1e-5), 1.5 does not (0.968)."""
    from xraypack.analyse.greyphi import PURE_AXIS_SHARE, thin_rods, thin_rods_of_table

    assert thin_rods(diameter_vox=8.0, sigma_vox=0.8) is None
    line = thin_rods(diameter_vox=8.0, sigma_vox=1.5)
    assert line is not None and "96.76 %" in line
    # the bound: a / s = sqrt(-2 ln(1 - PURE_AXIS_SHARE))
    s = 4.0 / math.sqrt(-2.0 * math.log(1.0 - PURE_AXIS_SHARE))
    sigma = math.sqrt(s * s - 1.0 / 12.0)
    assert thin_rods(diameter_vox=8.0, sigma_vox=0.99 * sigma) is None
    assert thin_rods(diameter_vox=8.0, sigma_vox=1.01 * sigma) is not None
    assert thin_rods(diameter_vox=8.0, sigma_vox=math.nan) is None
    # from a found table's metadata: the rods' median diameter over the voxel, the rods' PSF width
    t = read_rod_table(DATA / "alpha8_narrow.csv")
    vs = float(np.median(t.diameters)) / 8.0
    assert thin_rods_of_table(t.with_meta(voxel_size=vs, blur_sigma_rods_vox=1.5)) is not None
    assert thin_rods_of_table(t.with_meta(voxel_size=vs, blur_sigma_rods_vox=0.8)) is None
    assert thin_rods_of_table(t) is None                 # no voxel size: nothing to say


@pytest.fixture(scope="module")
def thin_scene():
    """Rods 8 voxels across through a blur of 2 voxels (their axes hold 86 % of the contrast), float32, CNR 8."""
    t = deposit(alpha=3, diameter=2.0, radius=9.0, height=12.0, seed=3, settle=20)
    vol = render_ct(t, voxel_size=0.25, seed=2, wall=2.5, blur=2.0, cnr=8.0, air=0.1, cupping=0.1, dtype="float32")
    grid = default_grid(t, 0.25, wall=2.5)
    frame = ContainerFrame(vol.voxel_size, grid.origin, t.container_radius, t.container_height)
    return t, np.asarray(vol.data), frame


def test_rods_too_thin_for_the_blur_are_read_through_their_image(thin_scene):
    from xraypack.analyse.greyphi import rods_share

    t, data, frame = thin_scene
    truth = t.packing_fraction()
    # read as they are, the rod voxels are not pure rod: the rod level is low and phi high
    plain, _, _ = grey_phi(data, container=frame)
    assert plain - truth > 0.02
    # through the rods' image at their PSF width (the metadata a found table carries)
    found = t.with_meta(voxel_size=0.25, blur_sigma_rods_vox=2.0)
    phi, err, levels = grey_phi(data, container=frame, table=found)
    assert abs(phi - truth) < 0.003 and 0 < err < 0.003
    assert any("rods' image" in n for n in levels.notes)
    # at the rods' centres the share is a long cylinder's axis through the Gaussian and the voxel's box
    # (s^2 = sigma^2 + 1/12): 1 - exp(-a^2 / 2 s^2) = 0.859 for a = 4 voxels, plus what touching neighbours add
    share = rods_share(found, frame, data.shape)
    z0, y0, x0 = frame.origin
    k = np.floor((t.centers[:, ::-1] - np.array([z0, y0, x0])) / 0.25).astype(int)
    at_centres = share[k[:, 0], k[:, 1], k[:, 2]]
    lone = 1.0 - math.exp(-16.0 / (2.0 * (4.0 + 1.0 / 12.0)))
    assert np.median(at_centres) == pytest.approx(lone, abs=0.02) and at_centres.min() > lone - 0.03
    # rods the blur leaves pure, and a table without the PSF width, are read as they are
    assert rods_share(t.with_meta(voxel_size=0.25, blur_sigma_rods_vox=0.8), frame, data.shape) is None
    assert rods_share(t, frame, data.shape) is None
