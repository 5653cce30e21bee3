"""TIFF stacks: plain, ImageJ and OME-TIFF, with the voxel size from either's metadata.

Before any grey value is read, the page tags are checked: a colour page
(photometric RGB, palette, YCbCr, CMYK, or more than one sample per pixel) is
refused, and every page's strips must lie inside the file (an uncompressed
page cannot claim more bytes than the file holds; a deflate, LZW or PackBits
page no more than its codec can give).
"""

from __future__ import annotations

import logging
import math
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from .common import (LazyStack, Source, check_dtype, check_grey_shape, check_memory, check_ratio, check_stored,
                     human_bytes, unit_to_mm)

if TYPE_CHECKING:
    import tifffile

__all__ = ["read_tiff", "check_tiff_pages", "tiff_voxel_size", "is_tiff", "quiet_tifffile"]

#: TIFF Photometric values that are colour, by name.
_COLOUR = {2: "RGB", 3: "palette colour", 5: "CMYK", 6: "YCbCr", 8: "CIELab", 9: "ICCLab", 10: "ITULab",
           32844: "LogL", 32845: "LogLuv", 34892: "linear raw"}
#: Compression schemes with a bounded expansion (deflate, LZW, PackBits), by tag value.
_BOUNDED = {5: "LZW", 8: "deflate", 32946: "deflate", 32773: "PackBits"}


