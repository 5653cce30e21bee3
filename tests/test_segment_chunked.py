"""Segmentation by z-slabs against the same driver on the whole volume in memory.

The reference is :func:`xraypack.segment.segment_volume` on the same volume
as one slab (which fits in memory here): the slab result must have the same rods, one
to one, with centres within 0.1 voxel, and the same label volume up to the
numbering. The synthetic scene is tall enough that every slab is smaller than
the volume and rods cross slab boundaries; its truth is the rendered table.
"""

import math
import pickle

import numpy as np
import pytest
from scipy import ndimage

from xraypack.compare import match_rods
from xraypack.errors import InputError
from xraypack.rodtable import RodTable
from xraypack.samples import SAMPLE_ALPHA4, SAMPLE_SPHERES
from xraypack.segment import segment_volume
from xraypack.segment.container import ContainerMask
from xraypack.segment.slabs import layout
from xraypack.segment.source import MemmapSlab, memmap_key
from xraypack.segment.container import Container
from xraypack.synth import render_volume
from xraypack.synth.placement import segment_distance
from xraypack.volume import Volume, read_volume, write_volume

VS = 0.125   # mm per voxel
D, L = 1.0, 4.0  # 8 and 32 voxels


def scene(n, *, side, height, seed=0, gap=0.03):
    """Randomly oriented rods in a box, none closer than ``gap * D`` (axis segments)."""
    rng = np.random.default_rng(seed)
    c, u = [], []
    for _ in range(4000):
        if len(c) == n:
            break
        ax = rng.normal(size=3)
        ax /= np.linalg.norm(ax)
        ext = np.abs(ax) * L / 2 + D
        lo, hi = -0.5 * side + ext[:2], 0.5 * side - ext[:2]
        if (lo >= hi).any():
            continue
        p = np.r_[rng.uniform(lo, hi), rng.uniform(ext[2], height - ext[2])]
        h = 0.5 * L * ax
        if all(segment_distance(p - h, p + h, q - 0.5 * L * v, q + 0.5 * L * v) > D * (1 + gap) for q, v in zip(c, u)):
            c.append(p)
            u.append(ax)
    c, u = np.array(c), np.array(u)
    return RodTable(centers=c, axes=u, lengths=np.full(len(c), L), diameters=np.full(len(c), D), shape="cylinder",
                    container_radius=0.75 * side, container_height=height, source="synthetic")  # box corners inside


def scan(table, side, height, *, cnr=5.0, seed=0):
    shape = (int(round(height / VS)), int(round(side / VS)), int(round(side / VS)))
    frac = render_volume(table, voxel_size=VS, shape=shape, origin=(0.0, -side / 2, -side / 2)).data
    img = 1000 + 2000 * ndimage.gaussian_filter(frac.astype(np.float32), 1.0)
    img += np.random.default_rng(seed).normal(0, 2000 / cnr, img.shape).astype(np.float32)
    return np.clip(img, 0, 65535).astype(np.uint16)


@pytest.fixture(scope="module")
def tall():
    table = scene(70, side=7.0, height=30.0, seed=1)
    return table, Volume(scan(table, 7.0, 30.0), (VS,) * 3)


def same_rods(ref, got, voxel):
    m = match_rods(ref.table, got.table)
    assert m.n_matched == ref.table.n == got.table.n
    assert np.max(m.center_error) / voxel < 0.1
    return m


def test_mask_of_any_block_is_the_container_interior(rng):
    shape, vs = (37, 41, 29), (0.3, 0.2, 0.25)
    cont = Container(center=(4.1, 3.3), radius=3.2, floor=1.45)
    # truth: voxel centres, one by one
    full = np.zeros(shape, bool)
    for k, j, i in np.ndindex(*shape):
        z, y, x = (k + 0.5) * vs[0], (j + 0.5) * vs[1], (i + 0.5) * vs[2]
        full[k, j, i] = z > 1.45 and math.hypot(y - 4.1, x - 3.3) < 3.2
    m = cont.interior(shape, vs)
    for key in [np.s_[:], np.s_[5:20], np.s_[::3, ::2, ::4], np.s_[7, 1:-1, 1:-1], np.s_[30:, 3, :]]:
        np.testing.assert_array_equal(m[key], full[key])
    np.testing.assert_array_equal(cont.disk(shape, vs), full[-1])
    floor_only = ContainerMask("floor", shape, vs, cont.floor)
    np.testing.assert_array_equal(floor_only[2:9], np.broadcast_to(full.any(axis=(1, 2))[2:9, None, None],
                                                                    (7,) + shape[1:]))


