"""MetaImage: a ``.mhd`` header beside its raw data, or one ``.mha`` file holding both.

Keys read: ``NDims``, ``DimSize``, ``ElementType``, ``ElementSpacing`` (mm, the
ITK convention), ``ElementNumberOfChannels``, ``BinaryDataByteOrderMSB`` /
``ElementByteOrderMSB`` / ``ByteOrder``, ``CompressedData``, ``HeaderSize`` and
``ElementDataFile`` (a file name or ``LOCAL``). Raw data is memory-mapped;
compressed (zlib) data is decompressed slice by slice.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from .common import Source, finite_float, raw_source

__all__ = ["read_metaimage", "is_metaimage", "ELEMENT_TYPES"]

#: MetaImage element types (MetaIO sizes: LONG is 4 bytes).
ELEMENT_TYPES = {
    "MET_UCHAR": "u1", "MET_CHAR": "i1", "MET_USHORT": "u2", "MET_SHORT": "i2", "MET_UINT": "u4", "MET_INT": "i4",
    "MET_ULONG": "u4", "MET_LONG": "i4", "MET_ULONG_LONG": "u8", "MET_LONG_LONG": "i8", "MET_FLOAT": "f4",
    "MET_DOUBLE": "f8",
}
#: Header bytes read at most before ``ElementDataFile``.
MAX_HEADER = 1 << 16


def is_metaimage(head: bytes) -> bool:
    """True when `head` starts like a MetaImage header.

    Parameters
    ----------
    head : bytes
        The file's first bytes.

    Returns
    -------
    bool
        For a header that opens with ``ObjectType``, ``NDims`` or ``Comment``.
    """
    first = head.lstrip()[:16].lower()
    return first.startswith((b"objecttype", b"ndims", b"comment"))


def _header(path: Path, where: str) -> tuple[dict, int]:
    """``({key: value}, byte offset after the ElementDataFile line)``."""
    with open(path, "rb") as f:
        text = f.read(MAX_HEADER)
    fields, pos = {}, 0
    for raw in text.splitlines(keepends=True):
        pos += len(raw)
        line = raw.decode("latin-1").strip()
        if not line:
            continue
        key, sep, value = line.partition("=")
        if not sep:
            raise InputError(f"{where}: header line {line[:40]!r} is not KEY = VALUE")
        fields[key.strip().lower()] = value.strip()
        if key.strip().lower() == "elementdatafile":
            return fields, pos
    raise InputError(f"{where}: the MetaImage header has no ElementDataFile line (in its first "
                     f"{MAX_HEADER // 1024} kB)")


def _true(text) -> bool:
    return str(text).strip().lower() in ("true", "1", "yes", "msb", "big")


def read_metaimage(path: Path, where: str, *, mmap: bool = True) -> Source:
    """A ``.mhd`` or ``.mha`` volume as a :class:`Source`; its claimed size checked against the data file.

    Parameters
    ----------
    path : Path
        The ``.mhd`` header (its ``ElementDataFile`` beside it) or a ``.mha`` file.
    where : str
        How the volume is named in errors.
    mmap : bool
        Memory-map raw voxels (zlib data is inflated slice by slice).

    Returns
    -------
    Source
        The voxel size from ``ElementSpacing``.

    Raises
    ------
    InputError
        A missing data file, a header claiming more data than it holds, an unknown element type.
    """
    h, end = _header(path, where)
    try:
        ndims = int(h.get("ndims", "3"))
        dims = [int(v) for v in h["dimsize"].split()]
    except KeyError:
        raise InputError(f"{where}: the MetaImage header has no DimSize") from None
    except ValueError:
        raise InputError(f"{where}: NDims {h.get('ndims')!r} / DimSize {h.get('dimsize')!r} are not whole numbers") \
            from None
    if len(dims) != ndims or any(n < 0 for n in dims):
        raise InputError(f"{where}: DimSize {h['dimsize']!r} does not match NDims {ndims}")
    if ndims != 3:
        raise InputError(f"{where}: is {ndims}-D (DimSize {h['dimsize']}); expected a 3-D stack (z, y, x)")
    channels = int(h.get("elementnumberofchannels", "1") or 1)
    if channels != 1:
        raise InputError(f"{where}: has {channels} channels per voxel; expected one grey value")
    etype = h.get("elementtype", "").upper()
    if etype not in ELEMENT_TYPES:
        raise InputError(f"{where}: ElementType {h.get('elementtype')!r} is not known (expected one of "
                         f"{', '.join(ELEMENT_TYPES)})")
    msb = any(_true(h[k]) for k in ("binarydatabyteordermsb", "elementbyteordermsb", "byteorder") if k in h)
    dtype = np.dtype(ELEMENT_TYPES[etype]).newbyteorder(">" if msb else "<")
    if h.get("binarydata", "true").lower() not in ("true", "1"):
        raise InputError(f"{where}: BinaryData = False (ASCII voxels) is not supported")
    spacing = h.get("elementspacing", h.get("elementsize"))
    vs, why = None, "the MetaImage header has no ElementSpacing"
    if spacing is not None:
        vals = [finite_float(v, where, "ElementSpacing") for v in spacing.split()]
        if len(vals) != 3:
            raise InputError(f"{where}: ElementSpacing {spacing!r} has {len(vals)} values; expected 3")
        vs = tuple(abs(v) for v in vals[::-1])
        if min(vs) <= 0:
            vs, why = None, f"ElementSpacing {spacing!r} is not positive"
    name = h["elementdatafile"]
    if name.upper() == "LOCAL":
        data_path, offset = path, end
    elif name.upper() == "LIST" or "%" in name or len(name.split()) > 1:
        raise InputError(f"{where}: ElementDataFile {name!r} (a list of files) is not supported; give one data file")
    else:
        data_path = (path.parent / name)
        if not data_path.is_file():
            raise InputError(f"{where}: its data file {data_path} does not exist")
        offset = 0
    shape = tuple(dims[::-1])
    nbytes = int(np.prod(shape)) * dtype.itemsize
    skip = int(h.get("headersize", "0") or 0)
    if skip == -1:
        offset = data_path.stat().st_size - nbytes
    else:
        offset += max(skip, 0)
    encoding = "zlib" if _true(h.get("compresseddata", "false")) else "raw"
    where_data = where if data_path == path else f"{where} (data file {data_path.name})"
    src = raw_source(data_path, where_data, shape=shape, dtype=dtype, offset=offset, encoding=encoding,
                     fmt="MetaImage", voxel_size=vs, mmap=mmap, what=f"DimSize {h['dimsize']} of {etype}")
    src.no_voxel_size = why
    return src
