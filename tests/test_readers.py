"""Every volume format against the TIFF of the same data, and bad input for each reader.

Each format is written from the same small array; :func:`read_volume` must
give it back bitwise with the TIFF's voxel size, memory-mapped or lazy where
the format allows, and flipped and cropped alike. Two formats (a lazy zarr
store segmented slab by slab, a memory-mapped MetaImage) give the same rods as
the TIFF. Bad input (truncated files, headers claiming more than the file
holds, colour pages, missing datasets, unknown dtypes) is one line naming the
file, before anything is allocated; on the command line it is exit status 2
and nothing written.
"""

import bz2
import gzip
import struct
import subprocess
import sys
import zlib

import numpy as np
import pytest
import tifffile
from scipy import ndimage

from conftest import ROOT
from xraypack.cli import main
from xraypack.errors import InputError
from xraypack.readers.common import LazyStack
from xraypack.rodtable import RodTable
from xraypack.volume import read_volume, write_volume

VS = (0.3, 0.2, 0.1)  # mm (dz, dy, dx)
MET = {"uint8": "MET_UCHAR", "int8": "MET_CHAR", "uint16": "MET_USHORT", "int16": "MET_SHORT", "uint32": "MET_UINT",
       "int32": "MET_INT", "float32": "MET_FLOAT", "float64": "MET_DOUBLE", "int64": "MET_LONG_LONG"}
NRRD = {"uint8": "uint8", "int8": "int8", "uint16": "uint16", "int16": "int16", "uint32": "uint32", "int32": "int32",
        "float32": "float", "float64": "double"}


@pytest.fixture(scope="module")
def data():
    return np.random.default_rng(7).integers(0, 60000, (6, 7, 8)).astype(np.uint16)


# ------------------------------------------------------------------ writers, one per format

def mhd(path, a, vs=VS, *, local=False, msb=False, compressed=False, etype=None, dims=None, extra=""):
    """A MetaImage header (``.mhd`` + ``.raw``, or ``.mha`` with the data inside)."""
    raw = a.astype(a.dtype.newbyteorder(">" if msb else "<")).tobytes()
    if compressed:
        raw = zlib.compress(raw)
    nz, ny, nx = dims or a.shape
    name = "LOCAL" if local else path.with_suffix(".raw").name
    head = (f"ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = {msb}\n"
            f"CompressedData = {compressed}\nElementSpacing = {vs[2]} {vs[1]} {vs[0]}\nDimSize = {nx} {ny} {nz}\n"
            f"ElementType = {etype or MET[a.dtype.name]}\n{extra}ElementDataFile = {name}\n")
    if local:
        path.write_bytes(head.encode() + raw)
    else:
        path.write_text(head)
        path.with_suffix(".raw").write_bytes(raw)
    return path


def nrrd(path, a, vs=VS, *, encoding="raw", endian="little", kind=None, sizes=None, detached=False, units="mm",
         spacings=False):
    """A NRRD file (attached data, or a ``.nhdr`` header with a detached data file)."""
    raw = a.astype(a.dtype.newbyteorder(">" if endian == "big" else "<")).tobytes()
    raw = {"raw": raw, "gzip": gzip.compress(raw) if encoding == "gzip" else b"",
           "bzip2": bz2.compress(raw) if encoding == "bzip2" else b""}[encoding]
    nz, ny, nx = a.shape
    head = (f"NRRD0004\n# written by the tests\ntype: {kind or NRRD[a.dtype.name]}\ndimension: 3\n"
            f"sizes: {sizes or f'{nx} {ny} {nz}'}\nspace dimension: 3\n"
            f"space directions: ({vs[2]},0,0) (0,{vs[1]},0) (0,0,{vs[0]})\n"
            f'space units: "{units}" "{units}" "{units}"\nendian: {endian}\nencoding: {encoding}\nx:=1\n')
    if spacings:  # the older form: spacings, no space, units taken as mm
        head = head.replace("space dimension: 3\n", "").split("space directions")[0] + \
            f"spacings: {vs[2]} {vs[1]} {vs[0]}\nendian: {endian}\nencoding: {encoding}\n"
    if detached:
        data_file = path.with_suffix(".raw")
        data_file.write_bytes(raw)
        path.write_text(head + f"data file: {data_file.name}\n")
    else:
        path.write_bytes(head.encode() + b"\n" + raw)
    return path


