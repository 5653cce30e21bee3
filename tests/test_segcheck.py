"""The segmentation check figure: drawn rod axes sit on the rods of the scan."""

from __future__ import annotations

import numpy as np
import pytest

from xraypack.errors import InputError
from xraypack.figures import segcheck
from xraypack.rodtable import RodTable

VOXEL = (0.25, 0.2, 0.3)  # (dz, dy, dx), anisotropic on purpose
ORIGIN = (0.0, -6.0, -6.0)  # (z0, y0, x0)
SHAPE = (48, 60, 40)  # z 0..12, y -6..6, x -6..6 mm


def _scene(centers, axes, lengths, diameters):
    table = RodTable(centers=centers, axes=axes, lengths=lengths, diameters=diameters, shape="cylinder",
                     container_radius=5.5, container_height=12.0, source="synthetic")
    # Paint every voxel whose centre is inside a rod, by the documented voxel -> mm mapping.
    k, j, i = np.indices(SHAPE)
    pos = np.stack([ORIGIN[2] + (i + 0.5) * VOXEL[2], ORIGIN[1] + (j + 0.5) * VOXEL[1],
                    ORIGIN[0] + (k + 0.5) * VOXEL[0]], axis=-1)
    vol = np.zeros(SHAPE, dtype=np.float32)
    labels = np.zeros(SHAPE, dtype=np.int32)
    for r in range(table.n):
        d = pos - table.centers[r]
        s = d @ table.axes[r]
        radial = np.linalg.norm(d - s[..., None] * table.axes[r], axis=-1)
        inside = (np.abs(s) <= table.lengths[r] / 2) & (radial <= table.diameters[r] / 2)
        vol[inside] = 200.0
        labels[inside] = r + 1
    return table, vol, labels


@pytest.fixture(scope="module")
def scene():
    return _scene([[1.0, -0.5, 6.0], [-2.5, 2.5, 3.0]], [[1, 0.5, 0.8], [0, 1, 0.05]], [8.0, 5.0], [2.0, 1.6])


def test_slice_segments_exact():
    t = RodTable(centers=[[1, 2, 5.0], [0, 0, 5.0], [3, 0, 5.0], [0, -3, 5.3]],
                 axes=[[1, 0, 0], [0, 0, 1], [0.6, 0, 0.8], [0, 1, 0]],
                 lengths=[4.0, 6.0, 10.0, 4.0], diameters=[1, 1, 1.0, 0.5], shape="cylinder",
                 container_radius=9, container_height=10, source="synthetic")
    segs, rows = segcheck.slice_segments(t, "xy", 5.0)
    assert list(rows) == [0, 1, 2]  # rod 3 lies 0.3 above the plane, radius 0.25: not cut
    np.testing.assert_allclose(segs[0], [[-1, 2], [3, 2]])  # horizontal rod: all of it, at y = 2
    np.testing.assert_allclose(segs[1], [[0, 0], [0, 0]])  # vertical rod: a point
    # tilted rod: |delta| = |0.8 s| <= 0.5 * 0.6 -> |s| <= 0.375 -> x = 3 + 0.6 s
    np.testing.assert_allclose(segs[2], [[3 - 0.225, 0], [3 + 0.225, 0]])
    # near the top end of the tilted rod (s = 5 at z = 9): z = 8.9 cuts it for s in
    # [4.5, 5.25] by the slab, and |s - delta 0.8| <= 5 with delta = 0.8 s - 3.9 gives s <= 5.222
    segs, rows = segcheck.slice_segments(t, "xy", 8.9)
    assert list(rows) == [2]
    np.testing.assert_allclose(segs[0, :, 0], 3 + 0.6 * np.array([4.5, 5.0]), atol=1e-12)
    segs, rows = segcheck.slice_segments(t, "yz", 1.0)  # x = 1: rods 0 (x -1..3) and 2 (x 0..6)
    assert list(rows) == [0, 2]
    np.testing.assert_allclose(segs[0], [[2, 5], [2, 5]], atol=1e-12)


def test_drawn_axes_lie_on_the_rods_in_every_slice(scene):
    table, vol, labels = scene
    spacing, origin = segcheck._check_inputs(vol, labels, VOXEL, ORIGIN)
    fig = segcheck._build_figure(vol, labels, table, spacing, origin, z_mm=[3.0, 6.0, 7.5], y_mm=None,
                                 x_mm=None, title=None)
    axes = fig.axes
    assert [a.get_title().split(" at ")[0] for a in axes] == ["xy", "xy", "xy", "xz", "yz"]
    checked = 0
    for ax in axes:
        img = ax.images[0].get_array()
        x0, x1, y0, y1 = ax.images[0].get_extent()
        rows, cols = img.shape
        for seg in ax.collections[0].get_segments():
            for f in np.linspace(0.3, 0.7, 5):
                h, v = seg[0] + f * (seg[1] - seg[0])
                c = int((h - x0) / (x1 - x0) * cols)
                r = int((v - y0) / (y1 - y0) * rows)
                assert img[r, c] == 200.0, (ax.get_title(), h, v)
                checked += 1
        # the label boundaries overlay marks only pixels of labelled voxels
        edge = np.asarray(ax.images[1].get_array())[..., 3] > 0
        assert edge.any() and np.all(np.asarray(img)[edge] == 200.0)
    assert checked >= 5 * 6


def test_figure_file(scene, tmp_path):
    from PIL import Image

    table, vol, labels = scene
    out = segcheck.segmentation_check_figure(vol, labels, table, voxel_size=VOXEL, origin_mm=ORIGIN,
                                             path=tmp_path / "segcheck.png", dpi=60)
    with Image.open(out) as im:
        assert im.size == (int(12.0 * 60), int(8.4 * 60))
        arr = np.asarray(im.convert("RGB")).astype(int)
    red = (arr[..., 0] > 200) & (arr[..., 1] < 90) & (arr[..., 2] < 90)
    yellow = (arr[..., 0] > 200) & (arr[..., 1] > 170) & (arr[..., 2] < 90)
    assert red.sum() > 50 and yellow.sum() > 50 and arr.std() > 20


def test_bad_inputs(scene, tmp_path):
    table, vol, labels = scene
    with pytest.raises(InputError, match="labels"):
        segcheck.segmentation_check_figure(vol, labels[:-1], table, voxel_size=VOXEL, path=tmp_path / "a.png")
    with pytest.raises(InputError, match="volume_data"):
        segcheck.segmentation_check_figure(vol[0], None, table, voxel_size=VOXEL, path=tmp_path / "a.png")
    with pytest.raises(InputError, match="z_mm"):
        segcheck.segmentation_check_figure(vol, labels, table, voxel_size=VOXEL, origin_mm=ORIGIN,
                                           z_mm=[50.0], path=tmp_path / "a.png")
    with pytest.raises(InputError, match="origin_mm"):
        segcheck.segmentation_check_figure(vol, labels, table, voxel_size=VOXEL, origin_mm=(0, 0),
                                           path=tmp_path / "a.png")
    assert list(tmp_path.iterdir()) == []
