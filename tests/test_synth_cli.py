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


def test_max_memory_refuses_what_the_volume_needs(rods_csv, tmp_path, capsys):
    from xraypack import cli

    import re

    out = tmp_path / "v.tif"
    # 0.1 mm voxels over the fixture's container (R 2.5 + 2 voxels, H 5 + 2 voxels): 52 x 54 x 54 voxels
    assert cli.main(["synth", str(rods_csv[1]), "-o", str(out), "--voxel-size", "0.1", "--max-memory", "100k"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(err) == 1 and "grid of 52x54x54 voxels" in err[0] and "--max-memory of 100.0 kiB" in err[0], err
    need = float(re.search(r"needs about ([0-9.]+) kiB", err[0])[1]) * 1024
    assert 52 * 54 * 54 * 2 <= need <= 4 * 52 * 54 * 54 * 2  # the uint16 volume, and slabs of a few planes
    assert not out.exists()
    assert cli.main(["synth", str(rods_csv[1]), "-o", str(out), "--voxel-size", "0.1", "--max-memory", "lots"]) == 2
    assert "--max-memory: 'lots' is not a size" in capsys.readouterr().err
    assert cli.main(["synth", str(rods_csv[1]), "-o", str(out), "--voxel-size", "0.1", "--max-memory", "64M"]) == 0
    assert out.is_file()


def test_memory_sizes_parse_in_powers_of_1024():
    from xraypack.errors import InputError
    from xraypack.memory import parse_memory

    assert [parse_memory(t) for t in ("1000", "10k", "1.5M", "8G", "2GiB", "1tb")] == [
        1000, 10 * 1024, 3 * 2**19, 8 * 2**30, 2 * 2**30, 2**40]
    for bad in ("0", "-1G", "G", "1 parsec"):
        with pytest.raises(InputError):
            parse_memory(bad)


def test_a_full_disk_leaves_neither_the_volume_nor_the_labels(rods_csv, tmp_path, capsys):
    from fulldisk import full_disk, left_in
    from xraypack import cli

    with full_disk(tmp_path) as disk:
        status = cli.main(["synth", str(rods_csv[1]), "-o", str(disk / "v.tif"), "--labels", str(disk / "l.tif"),
                           "--voxel-size", "0.1", "--compress"])
        err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
        assert status == 2 and len(err) == 1 and "cannot write it" in err[0] and "disk" in err[0] + "space", err
        assert left_in(disk) == []


def test_the_labels_are_not_renamed_before_the_volume_is_written(rods_csv, tmp_path, monkeypatch):
    """The volume's write fails after the labels were written in full: neither file appears."""
    import xraypack.volume as volume
    from xraypack import cli

    real, calls = volume._imwrite, []

    def imwrite(tmp, data, vs, compress):
        calls.append(tmp)
        if len(calls) == 2:
            raise KeyboardInterrupt  # as if killed while the second file was written
        real(tmp, data, vs, compress)

    monkeypatch.setattr(volume, "_imwrite", imwrite)
    assert cli.main(["synth", str(rods_csv[1]), "-o", str(tmp_path / "v.tif"), "--labels", str(tmp_path / "l.tif"),
                     "--voxel-size", "0.1"]) == 130
    assert len(calls) == 2 and sorted(p.name for p in tmp_path.iterdir()) == ["rods.csv"]


def test_a_part_file_left_by_a_killed_synth_is_removed_by_the_next(rods_csv, tmp_path):
    from xraypack.outputs import _HOST

    p = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = tmp_path / f".v.tif.{_HOST}-{int(p.stdout)}-k1ll3d00.part"
    stale.write_bytes(bytes(1000))
    assert run(rods_csv[1], "-o", tmp_path / "v.tif", "--voxel-size", "0.2").returncode == 0
    assert sorted(q.name for q in tmp_path.iterdir()) == ["rods.csv", "v.tif"]