def is_tiff(head: bytes) -> bool:
    """True when `head` starts like a TIFF or BigTIFF file.

    Parameters
    ----------
    head : bytes
        The file's first 4 bytes or more.

    Returns
    -------
    bool
        For either byte order.
    """
    return head[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")


@contextmanager
def quiet_tifffile() -> Iterator[None]:
    """tifffile's own log lines held back: what is wrong with the file is said in the one-line error.

    Yields
    ------
    None
        Nothing; the block runs with the ``tifffile`` logger silenced.
    """
    log = logging.getLogger("tifffile")
    level = log.level
    log.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        log.setLevel(level)


def decode_error(where: str, err: Exception) -> InputError:
    """The one-line error for a TIFF that tifffile or a codec cannot decode.

    Parameters
    ----------
    where : str
        Names the file.
    err : Exception
        What tifffile or the codec raised.

    Returns
    -------
    InputError
        ``<where>: not a readable TIFF (<reason>)``, to be raised.
    """
    text = " ".join(str(err).split()) or type(err).__name__
    return InputError(f"{where}: not a readable TIFF ({text})")


def _colour(page) -> str | None:
    photometric = int(getattr(page, "photometric", 1))
    spp = int(getattr(page, "samplesperpixel", 1))
    if photometric in _COLOUR:
        return f"a colour image (photometric {_COLOUR[photometric]}, {spp} samples per pixel)"
    if spp > 1:
        return f"a {spp}-channel image ({spp} samples per pixel)"
    return None


def check_tiff_pages(tif: tifffile.TiffFile, where: str, size: int) -> None:
    """InputError for a colour page, a truncated file, or pages that claim more than the file holds.

    Parameters
    ----------
    tif : tifffile.TiffFile
        The open file.
    where : str
        Names the file in errors.
    size : int
        Bytes in the file.
    """
    try:
        first = tif.pages.first  # not len(tif.pages): that parses every page of a contiguous stack
    except IndexError:
        raise InputError(f"{where}: TIFF has no pages") from None
    colour = _colour(first)
    if colour is not None:
        shape = "x".join(str(n) for n in first.shape)
        raise InputError(f"{where}: page 0 is {colour}, {shape}; expected grey values (convert it to greyscale)")
    ij = tif.imagej_metadata if tif.is_imagej else None
    if ij and first.compression == 1 and first.is_contiguous:
        images = int(ij.get("images", 1) or 1)
        claimed = images * int(first.nbytes)
        if images > 1 and first.dataoffsets:
            check_stored(where, claimed, int(first.dataoffsets[0]), size,
                         f"the ImageJ header ({images} images of {'x'.join(map(str, first.shape))})")
    series = tif.series[0]
    if series.dataoffset is not None:
        check_stored(where, int(series.nbytes), int(series.dataoffset), size, "the TIFF")
        return
    stored_total = 0
    for k, page in enumerate(series.pages):
        if page is None:
            continue
        key = page.keyframe if hasattr(page, "keyframe") else page
        offs, counts = page.dataoffsets, page.databytecounts
        for off, cnt in zip(offs, counts):
            if off + cnt > size:
                dims = "x".join(str(n) for n in key.shape)
                raise InputError(f"{where}: page {k} ({dims} {key.dtype}) claims {human_bytes(cnt)} at byte {off}, "
                                 f"but the file is {human_bytes(size)}: truncated or damaged")
        stored = int(sum(counts))
        decoded = int(key.nbytes)
        if key.compression == 1:
            if stored < decoded:
                raise InputError(f"{where}: page {k} claims {human_bytes(decoded)} ({key.shape}) but stores "
                                 f"{human_bytes(stored)}: damaged")
            stored_total += decoded
        elif key.compression in _BOUNDED:
            check_ratio(where, decoded, stored, _BOUNDED[key.compression], f"page {k}")
    if stored_total > size:
        raise InputError(f"{where}: its uncompressed pages claim {human_bytes(stored_total)} in all, but the file "
                         f"is {human_bytes(size)}: pages share data (damaged or hostile)")


def _imagej_voxel_size(tif) -> tuple[tuple | None, str]:
    ij = tif.imagej_metadata or {}
    unit = str(ij.get("unit", "")).strip()
    scale = unit_to_mm(unit)
    tags = tif.pages.first.tags
    if scale is None:
        res_unit = tags.get("ResolutionUnit")
        # ResolutionUnit 3 = centimetre; 2 = inch (not used by CT software for voxels).
        if res_unit is not None and int(res_unit.value) == 3 and not ij:
            scale = 10.0
    if scale is None:
        why = f"the ImageJ unit {unit!r} is not a length" if unit else "no voxel size in the TIFF metadata"
        return None, why

    def pitch(tag):
        t = tags.get(tag)
        if t is None:
            return None
        num, den = t.value
        return den / num * scale if num else None

    dx, dy = pitch("XResolution"), pitch("YResolution")
    if dx is None or dy is None:
        return None, "no voxel size in the TIFF metadata (no resolution tags)"
    dz = dx
    if "spacing" in ij:
        try:
            dz = float(ij["spacing"]) * scale
        except (TypeError, ValueError):
            return None, f"the ImageJ spacing {ij['spacing']!r} is not a number"
    vals = (dz, dy, dx)
    if not all(math.isfinite(v) and v > 0 for v in vals):
        return None, (f"the TIFF metadata's voxel size {tuple(round(v, 9) for v in vals)} mm is not "
                      "positive and finite")
    return vals, ""


def _ome_voxel_size(xml: str) -> tuple[tuple | None, str]:
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as err:
        return None, f"the OME-XML metadata cannot be parsed ({err})"
    pixels = next((e for e in root.iter() if e.tag.rsplit("}", 1)[-1] == "Pixels"), None)
    if pixels is None:
        return None, "the OME-XML metadata has no Pixels element"
    sizes = {}
    for ax in "XYZ":
        v = pixels.get(f"PhysicalSize{ax}")
        if v is None:
            continue
        unit = pixels.get(f"PhysicalSize{ax}Unit", "µm")
        scale = unit_to_mm(unit)
        if scale is None:
            return None, f"the OME PhysicalSize{ax}Unit {unit!r} is not a length"
        try:
            sizes[ax] = float(v) * scale
        except ValueError:
            return None, f"the OME PhysicalSize{ax} {v!r} is not a number"
    if "X" not in sizes or "Y" not in sizes:
        return None, "no PhysicalSizeX/PhysicalSizeY in the OME-XML metadata"
    vals = (sizes.get("Z", sizes["X"]), sizes["Y"], sizes["X"])
    if not all(math.isfinite(v) and v > 0 for v in vals):
        return None, f"the OME voxel size {vals} mm is not positive and finite"
    return vals, ""


def tiff_voxel_size(tif: tifffile.TiffFile) -> tuple[tuple | None, str]:
    """The voxel size in a TIFF's OME-XML or ImageJ metadata.

    Parameters
    ----------
    tif : tifffile.TiffFile
        The open file.

    Returns
    -------
    voxel_size : (dz, dy, dx) or None
        mm.
    why : str
        Why there is none, for the message (empty when there is one).
    """
    if tif.is_ome and tif.ome_metadata:
        vs, why = _ome_voxel_size(tif.ome_metadata)
        if vs is not None or not tif.is_imagej:
            return vs, why
    return _imagej_voxel_size(tif)


def _grey_axes(tif, series, where) -> tuple:
    """The series' shape without its length-1 axes; InputError for channels or colour samples.

    An ImageJ ``channels`` axis counts as channels only in a composite or
    colour hyperstack: tifffile writes a plain (n, y, x) stack without axes
    as n grey-scale "channels", which are slices.
    """
    shape, axes = tuple(series.shape), str(series.axes)
    mode = str((tif.imagej_metadata or {}).get("mode", "")).lower() if tif.is_imagej else ""
    channels = tif.is_ome or mode in ("composite", "color", "colour")
    for n, a in zip(shape, axes):
        if n > 1 and (a == "S" or (a == "C" and channels)):
            kind = "colour samples" if a == "S" else "channels"
            raise InputError(f"{where}: has {n} {kind} (axes {axes}, shape {shape}); expected one grey-value "
                             "channel")
    return tuple(n for n in shape if n != 1) or shape[-2:]


def read_tiff(path: Path, where: str, *, mmap: bool = True) -> Source:
    """A multi-page (ImageJ, OME or plain) TIFF as a :class:`Source`, memory-mapped when it allows.

    Parameters
    ----------
    path : Path
        The TIFF or BigTIFF file.
    where : str
        How the volume is named in errors.
    mmap : bool
        Memory-map contiguous uncompressed pages (else read them page by page).

    Returns
    -------
    Source
        The voxel size from the OME-XML or ImageJ metadata.

    Raises
    ------
    InputError
        Not a readable TIFF, colour pages, a truncated file.
    """
    with quiet_tifffile():
        return _read_tiff(path, where, mmap)


def _read_tiff(path: Path, where: str, mmap: bool) -> Source:
    import tifffile

    size = path.stat().st_size
    try:
        tif = tifffile.TiffFile(path)
    except (InputError, MemoryError):
        raise
    except Exception as err:
        raise decode_error(where, err) from None
    try:
        check_tiff_pages(tif, where, size)
        vs, why = tiff_voxel_size(tif)
        series = tif.series[0]
        shape = _grey_axes(tif, series, where)
        fmt = "OME-TIFF" if tif.is_ome else "ImageJ TIFF" if tif.is_imagej else "TIFF"
        stored = np.dtype(series.dtype)
        read_as, note = check_dtype(stored, where)
        shape = check_grey_shape(shape, where)
        if mmap and series.dataoffset is not None:
            try:
                data = tifffile.memmap(path, mode="r", series=0).reshape(shape)
            except (ValueError, OSError):
                data = None
            if data is not None:
                tif.close()
                if read_as != stored:
                    data = LazyStack(data, dtype=read_as, name=where)
                return Source(shape, read_as, fmt, vs, array=data, note=note, no_voxel_size=why)
        paged = len(series.pages) == shape[0] and all(p is not None for p in series.pages)

        def pages(z0, z1):
            try:
                with quiet_tifffile():
                    return _pages(z0, z1)
            except (InputError, MemoryError):
                raise
            except Exception as err:
                raise decode_error(where, err) from None

        def _pages(z0, z1):
            if paged:
                out = tif.asarray(key=range(z0, z1), series=0)
            else:
                check_memory(where, int(np.prod(shape)) * stored.itemsize)
                out = series.asarray().reshape(shape)[z0:z1]
            out = np.asarray(out).reshape((z1 - z0,) + shape[1:])
            return out.astype(read_as, copy=False)
        return Source(shape, read_as, fmt, vs, pages=pages, note=note, close=tif.close, no_voxel_size=why,
                      seekable=paged)
    except BaseException:
        tif.close()
        raise
