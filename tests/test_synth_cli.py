"""``xraypack synth`` on the command line."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from xraypack.rodtable import RodTable
from xraypack.synth import render_volume
from xraypack.volume import read_volume

from conftest import ROOT


def run(*args):
    return subprocess.run([sys.executable, "-m", "xraypack", "synth", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture
def rods_csv(tmp_path):
    t = RodTable(centers=[[0.5, -0.4, 2.0], [-1.0, 1.0, 3.0]], axes=[[1, 0.2, 0.1], [0.1, 0.3, 1.0]],
                 lengths=[3.0, 3.0], diameters=[0.8, 0.8], shape="cylinder", container_radius=2.5,
                 container_height=5.0, source="synthetic")
    return t, t.write(tmp_path / "rods.csv")


def test_cli_writes_volume_and_labels(rods_csv, tmp_path):
    t, csv = rods_csv
    out, lab = tmp_path / "v.tif", tmp_path / "lab.tif"
    res = run(csv, "-o", out, "--voxel-size", "0.15,0.1,0.1", "--labels", lab, "--compress")
    assert res.returncode == 0, res.stderr
    vol = read_volume(out)
    assert vol.voxel_size == pytest.approx((0.15, 0.1, 0.1))
    assert vol.data.dtype == np.uint16
    frac = render_volume(t, voxel_size=(0.15, 0.1, 0.1))
    assert np.max(np.abs(np.asarray(vol.data) / 30000.0 - frac.data)) < 1e-4
    labels = np.asarray(read_volume(lab).data)
    assert set(np.unique(labels)) == {0, 1, 2}
    assert "v.tif" in res.stdout


def test_cli_no_wall_unless_asked(rods_csv, tmp_path):
    _, csv = rods_csv
    plain, walled = tmp_path / "a.tif", tmp_path / "b.tif"
    assert run(csv, "-o", plain, "--voxel-size", "0.1", "--dtype", "float32").returncode == 0
    assert run(csv, "-o", walled, "--voxel-size", "0.1", "--dtype", "float32", "--wall", "0.5",
               "--noise", "0.05", "--blur", "1", "--seed", "3").returncode == 0
    a = np.asarray(read_volume(plain).data)
    b = np.asarray(read_volume(walled).data)
    assert a[:, 0, :].max() == 0 and a[:, :, 0].max() == 0  # nothing at the sides
    assert b.shape[0] > a.shape[0] and b.shape[1] > a.shape[1]  # room for wall and floor
    assert b.sum() > a.sum() * 2


@pytest.mark.parametrize("args, word", [
    (["--voxel-size", "0"], "voxel"),
    (["--voxel-size", "0.1", "--shape", "10,10,10"], "outside the volume"),
    (["--voxel-size", "0.1", "--blur", "-2"], "blur"),
])
def test_cli_bad_input_exit_2_nothing_written(rods_csv, tmp_path, args, word):
    _, csv = rods_csv
    out = tmp_path / "v.tif"
    res = run(csv, "-o", out, *args, "--labels", tmp_path / "l.tif")
    assert res.returncode == 2
    errors = [line for line in res.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1 and word in errors[0]
    assert not out.exists() and not (tmp_path / "l.tif").exists()
    assert list(tmp_path.iterdir()) == [csv]


def test_cli_table_with_no_rods(tmp_path):
    csv = tmp_path / "empty.csv"
    csv.write_text("# xraypack rod table v1\n# shape: cylinder\n# units: mm\n# container_radius: 2\n"
                   "# container_height: 3\n# source: synthetic\nid,x,y,z,ux,uy,uz,length,diameter\n")
    res = run(csv, "-o", tmp_path / "v.tif", "--voxel-size", "0.1")
    assert res.returncode == 2 and "no rods" in res.stderr
    assert not (tmp_path / "v.tif").exists()


@pytest.mark.parametrize("opts", [["--voxel-size", "0.0001"], ["--voxel-size", "0.1", "--shape", "100000,100000,100000"]],
                         ids=["tiny voxels", "huge shape"])
def test_a_grid_larger_than_memory_is_refused_before_allocating(rods_csv, tmp_path, opts):
    out = tmp_path / "v.tif"
    r = run(rods_csv[1], "-o", out, *opts)
    err = [line for line in r.stderr.splitlines() if "error" in line]
    assert r.returncode == 2 and len(err) == 1 and "of memory, more than the" in err[0], r.stderr
    assert "Traceback" not in r.stderr and not out.exists()
