"""Projection CT (``xraypack.synth.projection``): levels, size, beam hardening, photon noise, the CLI."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from xraypack.rodtable import RodTable
from xraypack.synth.projection import mu_linear, render_projection_ct
from xraypack.volume import read_volume

from conftest import ROOT


def slab(diameter: float, radius: float, height: float = 1.0) -> RodTable:
    """One upright rod on the axis, as tall as its container: a disk of acrylic in every slice."""
    return RodTable(centers=[[0.0, 0.0, height / 2]], axes=[[0, 0, 1.0]], lengths=[height], diameters=[diameter],
                    shape="cylinder", container_radius=radius, container_height=height, source="synthetic")


def radius_map(vol) -> np.ndarray:
    """Distance (mm) of every voxel centre of a slice from the container axis (the grid's x-y centre)."""
    _, ny, nx = vol.shape
    _, dy, dx = vol.voxel_size
    y = (np.arange(ny) + 0.5 - ny / 2) * dy
    x = (np.arange(nx) + 0.5 - nx / 2) * dx
    return np.hypot(x[None, :], y[:, None])


def test_monochromatic_disk_and_glass_wall_reconstruct_to_their_attenuation_and_size():
    # a 4 mm acrylic disk in a 1 mm glass wall, 40 keV, no noise; 0.2 mm voxels (59 across)
    vol = render_projection_ct(slab(4.0, 4.5), voxel_size=0.2, spectrum=40.0, wall=1.0, floor=0.0,
                               wall_material="glass", dtype="float32")
    # grey 1 is acrylic's attenuation at 40 keV (NIST: mu/rho 0.2350 cm^2/g, 1.19 g/cm^3)
    assert mu_linear("acrylic", 40.0) == pytest.approx(0.2350 * 1.19 / 10, rel=1e-9)
    r = radius_map(vol)
    mid = np.asarray(vol.data)[2]
    assert mid[r < 1.2].mean() == pytest.approx(1.0, abs=0.03)
    # borosilicate glass: mu/rho 0.4341 cm^2/g, 2.23 g/cm^3
    glass = 0.4341 * 2.23 / (0.2350 * 1.19)
    assert mid[(r > 4.7) & (r < 5.3)].mean() == pytest.approx(glass, rel=0.03)
    # the disk's radius from its area above half the level, against 2 mm
    area = np.count_nonzero(mid[r < 3.5] > 0.5) * 0.2 * 0.2
    assert abs(np.sqrt(area / np.pi) - 2.0) < 0.5 * 0.2


def test_the_tube_spectrum_cups_a_uniform_cylinder_and_one_energy_does_not():
    # an 18 mm acrylic cylinder, 0.4 mm voxels: the hardened beam makes the middle darker than the rim
    table = slab(18.0, 9.0, height=2.0)
    cup = {}
    for spectrum in ("tube", 40.0):
        vol = render_projection_ct(table, voxel_size=0.4, spectrum=spectrum, dtype="float32")
        r = radius_map(vol)
        mid = np.asarray(vol.data)[2]
        cup[spectrum] = mid[(r > 4.8) & (r < 6.8)].mean() / mid[r < 2.4].mean() - 1
    assert cup["tube"] > 0.003
    assert abs(cup[40.0]) < 0.001


def test_photon_noise_falls_as_one_over_the_root_of_the_dose():
    table = slab(4.0, 4.5)
    sd = []
    for photons, seed in ((1e3, 1), (4e3, 2)):
        vol = render_projection_ct(table, voxel_size=0.2, photons=photons, seed=seed, dtype="float32")
        inside = np.asarray(vol.data)[1:4][:, radius_map(vol) < 1.2]  # slices 0-4 hold the disk
        sd.append(inside.std())
    assert sd[0] / sd[1] == pytest.approx(2.0, rel=0.2)


def run(*args):
    return subprocess.run([sys.executable, "-m", "xraypack", "synth", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture
def rods_csv(tmp_path):
    t = RodTable(centers=[[0.5, -0.4, 2.0], [-1.0, 1.0, 3.0]], axes=[[1, 0.2, 0.1], [0.1, 0.3, 1.0]],
                 lengths=[3.0, 3.0], diameters=[0.8, 0.8], shape="cylinder", container_radius=2.5,
                 container_height=5.0, source="synthetic")
    return t.write(tmp_path / "rods.csv")


def test_cli_projection_writes_the_volume_with_its_voxel_size(rods_csv, tmp_path):
    out = tmp_path / "v.tif"
    res = run(rods_csv, "-o", out, "--voxel-size", "0.15", "--ct", "projection", "--photons", "1e4",
              "--gain-sigma", "0.01", "--angles", "60", "--seed", "1", "--air", "0.1", "--dtype", "float32")
    assert res.returncode == 0, res.stderr
    vol = read_volume(out)
    assert vol.voxel_size == pytest.approx((0.15, 0.15, 0.15))
    data = np.asarray(vol.data)
    # the image renderer's grid: the container (R 2.5 mm) and two voxels each side
    assert data.dtype == np.float32 and data.shape == (36, 38, 38)
    assert data[:, :6, :6].mean() == pytest.approx(0.1, abs=0.02)  # air at its level


@pytest.mark.parametrize("args, word", [
    (["--photons", "30"], "--photons: only with --ct projection"),
    (["--ct", "projection", "--photons", "0"], "--photons: must be a positive"),
    (["--ct", "projection", "--photons", "-5"], "--photons: must be a positive"),
    (["--ct", "projection", "--angles", "1"], "--angles"),
    (["--ct", "projection", "--cupping", "0.1"], "--cupping: not with --ct projection"),
    (["--ct", "projection", "--spectrum", "200"], "spectrum"),
    (["--ct", "projection", "--voxel-size", "0.1,0.1,0.2"], "equal x and y"),
])
def test_cli_bad_projection_input_exit_2_nothing_written(rods_csv, tmp_path, args, word):
    out = tmp_path / "v.tif"
    vs = [] if "--voxel-size" in args else ["--voxel-size", "0.15"]
    res = run(rods_csv, "-o", out, *vs, *args)
    assert res.returncode == 2
    errors = [line for line in res.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1 and word in errors[0], res.stderr
    assert not out.exists()
