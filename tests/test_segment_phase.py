"""The objects' phase: dark objects inverted once before every stage, and the automatic choice."""

import numpy as np
import pytest

from xraypack.compare import match_rods
from xraypack.errors import InputError
from xraypack.rodtable import RodTable
from xraypack.segment import segment_volume
from xraypack.segment.phase import InvertedVolume, choose_phase, invert_grey
from xraypack.volume import Volume

VS, D, L = 0.125, 1.0, 5.0   # 8 voxels per diameter


@pytest.fixture(scope="module")
def scan():
    """A CT-like scan (acrylic wall, PSF, noise, uint8) of two crossing layers of rods, and its truth."""
    from xraypack.synth.ct import render_ct

    c = [[x, y, z] for z, ys in ((0.6, (-1.5, 0.0, 1.5)), (1.7, (-1.0, 1.0))) for x, y in
         ((0.0, y) if z < 1 else (y, 0.0) for y in ys)]
    u = [[1, 0, 0]] * 3 + [[0, 1, 0]] * 2
    t = RodTable(centers=c, axes=u, lengths=np.full(5, L), diameters=np.full(5, D), shape="cylinder",
                 container_radius=3.2, container_height=2.4, source="synthetic")
    vol = render_ct(t, voxel_size=VS, wall=0.5, floor=0.0, blur=0.8, cnr=6.0, air=0.1, dtype="uint8", seed=3)
    return t, vol


def _check(truth, res):
    s = match_rods(truth, res.table).summary(VS)
    assert s["recall"] == 1.0 and s["precision"] == 1.0, s
    assert s["center_median_vox"] < 0.5 and s["axis_median_deg"] < 2.0, s
    return s


def test_invert_grey_is_exact_and_order_reversing():
    for dt in (np.uint8, np.uint16, np.int16, np.int32, np.float32):
        info = np.iinfo(dt) if np.dtype(dt).kind in "ui" else None
        a = (np.array(sorted({int(info.min), 0, 7, int(info.max)})) if info else np.array([-2.5, 0.0, 7.0, 1e30])).astype(dt)
        b = invert_grey(a)
        assert b.dtype == a.dtype and np.array_equal(invert_grey(b), a)
        assert (np.diff(b.astype(np.float64)) < 0).all()   # strictly reversed: no overflow, no clash
    view = InvertedVolume(np.arange(24, dtype=np.uint8).reshape(2, 3, 4))
    assert view.shape == (2, 3, 4) and np.array_equal(view[1, 2], 255 - np.arange(20, 24))
    with pytest.raises(InputError, match="phase"):
        segment_volume(np.zeros((4, 4, 4), np.uint8), voxel_size=1.0, phase="grey")


def test_dark_rods_in_a_bright_matrix_give_the_rods_of_the_bright_scan(scan):
    truth, vol = scan
    bright = segment_volume(vol, phase="bright")
    s_bright = _check(truth, bright)
    v = vol.data
    inverted = Volume((v.max() - v).astype(v.dtype), vol.voxel_size)   # the same rods, dark in a bright matrix
    dark = segment_volume(inverted, phase="dark")
    s_dark = _check(truth, dark)
    assert dark.report["phase"] == "dark" and dark.report["phase_from"] == "option"
    assert dark.table.meta["phase"] == "dark"
    assert s_dark["center_median_vox"] == pytest.approx(s_bright["center_median_vox"], abs=0.15)
    # segmenting the inverted scan as bright finds the matrix, not the rods
    wrong = segment_volume(inverted, phase="bright")
    assert match_rods(truth, wrong.table).summary(VS)["recall"] < 0.5


def test_auto_chooses_the_phase_of_one_thickness(scan):
    truth, vol = scan
    v = vol.data
    assert choose_phase(v)[0] == "bright"
    phase, why = choose_phase(v.max() - v)
    assert phase == "dark" and "dark phase is of one thickness" in why
    res = segment_volume(Volume(v.max() - v, vol.voxel_size), phase="auto")
    assert res.report["phase"] == "dark" and res.report["phase_from"].startswith("auto: ")
    _check(truth, res)


def test_auto_on_a_constant_box_says_it_assumed_bright():
    phase, why = choose_phase(np.full((20, 20, 20), 9, np.uint8))
    assert phase == "bright" and "assumed" in why


def test_dark_by_slabs_and_on_the_command_line(scan, tmp_path):
    import subprocess
    import sys

    from xraypack.rodtable import read_rod_table
    from xraypack.volume import write_volume

    truth, vol = scan
    v = vol.data
    inverted = (v.max() - v).astype(v.dtype)
    path = tmp_path / "dark.npy"
    np.save(path, inverted)
    mm = np.load(path, mmap_mode="r")   # read slab by slab through the inverted view
    res = segment_volume(Volume(mm, vol.voxel_size), phase="dark", chunk_size=16, rod_diameter=D, rod_length=L)
    assert res.report["chunks"]["slabs"] >= 2
    _check(truth, res)
    write_volume(tmp_path / "dark.tif", inverted, voxel_size=VS)
    r = subprocess.run([sys.executable, "-m", "xraypack", "segment", tmp_path / "dark.tif", "-o", tmp_path / "r.csv",
                        "--phase", "auto", "-q"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "phase: dark objects (auto: the dark phase is of one thickness" in r.stdout
    _check(truth, type("R", (), {"table": read_rod_table(tmp_path / "r.csv")}))
    assert read_rod_table(tmp_path / "r.csv").meta["phase"] == "dark"
