"""NRRD: ``.nrrd`` (header and data in one file) or a ``.nhdr`` header with its data file.

Fields read: ``type``, ``dimension``, ``sizes``, ``encoding`` (raw, memory-mapped;
gzip and bzip2, decompressed slice by slice), ``endian``, ``space directions``
or ``spacings``, ``space units`` (mm when not given), ``byte skip``,
``line skip`` and ``data file``.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from ..errors import InputError
from .common import Source, raw_source, unit_to_mm

__all__ = ["read_nrrd", "is_nrrd", "NRRD_TYPES"]

#: NRRD type names and their dtype (without byte order).
NRRD_TYPES = {}
for _names, _dt in (
    (("signed char", "int8", "int8_t"), "i1"),
    (("uchar", "unsigned char", "uint8", "uint8_t"), "u1"),
    (("short", "short int", "signed short", "signed short int", "int16", "int16_t"), "i2"),
    (("ushort", "unsigned short", "unsigned short int", "uint16", "uint16_t"), "u2"),
    (("int", "signed int", "int32", "int32_t"), "i4"),
    (("uint", "unsigned int", "uint32", "uint32_t"), "u4"),
    (("longlong", "long long", "long long int", "signed long long", "signed long long int", "int64", "int64_t"),
     "i8"),
    (("ulonglong", "unsigned long long", "unsigned long long int", "uint64", "uint64_t"), "u8"),
    (("float",), "f4"),
    (("double",), "f8"),
):
    for _n in _names:
        NRRD_TYPES[_n] = _dt
#: Encodings read, by their NRRD names.
_ENCODINGS = {"raw": "raw", "gzip": "gzip", "gz": "gzip", "bzip2": "bzip2", "bz2": "bzip2"}
#: Header bytes read at most.
MAX_HEADER = 1 << 20


def is_nrrd(head: bytes) -> bool:
    """True when `head` starts like a NRRD file.

    Parameters
    ----------
    head : bytes
        The file's first bytes (``NRRD000X``).

    Returns
    -------
    bool
        For a ``.nrrd`` or a detached ``.nhdr`` header.
    """
    return head.startswith(b"NRRD000")


def _header(path: Path, where: str) -> tuple[dict, int]:
    """``({field: value}, byte offset after the blank line ending the header)``."""
    with open(path, "rb") as f:
        text = f.read(MAX_HEADER)
    lines = text.splitlines(keepends=True)
    if not lines or not lines[0].startswith(b"NRRD000"):
        raise InputError(f"{where}: not a NRRD file (no NRRD000X magic line)")
    fields, pos = {}, len(lines[0])
    for raw in lines[1:]:
        pos += len(raw)
        line = raw.decode("latin-1").rstrip("\r\n")
        if not line.strip():
            return fields, pos
        if line.startswith("#"):
            continue
        field_at, pair_at = line.find(": "), line.find(":=")
        if pair_at != -1 and (field_at == -1 or pair_at < field_at):
            continue  # a key:=value pair
        key, sep, value = line.partition(": ")
        if not sep:
            raise InputError(f"{where}: header line {line[:40]!r} is not 'field: value'")
        fields[key.strip().lower()] = value.strip()
    return fields, len(text)  # a detached header may end without a blank line


def _vectors(text: str) -> list:
    """``space directions`` as a list of vectors (None for ``none``)."""
    out = []
    for tok in re.findall(r"\([^)]*\)|none", text):
        out.append(None if tok == "none" else [float(v) for v in tok.strip("()").split(",")])
    return out


def _voxel_size(h: dict, spatial: list, where: str) -> tuple[tuple | None, str]:
    """Voxel size (dz, dy, dx) in mm of the spatial axes (fastest first in the header)."""
    lengths = None
    try:
        if "space directions" in h:
            vecs = [v for v in _vectors(h["space directions"]) if v is not None]
            if len(vecs) == 3:
                lengths = [math.sqrt(sum(c * c for c in v)) for v in vecs]
        elif "spacings" in h:
            vals = [float(v) for v in h["spacings"].split()]
            lengths = [vals[i] for i in spatial] if len(vals) > max(spatial) else None
    except ValueError:
        return None, "its space directions / spacings are not numbers"
    if lengths is None:
        return None, "the NRRD header has no space directions or spacings"
    scale = 1.0
    if "space units" in h:
        units = re.findall(r'"([^"]*)"', h["space units"])
        scales = {unit_to_mm(u) for u in units}
        if None in scales or len(scales) != 1:
            return None, f"the NRRD space units {h['space units']} are not one length unit"
        scale = scales.pop()
    vs = tuple(v * scale for v in lengths[::-1])
    if not all(math.isfinite(v) and v > 0 for v in vs):
        return None, f"the NRRD voxel size {vs} is not positive and finite"
    return vs, ""


def read_nrrd(path: Path, where: str, *, mmap: bool = True) -> Source:
    """A NRRD volume as a :class:`Source`; its claimed size checked against the data before reading.

    Parameters
    ----------
    path : Path
        A ``.nrrd`` file, or a ``.nhdr`` header with its data file.
    where : str
        How the volume is named in errors.
    mmap : bool
        Memory-map raw voxels (gzip and bzip2 data are decompressed slice by slice).

    Returns
    -------
    Source
        The voxel size from ``spacings`` or ``space directions``.

    Raises
    ------
    InputError
        A missing header field, a data file that is missing or shorter than claimed.
    """
    h, end = _header(path, where)
    for key in ("type", "dimension", "sizes", "encoding"):
        if key not in h:
            raise InputError(f"{where}: the NRRD header has no {key!r} field")
    kind = h["type"].lower()
    if kind not in NRRD_TYPES:
        raise InputError(f"{where}: type {h['type']!r} is not known (expected a NRRD scalar type)")
    try:
        dim = int(h["dimension"])
        sizes = [int(v) for v in h["sizes"].split()]
    except ValueError:
        raise InputError(f"{where}: dimension / sizes {h['sizes']!r} are not whole numbers") from None
    if len(sizes) != dim or any(n < 0 for n in sizes):
        raise InputError(f"{where}: sizes {h['sizes']!r} do not match dimension {dim}")
    spatial = [i for i, n in enumerate(sizes) if n != 1] if dim > 3 else list(range(dim))
    if dim > 3 and "space directions" in h:
        vecs = _vectors(h["space directions"])
        extra = [i for i, v in enumerate(vecs) if v is None and sizes[i] > 1]
        if extra:
            raise InputError(f"{where}: has {sizes[extra[0]]} values per voxel (axis {extra[0]}); expected one "
                             "grey value")
        spatial = [i for i, v in enumerate(vecs) if v is not None]
    if len(spatial) != 3:
        raise InputError(f"{where}: is {len(spatial)}-D (sizes {h['sizes']}); expected a 3-D stack (z, y, x)")
    encoding = _ENCODINGS.get(h["encoding"].lower())
    if encoding is None:
        raise InputError(f"{where}: encoding {h['encoding']!r} is not supported (raw, gzip or bzip2)")
    dtype = np.dtype(NRRD_TYPES[kind])
    if dtype.itemsize > 1:
        dtype = dtype.newbyteorder(">" if h.get("endian", "little").lower() == "big" else "<")
    shape = tuple(sizes[i] for i in spatial)[::-1]
    vs, why = _voxel_size(h, spatial, where)
    name = h.get("data file", h.get("datafile"))
    if name is None:
        data_path, offset = path, end
    elif name.upper().startswith("LIST") or len(name.split()) > 1:
        raise InputError(f"{where}: data file {name!r} (a list of files) is not supported; give one data file")
    else:
        data_path, offset = path.parent / name, 0
        if not data_path.is_file():
            raise InputError(f"{where}: its data file {data_path} does not exist")
    if int(h.get("line skip", "0") or 0) > 0:
        with open(data_path, "rb") as f:
            f.seek(offset)
            for _ in range(int(h["line skip"])):
                f.readline()
            offset = f.tell()
    skip = int(h.get("byte skip", "0") or 0)
    nbytes = int(np.prod(shape)) * dtype.itemsize
    if skip == -1 and encoding == "raw":
        offset = data_path.stat().st_size - nbytes
    else:
        offset += max(skip, 0)
    where_data = where if data_path == path else f"{where} (data file {data_path.name})"
    src = raw_source(data_path, where_data, shape=shape, dtype=dtype, offset=offset, encoding=encoding,
                     fmt="NRRD", voxel_size=vs, mmap=mmap, what=f"the header (sizes {h['sizes']}, {kind})")
    src.no_voxel_size = why
    return src
