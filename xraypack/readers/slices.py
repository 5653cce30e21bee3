"""Folders of single-slice images (TIFF, PNG or BMP), taken in natural sort order.

Every file's own header is checked before its grey values are read: it must
be one grey-value slice (no colour, no channels) of the same size and dtype as
the first. The voxel size comes from the first TIFF slice's metadata; PNG and
BMP slices carry none that a scanner writes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from .common import Source, check_dtype, natural_key
from .tiff import check_tiff_pages, decode_error, quiet_tifffile, tiff_voxel_size

__all__ = ["read_slices", "SLICE_SUFFIXES"]

#: Slice files by suffix, and the kind they belong to.
SLICE_SUFFIXES = {".tif": "TIFF", ".tiff": "TIFF", ".png": "PNG", ".bmp": "BMP"}
#: Pillow modes that are one grey value per pixel, and the dtype they give.
_GREY_MODES = {"L": "uint8", "I;16": "uint16", "I;16L": "uint16", "I;16B": ">u2", "I": "int32", "F": "float32"}


def _mismatch(where, shape, dtype, first, want):
    return InputError(f"{where} is {'x'.join(map(str, shape))} {np.dtype(dtype).name}; the first slice "
                      f"({first.name}) is {'x'.join(map(str, want[0]))} {np.dtype(want[1]).name}")


def _tiff_slice(path: Path, where: str, expect=None):
    """One TIFF slice file, its pages checked: ``(shape, dtype, voxel size, why none)``, or with
    `expect` = ``(shape, dtype, first file)`` its grey values (InputError if they differ)."""
    import tifffile

    try:
        with quiet_tifffile(), tifffile.TiffFile(path) as tif:
            check_tiff_pages(tif, where, path.stat().st_size)
            series = tif.series[0]
            shape, dtype = tuple(n for n in series.shape if n != 1), np.dtype(series.dtype)
            if expect is None:
                return (shape, dtype) + tiff_voxel_size(tif)
            if shape != expect[0] or dtype != expect[1]:
                raise _mismatch(where, shape, dtype, expect[2], expect)
            return series.asarray()
    except (InputError, MemoryError):
        raise
    except Exception as err:
        raise decode_error(where, err) from None


def _image_slice(path: Path, where: str, expect=None):
    """One PNG or BMP slice: ``(shape, dtype)`` from its header (InputError for colour), or with
    `expect` its grey values."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            mode, (w, h) = im.mode, im.size
            if mode not in _GREY_MODES:
                kind = "a colour image" if mode in ("RGB", "RGBA", "P", "PA", "CMYK", "YCbCr", "LAB", "HSV") \
                    else "not a grey-value image"
                raise InputError(f"{where}: is {kind} (mode {mode}, {w}x{h}); expected grey values "
                                 "(convert it to greyscale)")
            shape, dtype = (h, w), np.dtype(_GREY_MODES[mode])
            if expect is None:
                return shape, dtype
            if shape != expect[0] or dtype != expect[1]:
                raise _mismatch(where, shape, dtype, expect[2], expect)
            return np.asarray(im)
    except InputError:
        raise
    except (UnidentifiedImageError, OSError, ValueError, Image.DecompressionBombError) as err:
        raise InputError(f"{where}: not a readable image ({' '.join(str(err).split())})") from None


def read_slices(folder: Path, where: str) -> Source:
    """A folder of single-slice files as a :class:`Source` read slice by slice.

    Parameters
    ----------
    folder : Path
        TIFF, PNG or BMP files of one size and dtype, in natural sort order.
    where : str
        Names the volume in errors.

    Returns
    -------
    Source
        Shape ``(files, ny, nx)``, dtype and voxel size of the stack, read one file per slice.

    Raises
    ------
    InputError
        No slice files, slices of different sizes or dtypes, colour slices.
    """
    files = [p for p in folder.iterdir() if p.suffix.lower() in SLICE_SUFFIXES and not p.name.startswith(".")
             and p.is_file()]
    if not files:
        raise InputError(f"{where}: folder holds no .tif, .png or .bmp slices")
    kinds = sorted({SLICE_SUFFIXES[p.suffix.lower()] for p in files})
    if len(kinds) > 1:
        raise InputError(f"{where}: folder holds slices of several kinds ({', '.join(kinds)}); keep one")
    kind = kinds[0]
    files.sort(key=natural_key)
    first = files[0]
    if kind == "TIFF":
        shape, stored, vs, why = _tiff_slice(first, f"{where}: slice {first.name}")
        read = _tiff_slice
    else:
        shape, stored = _image_slice(first, f"{where}: slice {first.name}")
        vs, why = None, f"{kind} slices hold no voxel size"
        read = _image_slice
    if len(shape) != 2:
        raise InputError(f"{where}: slice {first.name} is {len(shape)}-D with shape {shape}; expected one 2-D "
                         "slice per file")
    read_as, note = check_dtype(stored, where)
    native = read_as.newbyteorder("=")
    if not stored.isnative:
        note = note or f"slices stored big-endian ({stored.str}), converted to the native byte order"

    def pages(z0, z1):
        out = np.empty((z1 - z0,) + shape, dtype=native)
        for k, f in enumerate(files[z0:z1]):
            out[k] = np.asarray(read(f, f"{where}: slice {f.name}", (shape, stored, first))).reshape(shape)
        return out
    return Source((len(files),) + shape, native, f"{kind} slices", vs, pages=pages, note=note, no_voxel_size=why,
                  seekable=True)