def ome_tiff(path, a, vs=VS):
    tifffile.imwrite(path, a, ome=True, metadata={
        "axes": "ZYX", "PhysicalSizeX": vs[2] * 1000, "PhysicalSizeXUnit": "µm", "PhysicalSizeY": vs[1] * 1000,
        "PhysicalSizeYUnit": "µm", "PhysicalSizeZ": vs[0] * 1e6, "PhysicalSizeZUnit": "nm"})
    return path


def slices(folder, a, suffix):
    from PIL import Image

    folder.mkdir()
    for k, sl in enumerate(a):
        if suffix == ".tif":
            tifffile.imwrite(folder / f"s{k}.tif", sl, imagej=True, resolution=(1 / VS[2], 1 / VS[1]),
                             metadata={"spacing": VS[0], "unit": "mm"})
        else:
            Image.fromarray(sl).save(folder / f"s{k}{suffix}")
    return folder


def hdf5(path, a, *, chunked=False, nexus=False):
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w") as f:
        if nexus:
            f.attrs["default"] = "entry"
            entry = f.create_group("entry")
            entry.attrs.update(NX_class="NXentry", default="data")
            d = entry.create_group("data")
            d.attrs.update(NX_class="NXdata", signal="volume", axes=["z", "y", "x"])
            d.create_dataset("volume", data=a, chunks=(2, 7, 8) if chunked else None,
                             compression="gzip" if chunked else None)
            for name, n, step in zip("zyx", a.shape, VS):
                c = d.create_dataset(name, data=np.arange(n) * step * 1000)
                c.attrs["units"] = "um"
            f.create_dataset("entry/instrument/dark", data=np.zeros((2, 3, 4)))  # another 3-D dataset
        else:
            ds = f.create_dataset("scan/volume", data=a, chunks=(2, 7, 8) if chunked else None,
                                  compression="gzip" if chunked else None)
            ds.attrs["element_size_um"] = [v * 1000 for v in VS]
    return path


