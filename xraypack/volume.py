"""CT volumes in and out: every reader behind one call, TIFF out, and the voxel size.

Array order is ``(z, y, x)``; slice 0 is the bottom of the container. The voxel
size, in mm, travels with the data as :attr:`Volume.voxel_size` ``(dz, dy, dx)``
and is validated in one place, :func:`check_voxel_size`. The formats read are
those of :mod:`xraypack.readers` (TIFF, ImageJ and OME-TIFF, slice folders,
MetaImage, NRRD, ``.npy``, HDF5/NeXus, zarr/OME-Zarr).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import InputError
from .outputs import atomic_files
from .readers import open_source
from .readers import common as readers_common
from .readers.common import ACCEPTED_DTYPES, UNIT_TO_MM, LazyStack, PageStore, check_grey_shape, check_memory

if TYPE_CHECKING:
    import os
    from collections.abc import Callable, Sequence

    from numpy.typing import ArrayLike

__all__ = ["Volume", "read_volume", "write_volume", "write_volumes", "check_voxel_size", "parse_voxel_size",
           "UNIT_TO_MM", "ACCEPTED_DTYPES"]


@dataclass
class Volume:
    """A CT volume and its voxel size.

    Attributes
    ----------
    data : ndarray, shape (nz, ny, nx)
        Grey values (may be a read-only memory map, or a
        :class:`~xraypack.readers.common.LazyStack` read on demand).
    voxel_size : tuple of 3 floats
        ``(dz, dy, dx)`` in mm.
    path : Path or None
        Where it was read from.
    voxel_size_source : str
        ``'option'``, ``'metadata'`` or ``'default'``.
    format : str or None
        What it was read from (``'ImageJ TIFF'``, ``'OME-Zarr'``, ...).
    dtype_note : str or None
        How the stored grey values were converted on reading (byte order, a
        dtype the pipeline does not take as it is), or read on demand (larger
        than the memory available); None when read as stored.
    """

    data: np.ndarray
    voxel_size: tuple[float, float, float]
    path: Path | None = None
    voxel_size_source: str = "option"
    format: str | None = None
    dtype_note: str | None = None

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.data.shape)

    @property
    def extent_mm(self) -> tuple[float, float, float]:
        """Physical size ``(nz*dz, ny*dy, nx*dx)``."""
        return tuple(n * d for n, d in zip(self.data.shape, self.voxel_size))


def check_voxel_size(value: float | Sequence[float], *, name: str = "voxel_size") -> tuple[float, float, float]:
    """Validate a voxel size and return it as ``(dz, dy, dx)``.

    Parameters
    ----------
    value : float or sequence of 3 floats
        Isotropic size, or ``(dz, dy, dx)``.
    name : str
        How the argument is named in the error message.

    Returns
    -------
    (dz, dy, dx) : tuple of float
        The voxel size in mm.

    Raises
    ------
    InputError
        If it is not one or three finite positive numbers.
    """
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{name}: {value!r} is not a number or three numbers") from None
    if arr.size == 1:
        arr = np.repeat(arr, 3)
    if arr.size != 3:
        raise InputError(f"{name}: expected 1 or 3 values (z, y, x), got {arr.size}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise InputError(f"{name}: must be positive and finite, got {tuple(float(v) for v in arr)}")
    return tuple(float(v) for v in arr)


def parse_voxel_size(text: str) -> tuple[float, float, float]:
    """Parse the command-line form ``MM`` or ``Z,Y,X``.

    Parameters
    ----------
    text : str
        One size, or three separated by commas (mm).

    Returns
    -------
    (dz, dy, dx) : tuple of float
        The voxel size in mm.

    Raises
    ------
    InputError
        If it is not one or three finite positive numbers, or one lies outside
        1e-6 to 1000 mm (1 nm to 1 m: no scanner's voxel, and below it lengths
        and volumes in mm underflow).
    """
    try:
        vals = [float(v) for v in str(text).split(",")]
    except ValueError:
        raise InputError(f"--voxel-size: {text!r} is not a number or Z,Y,X") from None
    sizes = check_voxel_size(vals, name="--voxel-size")
    for v in sizes:
        if not VOXEL_SIZE_RANGE[0] <= v <= VOXEL_SIZE_RANGE[1]:
            raise InputError(f"--voxel-size: {v:g} mm is outside {VOXEL_SIZE_RANGE[0]:g} to "
                             f"{VOXEL_SIZE_RANGE[1]:g} mm (1 nm to 1 m); the size is in mm")
    return sizes


#: The voxel sizes (mm) ``--voxel-size`` accepts.
VOXEL_SIZE_RANGE = (1e-6, 1e3)


def _resolve_crop(crop, shape, where):
    """Crop as three (start, stop) pairs within `shape`; None keeps everything."""
    if crop is None:
        return [(0, n) for n in shape]
    crop = tuple(crop) + (slice(None),) * (3 - len(tuple(crop)))
    if len(crop) != 3:
        raise InputError(f"crop: expected at most three slices (z, y, x), got {len(crop)}")
    out = []
    for axis, (sl, n) in enumerate(zip(crop, shape)):
        if not isinstance(sl, slice) or sl.step not in (None, 1):
            raise InputError(f"crop: axis {axis} must be a slice with step 1, got {sl!r}")
        start, stop, _ = sl.indices(n)
        if stop <= start:
            raise InputError(f"{where}: crop {sl.start}:{sl.stop} on axis {'zyx'[axis]} is empty "
                             f"(the volume has {n} voxels there)")
        out.append((start, stop))
    return out


def _read_pages(read, z0, z1, shape, dtype, progress, step=16):
    """Stored slices ``z0 .. z1 - 1`` read ``step`` at a time by ``read(a, b)``, as one array."""
    n = z1 - z0
    out = np.empty((n,) + tuple(shape[1:]), dtype=dtype)
    for a in range(0, n, step):
        b = min(a + step, n)
        out[a:b] = read(z0 + a, z0 + b)
        if progress is not None:
            progress(b, n)
    return out


def _check_finite(data, where, step=32):
    """InputError if an in-memory or memory-mapped float volume holds NaN or inf (checked slab by slab)."""
    if data.dtype.kind != "f" or isinstance(data, LazyStack):
        return  # a lazy view is checked slab by slab by the segmentation
    for k in range(0, data.shape[0], step):
        if not np.isfinite(data[k:k + step]).all():
            raise InputError(f"{where}: float volume contains NaN or infinite values")


def read_volume(path: str | os.PathLike, *, voxel_size: float | Sequence[float] | None = None,
                flip_z: bool = False, mmap: bool = True, crop: Sequence[slice] | None = None,
                progress: Callable[[int, int], None] | None = None, dataset: str | None = None) -> Volume:
    """Read a CT volume from any of the formats of :mod:`xraypack.readers`.

    Parameters
    ----------
    path : path-like
        A multi-page TIFF (ImageJ or OME-TIFF), a folder of single-slice TIFF,
        PNG or BMP files (natural sort order), a MetaImage ``.mhd``/``.mha``,
        a NRRD ``.nrrd``/``.nhdr``, a NumPy ``.npy``, an HDF5/NeXus file, or a
        zarr/OME-Zarr store. The format is told by the first bytes, then the
        suffix.
    voxel_size : float or (dz, dy, dx), optional
        In mm; wins over the file's metadata (needed for ``.npy``, PNG/BMP
        slices and files without one).
    flip_z : bool, optional
        Reverse the slice order (when slice 0 is the top).
    mmap : bool, optional
        Memory-map the file where it allows (uncompressed, contiguous): nothing
        is read until used, so a stack larger than memory can be cropped.
        zarr stores and chunked HDF5 datasets are always read on demand.
    crop : tuple of up to 3 slices (z, y, x), optional
        Part of the volume to read (indices after `flip_z`). A memory-mapped
        or lazily read file is cropped without reading; otherwise only the
        slices (pages, files) inside the crop are read. Compressed TIFF pages
        and slice files larger than the memory available are not read here
        but on demand, slice by slice (segment them with `chunk_size`).
    progress : callable, optional
        ``progress(done, total)`` as slices are read into memory; not called
        for a memory-mapped or lazily read file (nothing is read).
    dataset : str, optional
        The dataset inside an HDF5 file or a zarr group (default: the NeXus
        default signal, the OME-Zarr image, or the only 3-D dataset).

    Returns
    -------
    Volume
        Its `data` is an ndarray, a read-only memory map, or a lazy
        :class:`~xraypack.readers.common.LazyStack` (zarr, chunked HDF5) that
        :func:`~xraypack.segment.segment_volume` reads slab by slab.

    Raises
    ------
    InputError
        Missing or unreadable file, a truncated file or a header claiming more
        data than the file holds (refused before anything is allocated), colour
        or multi-channel images, not 3-D, an unsupported dtype, a missing
        dataset, an empty crop, NaNs, more than the memory available, or no
        voxel size in the metadata nor given.
    """
    path = Path(path)
    where = f"volume {path}"
    if not path.exists():
        raise InputError(f"{where}: no such file or folder")
    src = open_source(path, where, dataset=dataset, mmap=mmap)
    keep_open = False
    try:
        shape = check_grey_shape(src.shape, where)
        box = _resolve_crop(crop, shape, where)
        (z0, z1), (y0, y1), (x0, x1) = box
        zs = (shape[0] - z1, shape[0] - z0) if flip_z else (z0, z1)  # stored slices inside the crop
        nbytes = (zs[1] - zs[0]) * shape[1] * shape[2] * src.dtype.itemsize
        note = src.note
        if src.array is None and src.seekable and nbytes > readers_common.available_memory():
            # larger than memory: slices read on demand (segment it slab by slab)
            src.array, keep_open = LazyStack(PageStore(src.pages, shape, src.dtype), name=where), True
            note = "; ".join(filter(None, [note, "larger than the memory available: read slice by slice on demand"]))
        if src.array is not None:
            data = src.array
            if isinstance(data, LazyStack):
                data = data.view(flip=flip_z).view(box)
            else:
                data = data[::-1] if flip_z else data
                data = data[z0:z1, y0:y1, x0:x1]
        else:
            check_memory(where, nbytes)
            data = _read_pages(src.pages, zs[0], zs[1], shape, src.dtype, progress)
            data = data[::-1] if flip_z else data
            data = data[:, y0:y1, x0:x1]
    finally:
        if src.close is not None and not keep_open:
            src.close()
    _check_finite(data, where)
    if voxel_size is not None:
        vs, source = check_voxel_size(voxel_size, name="--voxel-size"), "option"
    elif src.voxel_size is not None:
        vs, source = check_voxel_size(src.voxel_size, name=f"{where} metadata voxel size"), "metadata"
    else:
        raise InputError(f"{where}: {src.no_voxel_size}; give --voxel-size MM")
    return Volume(data=data, voxel_size=vs, path=path, voxel_size_source=source, format=src.format,
                  dtype_note=note)


def _checked(path, data):
    data = np.asarray(data)
    if data.ndim != 3:
        raise InputError(f"volume {path}: data is {data.ndim}-D with shape {data.shape}; expected 3-D")
    if data.dtype.type not in (np.uint8, np.uint16, np.float32):
        raise InputError(f"volume {path}: cannot write dtype {data.dtype} (uint8, uint16 or float32)")
    return data


def _imwrite(tmp, data, vs, compress):
    import tifffile

    tifffile.imwrite(
        tmp, data, imagej=True, photometric="minisblack",
        resolution=(1.0 / vs[2], 1.0 / vs[1]),
        metadata={"spacing": vs[0], "unit": "mm", "axes": "ZYX"},
        compression="zlib" if compress else None,
    )


def write_volume(path: str | os.PathLike, data: ArrayLike, *, voxel_size: float | Sequence[float],
                 compress: bool = False) -> Path:
    """Write a 3-D stack as an ImageJ TIFF with its voxel size in mm.

    Parameters
    ----------
    path : path-like
        The TIFF file; written atomically.
    data : ndarray (nz, ny, nx) of uint8, uint16 or float32
        The grey values.
    voxel_size : float or (dz, dy, dx)
        In mm; stored as ImageJ ``spacing`` and resolution tags with unit mm.
    compress : bool, optional
        zlib compression (smaller file, but it cannot be memory-mapped).

    Returns
    -------
    Path
        `path`.

    Raises
    ------
    InputError
        Data not 3-D or of another dtype, a bad voxel size, or a file that cannot be written.
    """
    return write_volumes({path: data}, voxel_size=voxel_size, compress=compress)[0]


def write_volumes(volumes: dict, *, voxel_size: float | Sequence[float], compress: bool = False,
                  what: str | Sequence[str] = "volume") -> list[Path]:
    """Write several stacks of one voxel size all or nothing (:func:`xraypack.outputs.atomic_files`).

    Every file is written in full before any is renamed into place, so a
    failure or a kill while writing leaves none of them new.

    Parameters
    ----------
    volumes : dict
        Path -> ndarray (nz, ny, nx) of uint8, uint16 or float32.
    voxel_size, compress
        As in :func:`write_volume`.
    what : str or sequence of str, optional
        How each file is named in error messages.

    Returns
    -------
    list of Path
        The files written, in the order of `volumes`.

    Raises
    ------
    InputError
        As :func:`write_volume`, for any of the files (then none is new).
    """
    vs = check_voxel_size(voxel_size)
    items = [(Path(p), _checked(p, d)) for p, d in volumes.items()]
    with atomic_files([p for p, _ in items], what=what) as tmps:
        for tmp, (_, data) in zip(tmps, items):
            _imwrite(tmp, data, vs, compress)
    return [p for p, _ in items]
