"""Voxel indices of a volume <-> the container frame of its rod table.

The rod table of a scan is in the container frame (origin on the container
axis at the inner floor, z up, mm); the label volume and the grey values are
indexed ``(k, j, i)`` from the volume's corner. :func:`voxel_grid` gives the
:class:`~xraypack.synth.Grid` that maps one to the other, from a segmentation
result or from a rod table that records its volume (``volume_shape``,
``volume_origin`` and ``voxel_size``: the tables written by ``xraypack
segment`` and the bundled samples)::

    grid = voxel_grid(result)
    xyz = grid.to_mm(kji)        # (..., 3) voxel indices -> (x, y, z) mm
    kji = grid.to_index(xyz)     # and back; a voxel centre is a whole number

Voxel ``(k, j, i)`` has its centre at
``(x0 + (i + 0.5) dx, y0 + (j + 0.5) dy, z0 + (k + 0.5) dz)``, with
``(z0, y0, x0)`` the grid's ``origin``: the outer corner of voxel (0, 0, 0).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .errors import InputError
from .rodtable import RodTable

if TYPE_CHECKING:
    from .segment.pipeline import SegmentResult
    from .synth.grid import Grid

__all__ = ["voxel_grid", "grid_meta"]


def _numbers(value, n: int, key: str, where: str) -> tuple:
    """`n` numbers from a metadata value (a list, or the text ``a,b,c``)."""
    try:
        parts = value.split(",") if isinstance(value, str) else np.asarray(value).reshape(-1).tolist()
        out = tuple(float(v) for v in parts)
    except (TypeError, ValueError):
        out = ()
    if len(out) == 1 and key == "voxel_size":
        out = out * 3
    if len(out) != n:
        raise InputError(f"{where}: metadata {key} {value!r} is not {n} numbers")
    return out


def _from_table(table: RodTable) -> Grid:
    from .synth.grid import Grid

    where = "rod table"
    missing = [k for k in ("volume_shape", "volume_origin", "voxel_size") if k not in table.meta]
    if missing:
        raise InputError(f"{where}: no {missing[0]} metadata, so no voxel grid (tables written by "
                         "xraypack segment and the bundled samples have it; else give the segmentation result)")
    shape = tuple(int(v) for v in _numbers(table.meta["volume_shape"], 3, "volume_shape", where))
    return Grid(shape=shape, voxel_size=_numbers(table.meta["voxel_size"], 3, "voxel_size", where),
                origin=_numbers(table.meta["volume_origin"], 3, "volume_origin", where))


def _from_report(report: dict) -> Grid:
    from .synth.grid import Grid

    try:
        c = report["container"]
        return Grid(shape=tuple(report["shape"]), voxel_size=tuple(report["voxel_size"]),
                    origin=(-float(c["floor"]), -float(c["center_y"]), -float(c["center_x"])))
    except (KeyError, TypeError):
        raise InputError("segmentation report: no shape, voxel_size and container (center_y, center_x, "
                         "floor), so no voxel grid") from None


def voxel_grid(source: SegmentResult | RodTable | dict) -> Grid:
    """The voxel grid of a segmented volume in the container frame of its rod table.

    Parameters
    ----------
    source : SegmentResult, RodTable or dict
        What :func:`~xraypack.segment.segment_volume` returned (or its
        ``report``); or a rod table with the metadata ``volume_shape``,
        ``volume_origin`` and ``voxel_size``.

    Returns
    -------
    Grid
        ``shape``, ``voxel_size`` ``(dz, dy, dx)`` and ``origin`` ``(z0, y0,
        x0)`` in mm; :meth:`~xraypack.synth.Grid.to_mm` maps voxel indices
        ``(k, j, i)`` to ``(x, y, z)`` in the table's frame and
        :meth:`~xraypack.synth.Grid.to_index` maps back.

    Raises
    ------
    InputError
        A table without that metadata, or a report without the container.

    Examples
    --------
    >>> from xraypack.rodtable import read_rod_table
    >>> from xraypack.samples import DEMO
    >>> grid = voxel_grid(read_rod_table(DEMO.rods))
    >>> grid.to_index(grid.to_mm([0, 0, 0])).tolist()
    [0.0, 0.0, 0.0]
    """
    if isinstance(source, RodTable):
        return _from_table(source)
    if isinstance(source, dict):
        return _from_report(source)
    report = getattr(source, "report", None)
    if not isinstance(report, dict):
        raise InputError(f"voxel_grid: expected a segmentation result, its report or a rod table, "
                         f"got {type(source).__name__}")
    return _from_report(report)


def grid_meta(grid: Grid) -> dict:
    """The rod-table metadata that records `grid` (read back by :func:`voxel_grid`).

    Parameters
    ----------
    grid : Grid

    Returns
    -------
    dict
        ``volume_shape`` ``[nz, ny, nx]`` and ``volume_origin`` ``[z0, y0, x0]`` (mm).
    """
    return {"volume_shape": [int(n) for n in grid.shape], "volume_origin": [float(v) for v in grid.origin]}
