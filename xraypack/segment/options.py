"""Validated input of the scan pipeline: the volume, its voxel size and the options.

Every check raises :class:`~xraypack.errors.InputError` with one line naming
the argument and the problem.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..volume import Volume, check_voxel_size, read_volume

__all__ = ["Hints", "volume_input", "check_options", "check_hints", "check_slab_options"]

#: Rod models the geometry knows.
ROD_SHAPES = ("cylinder", "spherocylinder")


@dataclass(frozen=True)
class Hints:
    """What the user said of the scan, in mm (None: to be found from the data)."""

    rod_diameter: float | None
    rod_length: float | None
    top_cut: float | None
    container_radius: float | None
    center_yx: tuple | None


def positive(value: object, name: str) -> float | None:
    """`value` as a positive finite float (None stays None); InputError naming `name` otherwise.

    Parameters
    ----------
    value : float, str or None
        A length in mm, or anything ``float`` takes.
    name : str
        Names the input in errors.

    Returns
    -------
    float or None
        The value in mm; None for None.

    Raises
    ------
    InputError
        When `value` is not a number, or not finite and positive.
    """
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: {value!r} is not a number") from None
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"{name}: must be a positive length in mm, got {value!r}")
    return v


def volume_input(volume: Volume | np.ndarray | str | os.PathLike,
                 voxel_size: float | tuple[float, float, float] | None) -> tuple:
    """``(data, spacing, where)`` of a path, a :class:`~xraypack.volume.Volume` or an array with `voxel_size`.

    Parameters
    ----------
    volume : path-like, Volume, array_like or Dask array
        A path is read with :func:`~xraypack.volume.read_volume`.
    voxel_size : float or (dz, dy, dx), optional
        In mm; wins over the voxel size of a path or a Volume, needed for an array.

    Returns
    -------
    data : ndarray, memory map, lazy stack or Dask array
        Keeps its type; anything else becomes an ndarray.
    spacing : (dz, dy, dx)
    where : str
        Names the volume in errors.
    """
    if isinstance(volume, (str, os.PathLike)):
        vs = check_voxel_size(voxel_size) if voxel_size is not None else None
        volume, voxel_size = read_volume(volume, voxel_size=vs), None
    if isinstance(volume, Volume):
        data, vs = volume.data, check_voxel_size(voxel_size if voxel_size is not None else volume.voxel_size)
        where = f"volume {volume.path}" if volume.path is not None else "volume"
    else:
        if voxel_size is None:
            raise InputError("voxel_size: needed when the volume is a bare array")
        data, vs = volume, check_voxel_size(voxel_size)
        where = "volume"
    if not hasattr(data, "shape") or not hasattr(data, "dtype"):
        data = np.asarray(data)
    if len(data.shape) != 3:
        raise InputError(f"{where}: is {len(data.shape)}-D with shape {tuple(data.shape)}; "
                         "expected a 3-D stack (z, y, x)")
    return data, vs, where


def check_options(shape_zyx: tuple[float, ...], vs: tuple[float, float, float], *, shape: str,
                  rod_diameter: float | None, rod_length: float | None, top_cut: float | None,
                  container_radius: float | None, container_center: object) -> Hints:
    """Validated hints; InputError naming the bad one.

    Parameters
    ----------
    shape_zyx : (nz, ny, nx)
        Shape of the volume, in voxels.
    vs : (dz, dy, dx)
        Voxel size, in mm.
    shape : {'cylinder', 'spherocylinder'}
        Rod model.
    rod_diameter, rod_length, top_cut, container_radius : float or None
        Hints in mm; None to find them from the data.
    container_center : (x, y) or None
        Container axis, in mm.

    Returns
    -------
    Hints
        The hints as floats in mm, the centre as ``(y, x)``.

    Raises
    ------
    InputError
        When `shape` is unknown, a length is not positive, `top_cut` is above
        the volume, a spherocylinder's `rod_length` is below `rod_diameter`, or
        `container_center` is not two finite numbers.
    """
    if shape not in ROD_SHAPES:
        raise InputError(f"shape: {shape!r} is not 'cylinder' or 'spherocylinder'")
    d_hint = positive(rod_diameter, "rod_diameter")
    l_hint = positive(rod_length, "rod_length")
    cut = positive(top_cut, "top_cut")
    r_hint = positive(container_radius, "container_radius")
    height = shape_zyx[0] * vs[0]
    if cut is not None and cut > height:
        raise InputError(f"top_cut: {cut:g} mm is above the top of the volume ({height:g} mm)")
    if d_hint is not None and l_hint is not None and l_hint < d_hint and shape == "spherocylinder":
        raise InputError(f"rod_length: {l_hint:g} mm is shorter than rod_diameter {d_hint:g} mm")
    center_yx = None
    if container_center is not None:
        cc = np.asarray(container_center, dtype=np.float64).reshape(-1)
        if cc.size != 2 or not np.isfinite(cc).all():
            raise InputError(f"container_center: expected two numbers (x, y) in mm, got {container_center!r}")
        center_yx = (float(cc[1]), float(cc[0]))
    return Hints(d_hint, l_hint, cut, r_hint, center_yx)


def check_hints(hints: Hints, radius: float, height: float) -> None:
    """InputError when a rod hint does not fit in a container of `radius` and `height` (mm).

    Parameters
    ----------
    hints : Hints
        The user's hints, in mm.
    radius, height : float
        Container radius and height, in mm.

    Raises
    ------
    InputError
        When ``rod_diameter >= 2 radius`` or `rod_length` exceeds the
        container's diagonal ``hypot(2 radius, height)``.
    """
    d, L = hints.rod_diameter, hints.rod_length
    if d is not None and d >= 2 * radius:
        raise InputError(f"rod_diameter: {d:g} mm does not fit in the container (diameter {2 * radius:g} mm)")
    diag = math.hypot(2 * radius, height)
    if L is not None and L > diag:
        raise InputError(f"rod_length: {L:g} mm does not fit in the container "
                         f"(radius {radius:g} mm, height {height:g} mm)")


def check_slab_options(chunk_size: int | None, overlap: int | None, workers: int | None,
                       labels: str | os.PathLike | None) -> Path | None:
    """Validated ``chunk_size``, ``overlap``, ``workers`` and the label volume's path (or None).

    Parameters
    ----------
    chunk_size, overlap : int or None
        Slab height and overlap, in slices (`overlap` may be 0).
    workers : int or None
        Number of processes.
    labels : path-like or None
        Where to write the label volume.

    Returns
    -------
    Path or None
        `labels` as a Path; None for None.

    Raises
    ------
    InputError
        When a count is not a whole number (or is below 1; below 0 for
        `overlap`), or `labels` does not end in .npy, .tif or .tiff or its
        folder does not exist.
    """
    for name, v in (("chunk_size", chunk_size), ("overlap", overlap), ("workers", workers)):
        least = 0 if name == "overlap" else 1
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least):
            unit = "processes" if name == "workers" else "slices"
            raise InputError(f"{name}: must be a positive whole number of {unit}, got {v!r}")
    if labels is None:
        return None
    path = Path(labels)
    if path.suffix.lower() not in (".npy", ".tif", ".tiff"):
        raise InputError(f"labels {path}: must end in .npy, .tif or .tiff")
    if not path.parent.is_dir():
        raise InputError(f"labels {path}: folder {path.parent} does not exist")
    return path
