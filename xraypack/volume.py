"""CT volumes in and out: TIFF stacks and their voxel size.

Array order is ``(z, y, x)``; slice 0 is the bottom of the container. The voxel
size, in mm, travels with the data as :attr:`Volume.voxel_size` ``(dz, dy, dx)``
and is validated in one place, :func:`check_voxel_size`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .outputs import atomic_file

__all__ = ["Volume", "read_volume", "write_volume", "check_voxel_size", "parse_voxel_size"]

#: Input dtypes the contract accepts.
INPUT_DTYPES = (np.uint8, np.uint16, np.int16, np.float32)
#: Length units understood in TIFF metadata, as mm per unit.
UNIT_TO_MM = {
    "mm": 1.0, "millimeter": 1.0, "millimetre": 1.0,
    "um": 1e-3, "µm": 1e-3, "\\u00b5m": 1e-3, "micron": 1e-3, "microns": 1e-3, "micrometer": 1e-3,
    "micrometre": 1e-3, "cm": 10.0, "centimeter": 10.0, "m": 1000.0, "meter": 1000.0, "nm": 1e-6,
}


@dataclass
class Volume:
    """A CT volume and its voxel size.

    Attributes
    ----------
    data : ndarray, shape (nz, ny, nx)
        Grey values (may be a read-only memory map).
    voxel_size : tuple of 3 floats
        ``(dz, dy, dx)`` in mm.
    path : Path or None
        Where it was read from.
    voxel_size_source : str
        ``'option'``, ``'metadata'`` or ``'default'``.
    """

    data: np.ndarray
    voxel_size: tuple[float, float, float]
    path: Path | None = None
    voxel_size_source: str = "option"

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.data.shape)

    @property
    def extent_mm(self) -> tuple[float, float, float]:
        """Physical size ``(nz*dz, ny*dy, nx*dx)``."""
        return tuple(n * d for n, d in zip(self.data.shape, self.voxel_size))


def check_voxel_size(value, *, name: str = "voxel_size") -> tuple[float, float, float]:
    """Validate a voxel size and return it as ``(dz, dy, dx)``.

    Parameters
    ----------
    value : float or sequence of 3 floats
        Isotropic size, or ``(dz, dy, dx)``.
    name : str
        How the argument is named in the error message.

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
    """Parse the command-line form ``MM`` or ``Z,Y,X``."""
    try:
        vals = [float(v) for v in str(text).split(",")]
    except ValueError:
        raise InputError(f"--voxel-size: {text!r} is not a number or Z,Y,X") from None
    return check_voxel_size(vals, name="--voxel-size")


def _natural_key(p: Path):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", p.name)]


def _metadata_voxel_size(tif) -> tuple[float, float, float] | None:
    """Voxel size in mm from ImageJ metadata and resolution tags, if a length unit is given."""
    ij = tif.imagej_metadata or {}
    unit = str(ij.get("unit", "")).strip().lower()
    scale = UNIT_TO_MM.get(unit)
    page = tif.pages[0]
    tags = page.tags
    if scale is None:
        res_unit = tags.get("ResolutionUnit")
        # TIFF ResolutionUnit 3 = centimetre; 2 = inch (not used by CT software for voxels).
        if res_unit is not None and int(res_unit.value) == 3 and not ij:
            scale = 10.0
    if scale is None:
        return None

    def pitch(tag):
        t = tags.get(tag)
        if t is None:
            return None
        num, den = t.value
        if num == 0:
            return None
        return den / num * scale

    dx, dy = pitch("XResolution"), pitch("YResolution")
    if dx is None or dy is None:
        return None
    dz = float(ij["spacing"]) * scale if "spacing" in ij else dx
    vals = (dz, dy, dx)
    if not all(math.isfinite(v) and v > 0 for v in vals):
        return None
    return vals


def _check_array(data: np.ndarray, where: str) -> None:
    if data.ndim == 4 and data.shape[-1] in (3, 4):
        raise InputError(f"{where}: is an RGB(A) image {data.shape}; expected a grey-value stack")
    if data.ndim != 3:
        raise InputError(f"{where}: is {data.ndim}-D with shape {data.shape}; expected a 3-D stack (z, y, x)")
    if data.dtype.type not in INPUT_DTYPES:
        raise InputError(
            f"{where}: dtype {data.dtype} is not supported (expected uint8, uint16, int16 or float32)"
        )
    if min(data.shape) < 1:
        raise InputError(f"{where}: has no voxels (shape {data.shape})")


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


def _read_pages(read, n, page_ndim, progress, step=16):
    """Slices ``0 .. n - 1`` read ``step`` at a time by ``read(a, b)``, as one (n, ...) array."""
    out = None
    for a in range(0, n, step):
        b = min(a + step, n)
        part = np.asarray(read(a, b))
        if part.ndim == page_ndim:  # a single slice comes without its z axis
            part = part[None]
        if out is None:
            out = np.empty((n,) + part.shape[1:], dtype=part.dtype)
        out[a:b] = part
        if progress is not None:
            progress(b, n)
    return out


