"""Loading CT volumes: metadata, slice folders, memory maps, cropping, bad input."""

import numpy as np
import pytest
import tifffile

from xraypack.errors import InputError
from xraypack.volume import read_volume, write_volume


def test_anisotropic_voxel_size_round_trips(tmp_path, rng):
    data = rng.integers(0, 60000, (6, 7, 8)).astype(np.uint16)
    p = write_volume(tmp_path / "v.tif", data, voxel_size=(0.3, 0.2, 0.1))
    v = read_volume(p)
    assert v.voxel_size == pytest.approx((0.3, 0.2, 0.1))
    assert v.voxel_size_source == "metadata"
    assert np.array_equal(v.data, data)
    assert read_volume(p, voxel_size=0.5).voxel_size == (0.5, 0.5, 0.5)  # the option wins


def test_uncompressed_tiff_is_memory_mapped_and_cropped_lazily(tmp_path, rng):
    data = rng.integers(0, 255, (10, 20, 30)).astype(np.uint8)
    p = write_volume(tmp_path / "v.tif", data, voxel_size=0.1)
    v = read_volume(p)
    assert isinstance(v.data, np.memmap)
    c = read_volume(p, crop=(slice(2, 5), slice(0, 10), slice(5, 25)))
    assert np.array_equal(np.asarray(c.data), data[2:5, 0:10, 5:25])


def test_compressed_tiff_crop_reads_only_those_pages(tmp_path, rng):
    data = rng.integers(0, 255, (10, 12, 14)).astype(np.uint8)
    p = write_volume(tmp_path / "v.tif", data, voxel_size=0.1, compress=True)
    c = read_volume(p, crop=(slice(7, 10), slice(None), slice(3, 9)))
    assert np.array_equal(c.data, data[7:10, :, 3:9])


def test_slice_folder_natural_order_and_flip(tmp_path):
    d = tmp_path / "slices"
    d.mkdir()
    for k in range(12):
        tifffile.imwrite(d / f"img{k}.tif", np.full((4, 5), k, np.uint16))
    v = read_volume(d, voxel_size=0.2)
    assert list(v.data[:, 0, 0]) == list(range(12))  # img2 before img10
    assert list(read_volume(d, voxel_size=0.2, flip_z=True).data[:, 0, 0]) == list(range(11, -1, -1))
    c = read_volume(d, voxel_size=0.2, crop=(slice(3, 6), slice(None), slice(None)))
    assert list(c.data[:, 0, 0]) == [3, 4, 5]


@pytest.mark.parametrize("case", ["missing", "no_pages", "two_d", "rgb", "nan", "zero_voxel", "empty_folder",
                                  "bad_crop"])
def test_bad_input_is_one_line_error(tmp_path, case):
    p = tmp_path / "v.tif"
    kw = {"voxel_size": 0.1}
    if case == "missing":
        p = tmp_path / "nope.tif"
    elif case == "no_pages":
        p.write_bytes(b"II*\x00\x00\x00\x00\x00")  # a TIFF header with no image directory
    elif case == "two_d":
        tifffile.imwrite(p, np.zeros((5, 5), np.uint8))
    elif case == "rgb":
        tifffile.imwrite(p, np.zeros((3, 5, 5, 3), np.uint8), photometric="rgb")
    elif case == "nan":
        a = np.ones((3, 4, 4), np.float32)
        a[1, 1, 1] = np.nan
        tifffile.imwrite(p, a, photometric="minisblack")
    elif case == "zero_voxel":
        tifffile.imwrite(p, np.zeros((3, 4, 4), np.uint8), photometric="minisblack")
        kw = {"voxel_size": 0}
    elif case == "empty_folder":
        p = tmp_path / "empty"
        p.mkdir()
    elif case == "bad_crop":
        tifffile.imwrite(p, np.zeros((3, 4, 4), np.uint8), photometric="minisblack")
        kw["crop"] = (slice(5, 9), slice(None), slice(None))
    with pytest.raises(InputError) as err:
        read_volume(p, **kw)
    msg = str(err.value)
    assert "\n" not in msg
    assert ("voxel" in msg) if case == "zero_voxel" else (p.name in msg)
