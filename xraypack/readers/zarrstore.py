"""zarr arrays and OME-Zarr images (needs the optional zarr: ``pip install 'xraypack[zarr]'``).

Read lazily: the volume is a view that reads only the chunks a slice covers,
so the chunked segmentation reads it slab by slab. For OME-Zarr the first
(full-resolution) dataset of the ``multiscales`` metadata is read, and its
voxel size is the ``scale`` transform of the z, y, x axes in their units.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..errors import InputError
from .common import LazyStack, Source, check_dtype, check_grey_shape, unit_to_mm

__all__ = ["read_zarr", "is_zarr"]


def is_zarr(path: Path) -> bool:
    """True when the folder `path` is a zarr store (array or group, v2 or v3).

    Parameters
    ----------
    path : Path
        A folder (or anything else: then False).

    Returns
    -------
    bool
        Whether it ends in ``.zarr`` or holds ``zarr.json``, ``.zarray`` or ``.zgroup``.
    """
    return path.is_dir() and (path.suffix.lower() == ".zarr" or any(
        (path / m).exists() for m in ("zarr.json", ".zarray", ".zgroup")))


def _multiscales(attrs: dict):
    ms = attrs.get("multiscales")
    if ms is None and isinstance(attrs.get("ome"), dict):
        ms = attrs["ome"].get("multiscales")
    return ms[0] if isinstance(ms, list) and ms and isinstance(ms[0], dict) else None


def _scale(transforms) -> list | None:
    for t in transforms or ():
        if isinstance(t, dict) and t.get("type") == "scale":
            return [float(v) for v in t.get("scale", ())]
    return None


def _ome(group, ms: dict, where: str):
    """``(array, its z, y, x axes, voxel size, why none)`` of an OME-Zarr multiscale image."""
    try:
        first = ms["datasets"][0]
        arr = group[first["path"]]
    except (KeyError, IndexError, TypeError):
        raise InputError(f"{where}: its OME-Zarr multiscales metadata names no readable dataset") from None
    axes = ms.get("axes") or [{"name": n} for n in "tczyx"[-len(arr.shape):]]
    axes = [a if isinstance(a, dict) else {"name": str(a)} for a in axes]
    if len(axes) != len(arr.shape):
        raise InputError(f"{where}: its OME-Zarr axes {[a.get('name') for a in axes]} do not match the "
                         f"shape {arr.shape}")
    space = [i for i, a in enumerate(axes) if a.get("type") == "space" or
             (a.get("type") is None and a.get("name") in ("z", "y", "x"))]
    for i, a in enumerate(axes):
        if i not in space and arr.shape[i] > 1:
            raise InputError(f"{where}: has {arr.shape[i]} values along its {a.get('type') or a.get('name')} "
                             f"axis {a.get('name')!r}; expected one grey-value channel and time point")
    if len(space) != 3:
        raise InputError(f"{where}: has {len(space)} space axes; expected a 3-D stack (z, y, x)")
    scale = _scale(first.get("coordinateTransformations"))
    outer = _scale(ms.get("coordinateTransformations"))
    vs, why = None, "its OME-Zarr metadata has no scale"
    if scale is not None and len(scale) == len(axes):
        if outer is not None and len(outer) == len(axes):
            scale = [a * b for a, b in zip(scale, outer)]
        units = [axes[i].get("unit") for i in space]
        mm = [unit_to_mm(u) for u in units]
        if None in mm:
            why = f"its OME-Zarr space axes have no length units ({units})"
        else:
            vals = tuple(scale[i] * m for i, m in zip(space, mm))
            if all(math.isfinite(v) and v > 0 for v in vals):
                vs, why = vals, ""
            else:
                why = f"its OME-Zarr scale {vals} mm is not positive"
    return arr, tuple(space), vs, why


def _arrays(group, prefix=""):
    out = []
    for name, arr in group.arrays():
        if len(arr.shape) >= 3:
            out.append(f"{prefix}{name}")
    for name, sub in group.groups():
        out += _arrays(sub, f"{prefix}{name}/")
    return out


def read_zarr(path: Path, where: str, *, dataset: str | None = None) -> Source:
    """A zarr array or OME-Zarr image as a :class:`Source` read on demand.

    Parameters
    ----------
    path : Path
        The store (a folder).
    where : str
        How the volume is named in errors.
    dataset : str, optional
        The array inside a group (default: the OME-Zarr image's first scale, or the only 3-D array).

    Returns
    -------
    Source
        A lazy view; the voxel size from the multiscales metadata.

    Raises
    ------
    InputError
        No zarr, no such array or several 3-D ones, an unreadable store.
    """
    try:
        import zarr
    except ImportError:
        raise InputError(f"{where}: reading zarr needs zarr: pip install 'xraypack[zarr]'") from None
    try:
        node = zarr.open(store=str(path), mode="r")
    except Exception as err:  # zarr raises many kinds for a folder that is not a store
        raise InputError(f"{where}: not a readable zarr store ({' '.join(str(err).split())})") from None
    fmt = "zarr"
    if dataset is not None:
        if isinstance(node, zarr.Array):
            raise InputError(f"{where}: is one array; it has no dataset {dataset!r}")
        try:
            node = node[str(dataset).strip("/")]
        except KeyError:
            listing = ", ".join(_arrays(node)[:6]) or "none"
            raise InputError(f"{where}: has no dataset {dataset!r} (3-D arrays in it: {listing})") from None
    vs, why = None, "a zarr array holds no voxel size (not OME-Zarr)"
    if isinstance(node, zarr.Group):
        ms = _multiscales(dict(node.attrs))
        if ms is not None:
            arr, axes, vs, why = _ome(node, ms, where)
            fmt = "OME-Zarr"
        else:
            found = _arrays(node)
            if len(found) != 1:
                raise InputError(f"{where}: holds {len(found)} 3-D arrays ({', '.join(found[:6])}); give "
                                 "--dataset PATH" if found else f"{where}: holds no 3-D array")
            arr = node[found[0]]
            axes = None
    else:
        arr, axes = node, None
    if axes is None:
        axes = tuple(i for i, n in enumerate(arr.shape) if n != 1)
        if len(axes) != 3:
            check_grey_shape(tuple(arr.shape[i] for i in axes) or arr.shape, where)
    shape = check_grey_shape(tuple(arr.shape[i] for i in axes), where)
    read_as, note = check_dtype(arr.dtype, where)
    try:
        stored, total = int(arr.nchunks_initialized), int(arr.nchunks)
    except (AttributeError, TypeError, ValueError):
        stored = total = None
    if stored is not None and stored < total:
        raise InputError(f"{where}: stores {stored} of its {total} chunks (the rest would read as the fill "
                         "value): incomplete")
    data = LazyStack(arr, axes, dtype=read_as, name=where)
    return Source(shape, read_as, fmt, vs, array=data, note=note, no_voxel_size=why)