def read_volume(path, *, voxel_size=None, flip_z: bool = False, mmap: bool = True, crop=None,
                progress=None) -> Volume:
    """Read a CT volume.

    Parameters
    ----------
    path : path-like
        A multi-page TIFF, or a folder of single-slice TIFFs (natural sort order).
    voxel_size : float or (dz, dy, dx), optional
        In mm; wins over the file's metadata.
    flip_z : bool, optional
        Reverse the slice order (when slice 0 is the top).
    mmap : bool, optional
        Memory-map the file where it allows (uncompressed, contiguous): nothing
        is read until used, so a stack larger than memory can be cropped.
    crop : tuple of up to 3 slices (z, y, x), optional
        Part of the volume to read (indices after `flip_z`). A memory-mapped
        file is cropped without reading; otherwise only the slices (pages or
        files) inside the crop are read.
    progress : callable, optional
        ``progress(done, total)`` as slices (files or pages) are read; not
        called for a memory-mapped file (nothing is read).

    Returns
    -------
    Volume

    Raises
    ------
    InputError
        Missing file, no pages, not 3-D, RGB, an unsupported dtype, an empty
        crop, NaNs, or no voxel size in the metadata nor given.
    """
    import tifffile

    path = Path(path)
    where = f"volume {path}"
    if not path.exists():
        raise InputError(f"{where}: no such file or folder")
    meta_vs = None

    def z_range(nz):
        z_only = (tuple(crop)[0],) if crop is not None else None
        z0, z1 = _resolve_crop(z_only, (nz, 1, 1), where)[0]
        return (nz - z1, nz - z0) if flip_z else (z0, z1)

    if path.is_dir():
        files = sorted(
            (p for p in path.iterdir() if p.suffix.lower() in (".tif", ".tiff")), key=_natural_key
        )
        if not files:
            raise InputError(f"{where}: folder holds no .tif files")
        try:
            with tifffile.TiffFile(files[0]) as tif:
                meta_vs = _metadata_voxel_size(tif)
                first_shape = tif.series[0].shape
            z0, z1 = z_range(len(files))
            data = _read_pages(lambda a, b: tifffile.imread([str(f) for f in files[z0 + a:z0 + b]]),
                               z1 - z0, len(first_shape), progress)
        except (tifffile.TiffFileError, ValueError, OSError) as err:
            raise InputError(f"{where}: cannot read the slices ({err})") from None
    else:
        try:
            with tifffile.TiffFile(path) as tif:
                if len(tif.pages) == 0:
                    raise InputError(f"{where}: TIFF has no pages")
                meta_vs = _metadata_voxel_size(tif)
                series = tif.series[0]
                data = None
                if mmap and series.dataoffset is not None:
                    try:
                        data = tifffile.memmap(path, mode="r")
                    except (ValueError, OSError):
                        data = None
                if data is None:
                    shp = series.shape
                    if crop is not None and len(shp) == 3 and len(series.pages) == shp[0]:
                        z0, z1 = z_range(shp[0])
                        data = _read_pages(lambda a, b: tif.asarray(key=range(z0 + a, z0 + b), series=0),
                                           z1 - z0, 2, progress)
                        crop = (slice(None),) + tuple(crop)[1:]
                        flip_crop_done = True
                    elif len(shp) == 3 and len(series.pages) == shp[0]:
                        data = _read_pages(lambda a, b: tif.asarray(key=range(a, b), series=0), shp[0], 2, progress)
                    else:
                        data = series.asarray()
        except InputError:
            raise
        except (tifffile.TiffFileError, ValueError, OSError, IndexError) as err:
            raise InputError(f"{where}: not a readable TIFF ({err})") from None
    if data.ndim == 4 and data.shape[1] in (3, 4) and data.shape[-1] not in (3, 4):
        raise InputError(f"{where}: has several channels {data.shape}; expected a grey-value stack")
    _check_array(data, where)
    if flip_z:
        data = data[::-1]
    if crop is not None:
        if path.is_dir() or "flip_crop_done" in locals():
            crop = (slice(None),) + tuple(crop)[1:]
        (z0, z1), (y0, y1), (x0, x1) = _resolve_crop(crop, data.shape, where)
        data = data[z0:z1, y0:y1, x0:x1]
    if data.dtype.kind == "f" and not np.all(np.isfinite(data)):
        raise InputError(f"{where}: float volume contains NaN or infinite values")
    if voxel_size is not None:
        vs, source = check_voxel_size(voxel_size, name="--voxel-size"), "option"
    elif meta_vs is not None:
        vs, source = check_voxel_size(meta_vs, name=f"{where} metadata voxel size"), "metadata"
    else:
        raise InputError(f"{where}: no voxel size in the TIFF metadata; give --voxel-size MM")
    return Volume(data=data, voxel_size=vs, path=path, voxel_size_source=source)


def write_volume(path, data, *, voxel_size, compress: bool = False) -> Path:
    """Write a 3-D stack as an ImageJ TIFF with its voxel size in mm.

    Parameters
    ----------
    path : path-like
    data : ndarray (nz, ny, nx) of uint8, uint16 or float32
    voxel_size : float or (dz, dy, dx)
        In mm; stored as ImageJ ``spacing`` and resolution tags with unit mm.
    compress : bool, optional
        zlib compression (smaller file, but it cannot be memory-mapped).
    """
    import tifffile

    vs = check_voxel_size(voxel_size)
    data = np.asarray(data)
    if data.ndim != 3:
        raise InputError(f"volume {path}: data is {data.ndim}-D with shape {data.shape}; expected 3-D")
    if data.dtype.type not in (np.uint8, np.uint16, np.float32):
        raise InputError(f"volume {path}: cannot write dtype {data.dtype} (uint8, uint16 or float32)")
    with atomic_file(path, what="volume") as tmp:
        tifffile.imwrite(
            tmp, data, imagej=True, photometric="minisblack",
            resolution=(1.0 / vs[2], 1.0 / vs[1]),
            metadata={"spacing": vs[0], "unit": "mm", "axes": "ZYX"},
            compression="zlib" if compress else None,
        )
    return Path(path)

