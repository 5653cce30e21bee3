"""The volume readers behind :func:`xraypack.volume.read_volume`, one module per format.

:func:`open_source` tells the format from the file's first bytes (then its
suffix) and returns a :class:`~.common.Source`: the grey values as a memory map
or a lazy view when the format allows, or a function reading slices into
memory, with the voxel size found in the metadata. Every reader checks what a
header claims against what the file holds before anything is allocated, and
raises :class:`~xraypack.errors.InputError` with one line naming the file and
the problem.

=================  =============================================  ==================
format             recognised by                                  grey values
=================  =============================================  ==================
TIFF, ImageJ, OME  ``II*``/``MM*`` (BigTIFF too)                  memory map or pages
slice folder       a folder of ``.tif``/``.png``/``.bmp`` files   slice by slice
MetaImage          ``.mhd``/``.mha`` (``ObjectType``/``NDims``)   memory map or zlib
NRRD               ``NRRD000X``, ``.nrrd``/``.nhdr``              memory map, gzip, bzip2
NumPy              ``\\x93NUMPY``, ``.npy``                        memory map
HDF5 / NeXus       ``\\x89HDF``, ``.h5``/``.nxs``/...               memory map or lazy
zarr / OME-Zarr    a folder with ``zarr.json``/``.zarray``/...    lazy
=================  =============================================  ==================
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import InputError
from .common import Source

__all__ = ["open_source", "FORMATS", "Source"]

#: What :func:`open_source` reads, for messages and the documentation.
FORMATS = ("TIFF (ImageJ, OME-TIFF)", "a folder of TIFF/PNG/BMP slices", "MetaImage .mhd/.mha", "NRRD",
           "NumPy .npy", "HDF5/NeXus", "zarr/OME-Zarr")

_BY_SUFFIX = {
    ".tif": "tiff", ".tiff": "tiff", ".btf": "tiff", ".tf8": "tiff", ".mhd": "metaimage", ".mha": "metaimage",
    ".nrrd": "nrrd", ".nhdr": "nrrd", ".npy": "npy", ".h5": "hdf5", ".hdf5": "hdf5", ".hdf": "hdf5",
    ".he5": "hdf5", ".nxs": "hdf5", ".nx5": "hdf5", ".nx": "hdf5", ".zarr": "zarr",
}


def _kind(path: Path, head: bytes) -> str | None:
    from .hdf5 import is_hdf5
    from .metaimage import is_metaimage
    from .npy import is_npy
    from .nrrd import is_nrrd
    from .tiff import is_tiff

    for kind, test in (("tiff", is_tiff), ("npy", is_npy), ("hdf5", is_hdf5), ("nrrd", is_nrrd)):
        if test(head):
            return kind
    if head.startswith(b"\x89PNG") or head.startswith(b"BM"):
        return "image"
    kind = _BY_SUFFIX.get(path.suffix.lower())
    if kind is None and is_metaimage(head):
        return "metaimage"
    return kind


def open_source(path: str | os.PathLike, where: str, *, dataset: str | None = None, mmap: bool = True) -> Source:
    """The :class:`~.common.Source` of the volume at `path` (a file or a folder).

    Parameters
    ----------
    path : Path
        A volume file, a folder of slices, or a zarr store.
    where : str
        How the volume is named in errors.
    dataset : str, optional
        The dataset inside an HDF5 file or a zarr group.
    mmap : bool
        Memory-map raw data where the format allows.

    Returns
    -------
    Source
        Shape, dtype, voxel size (mm, or None) and how to read the data.

    Raises
    ------
    InputError
        An unreadable file, a format xraypack does not read, `dataset` for a
        format without datasets, and what the format's reader refuses.
    """
    path = Path(path)
    if path.is_dir():
        from .zarrstore import is_zarr, read_zarr

        if is_zarr(path):
            return read_zarr(path, where, dataset=dataset)
        if dataset is not None:
            raise InputError(f"{where}: a folder of slices has no datasets (--dataset is for HDF5 and zarr)")
        from .slices import read_slices

        return read_slices(path, where)
    try:
        with open(path, "rb") as f:
            head = f.read(64)
    except OSError as err:
        raise InputError(f"{where}: cannot be read ({err.strerror or err})") from None
    kind = _kind(path, head)
    if dataset is not None and kind not in ("hdf5", "zarr"):
        raise InputError(f"{where}: --dataset is for HDF5 and zarr files; this is not one")
    if kind == "tiff":
        from .tiff import read_tiff

        return read_tiff(path, where, mmap=mmap)
    if kind == "metaimage":
        from .metaimage import read_metaimage

        return read_metaimage(path, where, mmap=mmap)
    if kind == "nrrd":
        from .nrrd import read_nrrd

        return read_nrrd(path, where, mmap=mmap)
    if kind == "npy":
        from .npy import read_npy

        return read_npy(path, where, mmap=mmap)
    if kind == "hdf5":
        from .hdf5 import read_hdf5

        return read_hdf5(path, where, dataset=dataset, mmap=mmap)
    if kind == "image":
        raise InputError(f"{where}: is a single 2-D image; give the folder of its slices")
    if path.suffix.lower() == ".raw":
        raise InputError(f"{where}: raw voxels need their header; give the .mhd (or .nhdr) file that describes them")
    raise InputError(f"{where}: not a volume format xraypack reads ({', '.join(FORMATS)})")
