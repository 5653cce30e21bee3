"""HDF5 and NeXus files (needs the optional h5py: ``pip install 'xraypack[hdf5]'``).

The dataset is the one named (``dataset=``, ``--dataset PATH``), else the NeXus
default (the ``default`` attributes down to an NXdata group's ``signal``), else
the only 3-D dataset in the file. Contiguous uncompressed datasets are
memory-mapped; chunked ones are read on demand. The voxel size comes from an
``element_size_um`` attribute (z, y, x in µm) or from the NXdata axes'
coordinates and ``units``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import InputError
from .common import LazyStack, Source, check_dtype, check_grey_shape, check_ratio, check_stored, unit_to_mm

__all__ = ["read_hdf5", "is_hdf5", "HDF5_SUFFIXES"]

HDF5_SUFFIXES = (".h5", ".hdf5", ".hdf", ".he5", ".nxs", ".nx5", ".nx")


def is_hdf5(head: bytes) -> bool:
    """True when `head` starts like an HDF5 file.

    Parameters
    ----------
    head : bytes
        The file's first bytes (8 hold the HDF5 signature).

    Returns
    -------
    bool
        Also for NeXus, which is HDF5.
    """
    return head.startswith(b"\x89HDF\r\n\x1a\n")


def _text(v):
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.ndarray) and v.size == 1:
        return _text(v.reshape(-1)[0])
    return str(v)


def _datasets(f, h5py):
    """Names of every dataset of 3 or more dimensions in the file."""
    out = []

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset) and len(obj.shape) >= 3:
            out.append("/" + name)
    f.visititems(visit)
    return out


def _nexus_default(f, h5py):
    """The NeXus default signal dataset (following ``default`` and ``signal``), or None."""
    node = f
    for _ in range(4):
        if "signal" in node.attrs and isinstance(node, h5py.Group):
            sig = node.get(_text(node.attrs["signal"]))
            return sig if isinstance(sig, h5py.Dataset) else None
        if "default" not in node.attrs:
            return None
        node = node.get(_text(node.attrs["default"]))
        if not isinstance(node, h5py.Group):
            return None
    return None


def _choose(f, dataset, where, h5py):
    found = _datasets(f, h5py)
    listing = f" (3-D datasets in it: {', '.join(found[:6])}{' ...' if len(found) > 6 else ''})" if found \
        else " (it holds no 3-D dataset)"
    if dataset is not None:
        obj = f.get(str(dataset))
        if isinstance(obj, h5py.Group) and "signal" in obj.attrs:
            obj = obj.get(_text(obj.attrs["signal"]))
        if obj is None:
            raise InputError(f"{where}: has no dataset {dataset!r}{listing}")
        if not isinstance(obj, h5py.Dataset):
            raise InputError(f"{where}: {dataset!r} is a group, not a dataset{listing}")
        return obj
    obj = _nexus_default(f, h5py)
    if obj is not None:
        return obj
    if len(found) == 1:
        return f[found[0]]
    if not found:
        raise InputError(f"{where}: holds no 3-D dataset")
    raise InputError(f"{where}: holds several 3-D datasets ({', '.join(found[:6])}); give --dataset PATH")


def _voxel_size(ds, h5py) -> tuple[tuple | None, str]:
    if "element_size_um" in ds.attrs:
        vals = np.asarray(ds.attrs["element_size_um"], dtype=np.float64).reshape(-1)
        if vals.size == 3 and np.all(np.isfinite(vals)) and np.all(vals > 0):
            return tuple(float(v) * 1e-3 for v in vals), ""
        return None, f"its element_size_um {vals.tolist()} is not three positive numbers"
    group = ds.parent
    axes = group.attrs.get("axes")
    if axes is None:
        return None, f"dataset {ds.name} has no element_size_um nor NeXus axes"
    names = [_text(a) for a in np.atleast_1d(axes)]
    names = [n for n, size in zip(names, ds.shape) if size > 1] if len(names) == len(ds.shape) else names
    if len(names) != 3:
        return None, f"the NeXus axes {names} are not three"
    vs = []
    for name in names:
        coord = group.get(name)
        if not isinstance(coord, h5py.Dataset) or coord.ndim != 1 or coord.shape[0] < 2:
            return None, f"the NeXus axis {name!r} has no coordinates"
        scale = unit_to_mm(_text(coord.attrs.get("units", "")))
        if scale is None:
            return None, f"the NeXus axis {name!r} has no length units"
        c = np.asarray(coord[:], dtype=np.float64)
        vs.append(abs(c[-1] - c[0]) / (c.size - 1) * scale)
    if not all(math.isfinite(v) and v > 0 for v in vs):
        return None, f"the NeXus axes give a voxel size {vs} mm that is not positive"
    return tuple(vs), ""


def read_hdf5(path: Path, where: str, *, dataset: str | None = None, mmap: bool = True) -> Source:
    """An HDF5 / NeXus dataset as a :class:`Source` (memory map or on-demand view).

    Parameters
    ----------
    path : Path
        An HDF5 or NeXus file.
    where : str
        How the volume is named in errors.
    dataset : str, optional
        Path of the dataset in the file (default: the NeXus default signal, or the only 3-D dataset).
    mmap : bool
        Memory-map a contiguous, uncompressed dataset.

    Returns
    -------
    Source
        A memory map, or a lazy view of a chunked dataset; the voxel size from the NeXus axes or ``element_size_um``.

    Raises
    ------
    InputError
        No h5py, no such dataset or several 3-D ones, an unreadable file.
    """
    try:
        import h5py
    except ImportError:
        raise InputError(f"{where}: reading HDF5 needs h5py: pip install 'xraypack[hdf5]'") from None
    try:
        f = h5py.File(path, "r")
    except OSError as err:
        raise InputError(f"{where}: not a readable HDF5 file ({' '.join(str(err).split())})") from None
    try:
        ds = _choose(f, dataset, where, h5py)
        here = f"{where} dataset {ds.name}"
        read_as, note = check_dtype(ds.dtype, here)
        axes = tuple(i for i, n in enumerate(ds.shape) if n != 1)
        shape = check_grey_shape(tuple(ds.shape[i] for i in axes), here)
        vs, why = _voxel_size(ds, h5py)
        claimed = int(np.prod(shape)) * ds.dtype.itemsize
        offset = ds.id.get_offset() if ds.chunks is None else None
        if ds.chunks is None and not ds.compression and not ds.external:
            if offset is None:
                raise InputError(f"{here}: has no data written")
            check_stored(here, claimed, int(offset), path.stat().st_size, "the dataset")
            if mmap:
                data = np.memmap(path, dtype=ds.dtype, mode="r", offset=int(offset), shape=shape)
                f.close()
                data = LazyStack(data, dtype=read_as, name=here) if read_as != ds.dtype else data
                return Source(shape, read_as, "HDF5", vs, array=data, note=note, no_voxel_size=why)
        stored = int(ds.id.get_storage_size())
        if not ds.compression and stored < claimed and ds.chunks is not None:
            raise InputError(f"{here}: stores {stored} of its {claimed} bytes (chunks never written): incomplete")
        if ds.compression == "gzip":
            check_ratio(here, claimed, stored, "gzip", "the dataset")
        data = LazyStack(ds, axes, dtype=read_as, owner=f, name=here)
        return Source(shape, read_as, "HDF5", vs, array=data, note=note, no_voxel_size=why)
    except BaseException:
        f.close()
        raise
