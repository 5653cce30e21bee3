"""NumPy ``.npy`` files, memory-mapped; they hold no voxel size (give it as an option)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from .common import LazyStack, Source, check_dtype, check_grey_shape, check_memory, check_stored

__all__ = ["read_npy", "is_npy"]


def is_npy(head: bytes) -> bool:
    """True when `head` starts like a ``.npy`` file.

    Parameters
    ----------
    head : bytes
        The file's first bytes (6 hold the magic string).

    Returns
    -------
    bool
        For every ``.npy`` format version.
    """
    return head.startswith(b"\x93NUMPY")


def read_npy(path: Path, where: str, *, mmap: bool = True) -> Source:
    """A ``.npy`` array as a :class:`Source`: its header checked against the file size, then memory-mapped.

    Parameters
    ----------
    path : Path
        The ``.npy`` file.
    where : str
        How the volume is named in errors.
    mmap : bool
        Memory-map it (else read it into memory).

    Returns
    -------
    Source
        Without a voxel size (a ``.npy`` has none: give it).

    Raises
    ------
    InputError
        A damaged header, or fewer bytes than the header claims.
    """
    fmt = np.lib.format
    try:
        with open(path, "rb") as f:
            version = fmt.read_magic(f)
            read_header = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
            shape, fortran, dtype = read_header(f)
            offset = f.tell()
    except (ValueError, OSError, SyntaxError, TypeError) as err:
        raise InputError(f"{where}: not a readable .npy file ({' '.join(str(err).split())})") from None
    if dtype.hasobject:
        raise InputError(f"{where}: holds Python objects, not grey values")
    if dtype.fields is not None or dtype.subdtype is not None:
        raise InputError(f"{where}: dtype {dtype} is a record type; expected plain grey values")
    read_as, note = check_dtype(dtype, where)
    shape = check_grey_shape(shape, where)
    check_stored(where, int(np.prod(shape)) * dtype.itemsize, offset, path.stat().st_size, "the .npy header")
    why = "a .npy file holds no voxel size"
    data = np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape, order="F" if fortran else "C")
    if read_as != dtype:
        data = LazyStack(data, dtype=read_as, name=where)
    elif not mmap:
        check_memory(where, data.nbytes, "read it memory-mapped")
        data = np.array(data)
    return Source(shape, read_as, "NumPy .npy", None, array=data, note=note, no_voxel_size=why)
