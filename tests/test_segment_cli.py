"""``xraypack segment`` and ``roundtrip`` on the command line: bad input, real scans."""

import subprocess
import sys

import numpy as np
import pytest
import tifffile
from scipy import ndimage

from pathlib import Path

from conftest import NERVE_TUBES, PCL_FIBRES, ROOT

from xraypack.rodtable import RodTable, read_rod_table
from xraypack.volume import write_volume


def cli(*args):
    return subprocess.run([sys.executable, "-m", "xraypack", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


def _rod_volume(path):
    from xraypack.synth import render_volume

    t = RodTable(centers=[[0, 0, 1.0], [0, 0, 2.5]], axes=[[1, 0, 0.1], [0, 1, 0]], lengths=[4.0, 4.0],
                 diameters=[1.0, 1.0], shape="cylinder", container_radius=3, container_height=4, source="synthetic")
    frac = render_volume(t, voxel_size=0.1, shape=(40, 60, 60)).data
    write_volume(path, (1000 + 2000 * ndimage.gaussian_filter(frac, 1.0)).astype(np.uint16), voxel_size=0.1)
    return t


def test_segment_and_roundtrip_commands(tmp_path):
    t = _rod_volume(tmp_path / "v.tif")
    t.write(tmp_path / "truth.csv")
    r = cli("segment", tmp_path / "v.tif", "-o", tmp_path / "rods.csv", "--verbose")
    assert r.returncode == 0, r.stderr
    assert "binarise" in r.stderr and "flood" in r.stderr  # time per stage
    found = read_rod_table(tmp_path / "rods.csv")
    assert found.source == "scan" and found.n == 2
    r = cli("roundtrip", tmp_path / "truth.csv", tmp_path / "rods.csv")
    assert r.returncode == 0 and "recall                 1.0000" in r.stdout


@pytest.mark.parametrize("case", ["missing", "no_pages", "flat", "nan", "two_d", "rgb", "voxel0", "topcut",
                                  "big_rod"])
def test_bad_input_exit_2_and_no_table(tmp_path, case):
    v = tmp_path / "v.tif"
    extra = []
    if case == "missing":
        v = tmp_path / "none.tif"
    elif case == "no_pages":
        v.write_bytes(b"II*\x00\x00\x00\x00\x00")
    elif case == "flat":
        write_volume(v, np.full((10, 10, 10), 7, np.uint16), voxel_size=0.1)
    elif case == "nan":
        a = np.ones((10, 10, 10), np.float32)
        a[3, 3, 3] = np.nan
        write_volume(v, a, voxel_size=0.1)
    elif case == "two_d":
        tifffile.imwrite(v, np.zeros((10, 10), np.uint8))
        extra = ["--voxel-size", "0.1"]
    elif case == "rgb":
        tifffile.imwrite(v, np.zeros((4, 10, 10, 3), np.uint8), photometric="rgb")
        extra = ["--voxel-size", "0.1"]
    elif case == "voxel0":
        _rod_volume(v)
        extra = ["--voxel-size", "0"]
    elif case == "topcut":
        _rod_volume(v)
        extra = ["--top-cut", "50"]
    elif case == "big_rod":
        _rod_volume(v)
        extra = ["--rod-diameter", "20"]
    out = tmp_path / "rods.csv"
    r = cli("segment", v, "-o", out, *extra)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0]
    assert not out.exists() and not list(tmp_path.glob(".rods.csv*"))


def _structure_tensor_direction(vol):
    """Dominant fibre direction (x, y, z): least-varying direction of the grey values."""
    g = np.gradient(ndimage.gaussian_filter(vol.astype(np.float64), 1.0))
    T = np.array([[np.mean(a * b) for b in g] for a in g])
    w, v = np.linalg.eigh(T)
    return v[::-1, 0]  # (z, y, x) -> (x, y, z)


def test_real_fibre_scan_orientation(tmp_path):
    out = tmp_path / "fibres.csv"
    r = cli("segment", PCL_FIBRES, "-o", out, "--voxel-size", "0.01")
    assert r.returncode == 0, r.stderr
    t = read_rod_table(out)
    assert t.n > 20
    # The dominant orientation the command reports ...
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("dominant rod axis"))
    found = np.array([float(v) for v in line.split("=")[1].split(")")[0].strip(" (").split(",")])
    # ... against the one seen in the grey values, independently (structure tensor).
    truth = _structure_tensor_direction(tifffile.imread(PCL_FIBRES))
    angle = np.degrees(np.arccos(min(abs(float(found @ truth)), 1.0)))
    assert angle < 15, (found, truth, angle)


def test_crop_option_reads_part_of_the_volume(tmp_path):
    from xraypack.segment import rod_tops

    truth = _rod_volume(tmp_path / "v.tif")  # rods at z = 1.0 and 2.5 mm, 0.1 mm voxels
    r = cli("segment", tmp_path / "v.tif", "-o", tmp_path / "rods.csv", "--crop", "0:18,:,:")
    assert r.returncode == 0, r.stderr
    t = read_rod_table(tmp_path / "rods.csv")
    assert t.n == 1 and abs(t.centers[0, 2] - 1.0) < 0.05
    # air lies above the lower rod in the 1.8 mm of the crop: phi refers to the rod's top
    assert t.container_height == pytest.approx(rod_tops(truth)[0], abs=0.05)
    assert t.meta["container_height_from"] == "top of the rod material"


def test_real_tube_scan_is_dark_tubes_in_a_bright_matrix(tmp_path):
    # hollow tubes in a bright matrix: the objects are the dark phase
    out = tmp_path / "tubes.csv"
    r = cli("segment", NERVE_TUBES, "-o", out, "--voxel-size", "0.01", "--phase", "auto")
    assert r.returncode == 0, r.stderr
    assert "rods written" in r.stdout
    assert read_rod_table(out).meta["phase"] == "dark"