def test_layout_cores_tile_the_volume():
    lay = layout(100, 30, 12)
    assert [c[:2] for c in lay] == [(0, 30), (30, 60), (60, 90), (90, 100)]
    assert [c[2:] for c in lay] == [(0, 42), (18, 72), (48, 100), (78, 100)]


def test_memmap_views_are_reopened_not_copied(tmp_path, rng):
    data = rng.integers(0, 255, (20, 9, 11), dtype=np.uint8)
    write_volume(tmp_path / "v.tif", data, voxel_size=0.1)
    vol = read_volume(tmp_path / "v.tif", flip_z=True, crop=(slice(2, 17), slice(1, 8), slice(3, 10)))
    expect = data[::-1][2:17, 1:8, 3:10]
    np.testing.assert_array_equal(vol.data, expect)
    root, key = memmap_key(vol.data)
    slab = MemmapSlab(root, key, 4, 9)
    assert len(pickle.dumps(slab)) < 1000  # the file's name, not its data
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(slab)).read(), expect[4:9])
    assert memmap_key(np.array(vol.data)) is None


@pytest.mark.parametrize("path,shape", [(SAMPLE_ALPHA4, "cylinder"), (SAMPLE_SPHERES, "spherocylinder")],
                         ids=["alpha4", "spheres"])
def test_sample_volumes_match_in_memory(path, shape):
    vol = read_volume(path)
    ref = segment_volume(vol, shape=shape)
    got = segment_volume(vol, chunk_size=32, shape=shape)
    assert got.report["chunks"]["slabs"] >= 3
    same_rods(ref, got, vol.voxel_size[0])
    # the same global decisions (this guards against the two drifting apart)
    assert got.report["binarise"] == ref.report["binarise"]
    # (the same cores; moment sums in slab coordinates round differently, so a borderline
    # split piece of the length estimate may differ: the 85th percentile moves by ~1e-5)
    assert got.report["rod_length_used"] == pytest.approx(ref.report["rod_length_used"], rel=1e-3)
    assert got.report["core_ridge_radius"] == ref.report["core_ridge_radius"]
    assert got.labels is None


def test_one_slab_task_is_the_in_memory_run():
    # A chunk larger than the volume: one slab holding everything, run as a slab
    # task (read afresh, radius from the central probe) - the very same rods.
    vol = read_volume(SAMPLE_ALPHA4)
    ref = segment_volume(vol)
    got = segment_volume(vol, chunk_size=vol.shape[0] + 5)
    assert got.report["chunks"]["slabs"] == 1 and got.labels is None
    for key in ("centers", "axes", "lengths", "diameters"):
        np.testing.assert_array_equal(getattr(got.table, key), getattr(ref.table, key))
    assert got.report["repair"] == ref.report["repair"]


def test_tall_scene_matches_in_memory_and_truth(tall, tmp_path):
    truth, vol = tall
    ref = segment_volume(vol)
    got = segment_volume(vol, chunk_size=40, labels=tmp_path / "labels.npy")
    ch = got.report["chunks"]
    slabs = layout(vol.shape[0], ch["chunk_size"], ch["overlap"])
    assert len(slabs) >= 3 and all(e1 - e0 < vol.shape[0] for _, _, e0, e1 in slabs)
    assert ch["cut_rods"] == 0
    # rods that cross a boundary between slab cores are in the scene
    tops = truth.centers[:, 2] + 0.5 * L * np.abs(truth.axes[:, 2])
    bottoms = truth.centers[:, 2] - 0.5 * L * np.abs(truth.axes[:, 2])
    bounds = np.array([c0 for c0, *_ in slabs[1:]]) * VS
    crossing = ((bottoms[:, None] < bounds) & (tops[:, None] > bounds)).any(axis=1)
    assert crossing.sum() >= 10
    assert "denoised:" in got.report["binarise"]["decision"]  # the smoothed sample pass is used
    assert got.report["binarise"] == ref.report["binarise"]
    m = same_rods(ref, got, VS)
    t = match_rods(truth, got.table)
    assert t.n_matched == truth.n == got.table.n
    # the label volume, written slab by slab, is the in-memory one renumbered
    lab = np.asarray(got.labels)
    assert isinstance(got.labels, np.memmap) and lab.shape == vol.shape
    to_chunked = np.zeros(ref.labels.max() + 1, dtype=np.int64)
    to_chunked[ref.table.columns["label"][m.truth_index]] = got.table.columns["label"][m.found_index]
    fg = ref.labels > 0
    agree = np.mean(to_chunked[ref.labels[fg]] == lab[fg])
    assert agree > 0.999
    assert not (lab[~fg] > 0).any()