def ome_zarr(path, a, vs=VS, version="0.4"):
    """An OME-Zarr image: version 0.4 (zarr format 2) or 0.5 (zarr format 3, metadata under ``ome``)."""
    zarr = pytest.importorskip("zarr")
    g = zarr.open_group(str(path), mode="w", zarr_format=2 if version == "0.4" else 3)
    ms = [{
        "version": version, "name": "scan",
        "axes": [{"name": "c", "type": "channel"}] + [{"name": n, "type": "space", "unit": "micrometer"}
                                                    for n in "zyx"],
        "datasets": [{"path": "0", "coordinateTransformations": [
            {"type": "scale", "scale": [1.0] + [v * 1000 for v in vs]}]},
            {"path": "1", "coordinateTransformations": [{"type": "scale", "scale": [1.0] + [v * 2000 for v in vs]}]}],
    }]
    if version == "0.4":
        g.attrs["multiscales"] = ms
    else:
        g.attrs["ome"] = {"version": version, "multiscales": ms}
    arr = g.create_array("0", shape=(1,) + a.shape, chunks=(1, 2, a.shape[1], a.shape[2]), dtype=a.dtype)
    arr[:] = a[None]
    low = g.create_array("1", shape=(1,) + tuple(n // 2 for n in a.shape), dtype=a.dtype)
    low[:] = a[None, ::2, ::2, ::2][:, :a.shape[0] // 2, :a.shape[1] // 2, :a.shape[2] // 2]
    return path


def plain_zarr(path, a):
    zarr = pytest.importorskip("zarr")
    arr = zarr.open_array(str(path), mode="w", shape=a.shape, chunks=(2,) + a.shape[1:], dtype=a.dtype)
    arr[:] = a
    return path


WRITERS = {
    "imagej_tiff": (lambda p, a: write_volume(p / "v.tif", a, voxel_size=VS), "metadata", np.memmap),
    "compressed_tiff": (lambda p, a: write_volume(p / "v.tif", a, voxel_size=VS, compress=True), "metadata",
                        np.ndarray),
    "ome_tiff": (lambda p, a: ome_tiff(p / "v.ome.tif", a), "metadata", np.memmap),
    "tiff_slices": (lambda p, a: slices(p / "tifs", a, ".tif"), "metadata", np.ndarray),
    "png_slices": (lambda p, a: slices(p / "pngs", a, ".png"), "option", np.ndarray),
    "mhd": (lambda p, a: mhd(p / "v.mhd", a), "metadata", np.memmap),
    "mha_big_endian": (lambda p, a: mhd(p / "v.mha", a, local=True, msb=True), "metadata", np.memmap),
    "mha_zlib": (lambda p, a: mhd(p / "v.mha", a, local=True, compressed=True), "metadata", np.ndarray),
    "nrrd": (lambda p, a: nrrd(p / "v.nrrd", a), "metadata", np.memmap),
    "nrrd_gzip_big_endian": (lambda p, a: nrrd(p / "v.nrrd", a, encoding="gzip", endian="big"), "metadata",
                             np.ndarray),
    "nrrd_bzip2": (lambda p, a: nrrd(p / "v.nrrd", a, encoding="bzip2"), "metadata", np.ndarray),
    "nrrd_spacings": (lambda p, a: nrrd(p / "v.nrrd", a, spacings=True), "metadata", np.memmap),
    "nhdr_um": (lambda p, a: nrrd(p / "v.nhdr", a, detached=True, units="um", vs=[v * 1000 for v in VS]),
                "metadata", np.memmap),
    "npy": (lambda p, a: np.save(p / "v.npy", a) or p / "v.npy", "option", np.memmap),
    "hdf5": (lambda p, a: hdf5(p / "v.h5", a), "metadata", np.memmap),
    "hdf5_chunked_gzip": (lambda p, a: hdf5(p / "v.h5", a, chunked=True), "metadata", LazyStack),
    "nexus": (lambda p, a: hdf5(p / "v.nxs", a, nexus=True), "metadata", np.memmap),
    "zarr": (lambda p, a: plain_zarr(p / "v.zarr", a), "option", LazyStack),
    "ome_zarr": (lambda p, a: ome_zarr(p / "v.zarr", a), "metadata", LazyStack),
    "ome_zarr_0.5": (lambda p, a: ome_zarr(p / "v.zarr", a, version="0.5"), "metadata", LazyStack),
}


@pytest.mark.parametrize("fmt", list(WRITERS))
def test_every_format_reads_as_the_tiff(tmp_path, data, fmt):
    write, vs_from, kind = WRITERS[fmt]
    ref = read_volume(write_volume(tmp_path / "ref.tif", data, voxel_size=VS))
    path = write(tmp_path, data)
    kw = {"voxel_size": VS} if vs_from == "option" else {}
    if vs_from == "option":  # the error says how to give it
        with pytest.raises(InputError, match="voxel size.*--voxel-size"):
            read_volume(path)
    v = read_volume(path, **kw)
    assert isinstance(v.data, kind), type(v.data)
    assert v.voxel_size == pytest.approx(ref.voxel_size, rel=1e-12) and v.voxel_size_source == vs_from
    assert v.shape == ref.shape and np.array_equal(np.asarray(v.data), np.asarray(ref.data))
    assert np.asarray(v.data).dtype.newbyteorder("=") == data.dtype
    crop = (slice(1, 5), slice(2, 7), slice(0, 5))
    got = read_volume(path, flip_z=True, crop=crop, **kw).data
    assert np.array_equal(np.asarray(got), data[::-1][1:5, 2:7, 0:5])
    if isinstance(v.data, LazyStack):  # slab reads of the lazy view, any step
        assert np.array_equal(v.data[4:1:-2, 3], data[4:1:-2, 3]) and np.array_equal(v.data[-1], data[-1])


def test_imagej_stack_without_axes_is_slices_not_channels(tmp_path, data):
    tifffile.imwrite(tmp_path / "v.tif", data[:3], imagej=True)  # tifffile calls these 3 "channels"
    assert np.array_equal(read_volume(tmp_path / "v.tif", voxel_size=0.1).data, data[:3])


def test_the_format_is_told_by_the_first_bytes_not_the_suffix(tmp_path, data):
    np.save(tmp_path / "v.npy", data)
    (tmp_path / "v.npy").rename(tmp_path / "v.dat")
    assert read_volume(tmp_path / "v.dat", voxel_size=0.1).format == "NumPy .npy"
    nrrd(tmp_path / "v.nrrd", data).rename(tmp_path / "v.bin")
    v = read_volume(tmp_path / "v.bin")
    assert v.format == "NRRD" and np.array_equal(v.data, data)


def test_bmp_slices_in_natural_order(tmp_path):
    from PIL import Image

    folder = tmp_path / "b"
    folder.mkdir()
    for k in range(12):
        Image.fromarray(np.full((4, 5), k, np.uint8)).save(folder / f"s{k}.bmp")
    v = read_volume(folder, voxel_size=0.2)
    assert v.format == "BMP slices" and list(v.data[:, 0, 0]) == list(range(12))  # s2 before s10


@pytest.mark.parametrize("dtype", ["uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64"])
def test_accepted_dtypes_are_read_as_stored(tmp_path, dtype):
    a = (np.arange(6 * 7 * 8).reshape(6, 7, 8) % 100 - (50 if dtype[0] in "if" else 0)).astype(dtype)
    for path in (mhd(tmp_path / "v.mhd", a), nrrd(tmp_path / "v.nrrd", a, endian="big"),
                 np.save(tmp_path / "v.npy", a) or tmp_path / "v.npy"):
        v = read_volume(path, voxel_size=0.1)
        assert np.asarray(v.data).dtype.name == dtype and np.array_equal(np.asarray(v.data), a), path
    tifffile.imwrite(tmp_path / "v.tif", a, photometric="minisblack")
    assert np.array_equal(read_volume(tmp_path / "v.tif", voxel_size=0.1).data, a)


def test_float16_is_converted_and_said_so(tmp_path, capsys):
    a = np.linspace(0, 1, 6 * 7 * 8, dtype=np.float16).reshape(6, 7, 8)
    np.save(tmp_path / "v.npy", a)
    v = read_volume(tmp_path / "v.npy", voxel_size=0.1)
    assert np.asarray(v.data).dtype == np.float32 and np.array_equal(np.asarray(v.data), a.astype(np.float32))
    assert "float16 converted to float32" in v.dtype_note


def test_zarr_compressed_pages_and_metaimage_give_the_same_rods_as_the_tiff(tmp_path, monkeypatch):
    pytest.importorskip("zarr")
    import xraypack.readers.common as common

    from xraypack.compare import match_rods
    from xraypack.segment import segment_volume
    from xraypack.synth import render_volume

    t = RodTable(centers=[[0, 0, 1.0], [0, 0, 2.5], [0.4, -0.5, 4.0]], axes=[[1, 0, 0.1], [0, 1, 0], [1, 1, 0]],
                 lengths=[4.0] * 3, diameters=[1.0] * 3, shape="cylinder", container_radius=3, container_height=5,
                 source="synthetic")
    frac = render_volume(t, voxel_size=0.1, shape=(50, 60, 60)).data
    a = (1000 + 2000 * ndimage.gaussian_filter(frac, 1.0)).astype(np.uint16)
    ref = segment_volume(read_volume(write_volume(tmp_path / "v.tif", a, voxel_size=0.1)), chunk_size=20)
    assert ref.table.n == 3
    vz = read_volume(ome_zarr(tmp_path / "v.zarr", a, vs=(0.1,) * 3))
    monkeypatch.setattr(common, "available_memory", lambda: a.nbytes // 4)
    vt = read_volume(write_volume(tmp_path / "z.tif", a, voxel_size=0.1, compress=True))  # pages on demand
    assert isinstance(vz.data, LazyStack) and isinstance(vt.data, LazyStack)
    for vol in (vz, vt, read_volume(mhd(tmp_path / "v.mha", a, (0.1,) * 3, local=True, msb=True))):
        got = segment_volume(vol, chunk_size=20)  # slab by slab from the lazy view / big-endian memory map
        m = match_rods(ref.table, got.table)
        assert m.n_matched == got.table.n == 3 and np.max(m.center_error) < 1e-9, vol.format


# ------------------------------------------------------------------ bad input, reader by reader

def tiff_bomb(path, w=65000, h=65000, pages=16, compression=1, count=None):
    """A tiny TIFF whose pages each claim w x h uint8 (one shared 64-byte strip)."""
    b = bytearray(b"II*\0" + struct.pack("<I", 0))
    data = len(b)
    b += bytes(64)
    prev = 4
    for _ in range(pages):
        off = len(b)
        struct.pack_into("<I", b, prev, off)
        e = [(256, 4, w), (257, 4, h), (258, 3, 8), (259, 3, compression), (262, 3, 1), (273, 4, data),
             (277, 3, 1), (278, 4, h), (279, 4, count if count is not None else min(w * h, 2**32 - 1))]
        b += struct.pack("<H", len(e))
        for t, ty, v in e:
            b += struct.pack("<HHIHH", t, ty, 1, v, 0) if ty == 3 else struct.pack("<HHII", t, ty, 1, v)
        prev = len(b)
        b += bytes(4)
    path.write_bytes(bytes(b))
    return path


def png_bomb(path, w=65000, h=65000):
    """A tiny PNG whose header claims w x h grey pixels."""
    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(bytes(64))) + chunk(b"IEND", b""))
    return path


def _bad(tmp, case, data):
    """``(path, read_volume keywords)`` of one bad input."""
    p = tmp / "v.tif"
    kw = {"voxel_size": 0.1}
    rng = np.random.default_rng(0)
    if case == "tiff_bomb_16_pages_65000":
        tiff_bomb(p)
        assert p.stat().st_size < 2000
    elif case == "tiff_zlib_bomb":
        tiff_bomb(p, pages=1, compression=8, count=64)
    elif case in ("rgb_page", "rgba_page"):
        n = 3 if case == "rgb_page" else 4
        img = rng.integers(0, 255, (64, 64, n), dtype=np.uint8)
        tifffile.imwrite(p, img, photometric="rgb", extrasamples=["unassalpha"] if n == 4 else None)
    elif case == "two_channel_page":
        tifffile.imwrite(p, rng.integers(0, 255, (64, 64, 2), dtype=np.uint8), photometric="minisblack",
                         planarconfig="contig", extrasamples=["unspecified"])
    elif case == "truncated_zlib_stack":
        write_volume(p, data, voxel_size=0.1, compress=True)
        p.write_bytes(p.read_bytes()[:p.stat().st_size * 2 // 3])
    elif case in ("truncated_plain_stack", "truncated_imagej"):  # cut in the middle of its contiguous data
        if case == "truncated_plain_stack":
            tifffile.imwrite(p, data, photometric="minisblack")
        else:
            write_volume(p, data, voxel_size=0.1)
        with tifffile.TiffFile(p) as tif:
            cut = tif.series[0].dataoffset + data.nbytes // 2
        p.write_bytes(p.read_bytes()[:cut])
    elif case == "imagej_claims_more_images":
        write_volume(p, data[:2], voxel_size=0.1)
        b = p.read_bytes()
        assert b.count(b"images=2\n") == 1
        p.write_bytes(b.replace(b"images=2\n", b"images=9\n"))
    elif case == "truncated_zlib_slice":
        p = tmp / "s"
        p.mkdir()
        for k, sl in enumerate(data):
            write_volume(p / f"s{k}.tif", sl[None], voxel_size=0.1, compress=True)
        (p / "s4.tif").write_bytes((p / "s4.tif").read_bytes()[:300])
    elif case == "corrupt_zlib_stack":
        write_volume(p, data, voxel_size=0.1, compress=True)
        with tifffile.TiffFile(p) as tif:
            off = tif.pages[2].dataoffsets[0]
        b = bytearray(p.read_bytes())
        b[off:off + 16] = bytes(range(16))
        p.write_bytes(bytes(b))
    elif case == "imagej_negative_spacing":
        tifffile.imwrite(p, data, imagej=True, resolution=(10, 10), metadata={"spacing": -0.4, "unit": "mm"})
        kw = {}
    elif case == "ome_two_channels":
        p = tmp / "v.ome.tif"
        tifffile.imwrite(p, np.stack([data, data]), ome=True, metadata={"axes": "CZYX"})
    elif case == "tiff_int64":
        tifffile.imwrite(p, data.astype(np.int64), photometric="minisblack")
    elif case == "png_rgb_slice":
        from PIL import Image

        p = slices(tmp / "s", data.astype(np.uint8), ".png")
        Image.fromarray(np.zeros((7, 8, 3), np.uint8)).save(p / "s3.png")
    elif case == "slices_of_two_sizes":
        p = slices(tmp / "s", data, ".png")
        from PIL import Image

        Image.fromarray(np.zeros((5, 8), np.uint16)).save(p / "s4.png")
    elif case == "png_bomb_slice":
        p = slices(tmp / "s", data, ".png")
        png_bomb(p / "s0.png")
    elif case == "truncated_png_slice":
        p = slices(tmp / "s", data, ".png")
        (p / "s2.png").write_bytes((p / "s2.png").read_bytes()[:40])
    elif case == "single_png":
        from PIL import Image

        p = tmp / "one.png"
        Image.fromarray(data[0]).save(p)
    elif case == "mhd_claims_more":
        p = mhd(tmp / "v.mhd", data, dims=(60000, 60000, 60000))
    elif case == "mhd_missing_raw":
        p = mhd(tmp / "v.mhd", data)
        p.with_suffix(".raw").unlink()
    elif case == "mhd_unknown_type":
        p = mhd(tmp / "v.mhd", data, etype="MET_QUATERNION")
    elif case == "mhd_int64":
        p = mhd(tmp / "v.mhd", data.astype(np.int64))
    elif case == "mha_truncated":
        p = mhd(tmp / "v.mha", data, local=True)
        p.write_bytes(p.read_bytes()[:-100])
    elif case == "mha_zlib_truncated":
        p = mhd(tmp / "v.mha", data, local=True, compressed=True)
        p.write_bytes(p.read_bytes()[:-50])
    elif case == "nrrd_claims_more":
        p = nrrd(tmp / "v.nrrd", data, sizes="65000 65000 16")
    elif case == "nrrd_gzip_bomb":
        p = nrrd(tmp / "v.nrrd", data, encoding="gzip", sizes="65000 65000 65000")
    elif case == "nrrd_gzip_truncated":
        p = nrrd(tmp / "v.nrrd", data, encoding="gzip")
        p.write_bytes(p.read_bytes()[:-60])
    elif case == "nrrd_unknown_type":
        p = nrrd(tmp / "v.nrrd", data, kind="block")
    elif case == "npy_truncated":
        p = tmp / "v.npy"
        np.save(p, data)
        p.write_bytes(p.read_bytes()[:-10])
    elif case == "npy_claims_more":
        p = tmp / "v.npy"
        np.save(p, data)
        p.write_bytes(p.read_bytes().replace(b"(6, 7, 8)", b"(9999, 99999, 9)", 1))
    elif case == "npy_objects":
        p = tmp / "v.npy"
        np.save(p, np.array([[[None]]], dtype=object), allow_pickle=True)
    elif case == "npy_bool":
        p = tmp / "v.npy"
        np.save(p, data > 3000)
    elif case == "hdf5_missing_dataset":
        p = hdf5(tmp / "v.h5", data)
        kw["dataset"] = "/scan/nope"
    elif case == "hdf5_several_datasets":
        h5py = pytest.importorskip("h5py")
        p = tmp / "v.h5"
        with h5py.File(p, "w") as f:
            f["a"], f["b"] = data, data
    elif case == "hdf5_truncated":
        p = hdf5(tmp / "v.h5", data)
        p.write_bytes(p.read_bytes()[:-200])
    elif case == "zarr_missing_dataset":
        p = ome_zarr(tmp / "v.zarr", data)
        kw["dataset"] = "7"
    elif case == "zarr_missing_chunks":
        zarr = pytest.importorskip("zarr")
        p = tmp / "v.zarr"
        arr = zarr.open_array(str(p), mode="w", shape=data.shape, chunks=(2, 7, 8), dtype=data.dtype)
        arr[:2] = data[:2]
    elif case == "dataset_for_a_tiff":
        write_volume(p, data, voxel_size=0.1)
        kw["dataset"] = "/entry/data"
    elif case == "unknown_format":
        p = tmp / "v.xyz"
        p.write_bytes(b"\x00\x01 not a volume")
    elif case == "bare_raw":
        p = tmp / "v.raw"
        p.write_bytes(data.tobytes())
    else:  # pragma: no cover
        raise AssertionError(case)
    return p, kw


BAD = ["tiff_bomb_16_pages_65000", "tiff_zlib_bomb", "imagej_claims_more_images", "truncated_zlib_slice",
       "corrupt_zlib_stack", "rgb_page", "rgba_page", "two_channel_page", "truncated_zlib_stack",
       "truncated_plain_stack", "truncated_imagej", "imagej_negative_spacing", "ome_two_channels", "tiff_int64",
       "png_rgb_slice", "png_bomb_slice", "slices_of_two_sizes", "truncated_png_slice", "single_png", "mhd_claims_more",
       "mhd_missing_raw", "mhd_unknown_type", "mhd_int64", "mha_truncated", "mha_zlib_truncated",
       "nrrd_claims_more", "nrrd_gzip_bomb", "nrrd_gzip_truncated", "nrrd_unknown_type", "npy_truncated",
       "npy_claims_more", "npy_objects", "npy_bool", "hdf5_missing_dataset", "hdf5_several_datasets",
       "hdf5_truncated", "zarr_missing_dataset", "zarr_missing_chunks", "dataset_for_a_tiff", "unknown_format",
       "bare_raw"]

#: What each message must say (besides the file's name).
SAYS = {"tiff_bomb_16_pages_65000": "65000x65000", "imagej_claims_more_images": "9 images",
        "truncated_zlib_slice": "slice s4.tif", "corrupt_zlib_stack": "not a readable TIFF",
        "tiff_zlib_bomb": "deflate",
        "rgb_page": "colour", "rgba_page": "colour", "two_channel_page": "2 samples per pixel",
        "truncated_zlib_stack": "truncated", "truncated_plain_stack": "truncated",
        "truncated_imagej": "truncated", "imagej_negative_spacing": "(-0.4, 0.1, 0.1) mm is not positive",
        "ome_two_channels": "2 channels", "tiff_int64": "dtype int64", "png_rgb_slice": "colour",
        "png_bomb_slice": "could be decompression bomb",
        "slices_of_two_sizes": "the first slice", "mhd_claims_more": "claims", "mhd_missing_raw": "does not exist",
        "mhd_unknown_type": "ElementType", "mhd_int64": "dtype int64", "mha_truncated": "truncated",
        "mha_zlib_truncated": "truncated", "nrrd_claims_more": "claims", "nrrd_gzip_bomb": "gzip",
        "nrrd_gzip_truncated": "truncated", "nrrd_unknown_type": "type 'block'", "npy_truncated": "truncated",
        "npy_claims_more": "claims", "npy_objects": "objects", "npy_bool": "dtype bool",
        "hdf5_missing_dataset": "no dataset '/scan/nope'", "hdf5_several_datasets": "--dataset",
        "zarr_missing_dataset": "no dataset '7'", "zarr_missing_chunks": "chunks", "single_png": "2-D image",
        "dataset_for_a_tiff": "--dataset is for HDF5 and zarr",
        "bare_raw": ".mhd", "unknown_format": "not a volume format"}


@pytest.mark.parametrize("case", BAD)
def test_bad_input_is_one_line_naming_the_file(tmp_path, data, case):
    p, kw = _bad(tmp_path, case, data)
    with pytest.raises(InputError) as err:
        read_volume(p, **kw)
    msg = str(err.value)
    assert "\n" not in msg and p.name in msg and SAYS.get(case, "") in msg, msg


def test_reads_larger_than_the_memory_available_are_refused(tmp_path, data, monkeypatch):
    import xraypack.readers.common as common

    paged = write_volume(tmp_path / "z.tif", data, voxel_size=0.1, compress=True)
    stream = nrrd(tmp_path / "v.nrrd", data, encoding="gzip")
    monkeypatch.setattr(common, "available_memory", lambda: 200)
    with pytest.raises(InputError, match="v.nrrd: reading it needs 672 bytes of memory, more than the 200 bytes"):
        read_volume(stream)  # a compressed stream cannot be read on demand
    assert isinstance(read_volume(stream, crop=(slice(2, 3),)).data, np.ndarray)  # 112 bytes fit
    v = read_volume(paged, flip_z=True, crop=(slice(1, 6), slice(2, 7)))  # compressed pages: read on demand
    assert isinstance(v.data, LazyStack) and "on demand" in v.dtype_note
    want = data[::-1][1:6, 2:7]
    assert np.array_equal(v.data[1:3], want[1:3]) and np.array_equal(v.data[::2, 1], want[::2, 1])
    with pytest.raises(InputError, match="z.tif: reading it needs .*--chunk-size"):
        np.asarray(v.data)
    lazy = read_volume(hdf5(tmp_path / "v.h5", data, chunked=True)).data
    assert np.array_equal(lazy[1:2], data[1:2])  # a slab at a time is fine; the whole is not
    with pytest.raises(InputError, match="v.h5.*--chunk-size"):
        np.asarray(lazy)


@pytest.mark.parametrize("module, path", [("h5py", "v.h5"), ("zarr", "v.zarr")])
def test_a_missing_extra_is_named(tmp_path, data, monkeypatch, module, path):
    p = hdf5(tmp_path / path, data) if module == "h5py" else plain_zarr(tmp_path / path, data)
    monkeypatch.setitem(sys.modules, module, None)  # import fails
    with pytest.raises(InputError, match=rf"{path}: reading .* needs {module}: pip install 'xraypack\[(hdf5|zarr)\]'"):
        read_volume(p, voxel_size=0.1)


@pytest.mark.parametrize("case", ["tiff_bomb_16_pages_65000", "rgba_page", "truncated_zlib_stack",
                                  "truncated_plain_stack", "truncated_imagej", "truncated_zlib_slice",
                                  "nrrd_gzip_bomb", "mhd_claims_more", "hdf5_missing_dataset", "npy_truncated"])
def test_cli_bad_input_exit_2_and_nothing_written(tmp_path, data, case, capsys):
    p, kw = _bad(tmp_path, case, data)
    out = tmp_path / "out"
    out.mkdir()
    args = ["segment", str(p), "-o", str(out / "r.csv"), "--voxel-size", "0.1", "-q", "--labels",
            str(out / "l.tif")] + (["--dataset", kw["dataset"]] if "dataset" in kw else [])
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and p.name in err and "error" in err
    assert list(out.iterdir()) == []


def test_cli_bomb_in_a_process_exit_2(tmp_path):
    p = tiff_bomb(tmp_path / "bomb.tif")
    r = subprocess.run([sys.executable, "-m", "xraypack", "segment", p, "-o", tmp_path / "r.csv", "--voxel-size",
                        "0.4", "-q"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "bomb.tif" in r.stderr, r.stderr
    assert not (tmp_path / "r.csv").exists()


def test_cli_dataset_option_and_dtype_note(tmp_path, capsys):
    pytest.importorskip("h5py")
    import h5py

    from xraypack.synth import render_volume

    t = RodTable(centers=[[0, 0, 1.0], [0, 0, 2.5]], axes=[[1, 0, 0.1], [0, 1, 0]], lengths=[4.0, 4.0],
                 diameters=[1.0, 1.0], shape="cylinder", container_radius=3, container_height=4, source="synthetic")
    frac = render_volume(t, voxel_size=0.1, shape=(40, 60, 60)).data
    a = (0.1 + 0.5 * ndimage.gaussian_filter(frac, 1.0)).astype(np.float16)
    p = tmp_path / "scan.nxs"
    with h5py.File(p, "w") as f:
        f.create_dataset("entry/a", data=a, chunks=(8, 60, 60), compression="gzip")
        f.create_dataset("entry/b", data=np.zeros((3, 3, 3), np.uint8))
        f["entry/a"].attrs["element_size_um"] = [100.0, 100.0, 100.0]
    assert main(["segment", str(p), "-o", str(tmp_path / "r.csv"), "-q"]) == 2
    assert "--dataset" in capsys.readouterr().err
    assert main(["segment", str(p), "--dataset", "/entry/a", "-o", str(tmp_path / "r.csv"), "-q", "-v",
                 "--chunk-size", "20"]) == 0
    err = capsys.readouterr().err
    assert "HDF5" in err and "float16 converted to float32" in err, err
    from xraypack.rodtable import read_rod_table

    assert read_rod_table(tmp_path / "r.csv").n == 2