def test_labels_tiff_and_hints(tall, tmp_path):
    _, vol = tall
    ref = segment_volume(vol, rod_length=L, rod_diameter=D)
    got = segment_volume(vol, chunk_size=30, rod_length=L, rod_diameter=D, labels=tmp_path / "l.tif")
    same_rods(ref, got, VS)
    back = read_volume(tmp_path / "l.tif")
    assert back.data.dtype == np.uint16 and back.voxel_size == (VS,) * 3
    counts = np.bincount(np.asarray(back.data).reshape(-1), minlength=got.table.n + 1)[1:]
    np.testing.assert_array_equal(counts[got.table.columns["label"] - 1], got.table.columns["n_voxels"])
    assert not list(tmp_path.glob("*.staged.npy"))


def test_bad_options():
    data = np.zeros((40, 20, 20), np.uint8)
    data[10:30, 8:12, 8:12] = 200
    with pytest.raises(InputError, match="chunk_size"):
        segment_volume(data, voxel_size=0.1, chunk_size=0)
    with pytest.raises(InputError, match="labels"):
        segment_volume(data, voxel_size=0.1, labels="x.png")
    with pytest.raises(InputError, match="overlap"):
        segment_volume(data, voxel_size=0.1, rod_length=2.0, overlap=2, chunk_size=10)
    with pytest.raises(InputError, match="3-D"):
        segment_volume(data[0], voxel_size=0.1)
    bad = data.astype(np.float32)
    bad[35, 1, 1] = np.nan
    with pytest.raises(InputError, match="NaN"):
        segment_volume(bad, voxel_size=0.1, chunk_size=10)


@pytest.mark.slow
def test_dask_workers_give_the_same_rods_and_labels(tall, tmp_path):
    # A memory-mapped TIFF: each worker reopens it and writes its slabs' labels.
    _, vol = tall
    write_volume(tmp_path / "v.tif", vol.data, voxel_size=VS)
    mm = read_volume(tmp_path / "v.tif")
    a = segment_volume(mm, chunk_size=40, labels=tmp_path / "a.npy")
    b = segment_volume(mm, chunk_size=40, workers=2, labels=tmp_path / "b.npy")
    same_rods(a, b, VS)
    np.testing.assert_array_equal(a.labels, b.labels)


def test_cli_chunk_size(tmp_path):
    import subprocess
    import sys

    from conftest import ROOT
    from xraypack.rodtable import read_rod_table

    out, lab = tmp_path / "rods.csv", tmp_path / "labels.tif"
    cmd = [sys.executable, "-m", "xraypack", "segment", str(SAMPLE_ALPHA4), "-o", str(out), "--chunk-size", "32",
           "--labels", str(lab)]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    got = read_rod_table(out)
    ref = segment_volume(read_volume(SAMPLE_ALPHA4)).table
    m = match_rods(ref, got)
    assert m.n_matched == ref.n == got.n and np.max(m.center_error) < 0.1 * 0.4
    assert got.meta["chunk_size"] == "32"
    assert read_volume(lab).data.max() == got.n
    bad = subprocess.run(cmd[:-1] + [str(tmp_path / "labels.png")], cwd=ROOT, capture_output=True, text=True)
    assert bad.returncode == 2 and "labels" in bad.stderr and not (tmp_path / "labels.png").exists()
