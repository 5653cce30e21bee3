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

A container that stands tilted in the scanner has its frame's z along its
axis, not along the volume's: the grid is then a :class:`FrameGrid` with a
``rotation`` ``M`` (metadata ``volume_rotation``, nine numbers row by row),
and the centre is ``(x0, y0, z0) + M ((i + 0.5) dx, (j + 0.5) dy, (k + 0.5) dz)``.
The label volume and the grey values stay on the scanner's voxels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .errors import InputError
from .rodtable import RodTable
from .synth.grid import Grid

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["FrameGrid", "voxel_grid", "grid_meta"]

IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@dataclass(frozen=True)
class FrameGrid(Grid):
    """A :class:`~xraypack.synth.Grid` whose voxel axes may be turned against the container frame.

    Attributes
    ----------
    rotation : 3 x 3 nested tuple
        ``M``: its columns are the volume's x, y and z directions in the
        table's frame; the identity for an upright container. ``origin`` is
        still the outer corner of voxel (0, 0, 0) in the table's frame.
    """

    rotation: tuple = IDENTITY

    def __post_init__(self):
        super().__post_init__()
        m = np.asarray(self.rotation, dtype=np.float64)
        if m.shape != (3, 3) or not np.all(np.isfinite(m)) or not np.allclose(m @ m.T, np.eye(3), atol=1e-6):
            raise InputError(f"rotation: expected a 3 x 3 rotation matrix, got {self.rotation!r}")
        object.__setattr__(self, "rotation", tuple(tuple(float(v) for v in row) for row in m))

    @property
    def rotated(self) -> bool:
        """Whether the volume's axes are turned against the frame's."""
        return not np.allclose(np.asarray(self.rotation), np.eye(3), rtol=0, atol=1e-15)

    def to_mm(self, index: ArrayLike) -> np.ndarray:
        """Voxel indices ``(..., 3)`` ``(k, j, i)`` to ``(x, y, z)`` mm of the container frame."""
        if not self.rotated:
            return super().to_mm(index)
        idx = np.asarray(index, dtype=np.float64)
        v = ((idx + 0.5) * np.asarray(self.voxel_size))[..., ::-1]
        return np.asarray(self.origin)[::-1] + v @ np.asarray(self.rotation).T

    def to_index(self, points: ArrayLike) -> np.ndarray:
        """Points ``(..., 3)`` ``(x, y, z)`` mm to fractional ``(k, j, i)``: the inverse of :meth:`to_mm`."""
        if not self.rotated:
            return super().to_index(points)
        w = np.asarray(points, dtype=np.float64) - np.asarray(self.origin)[::-1]
        v = (w @ np.asarray(self.rotation))[..., ::-1]
        return v / np.asarray(self.voxel_size) - 0.5

    def centres(self, axis: int) -> np.ndarray:
        """Voxel-centre coordinates along one array axis (an unrotated grid only)."""
        if self.rotated:
            raise InputError("grid: its voxel axes are turned against the container frame (a tilted container), "
                             "so a voxel row has no single frame coordinate; use to_mm")
        return super().centres(axis)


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


def _from_table(table: RodTable) -> FrameGrid:
    where = "rod table"
    missing = [k for k in ("volume_shape", "volume_origin", "voxel_size") if k not in table.meta]
    if missing:
        raise InputError(f"{where}: no {missing[0]} metadata, so no voxel grid (tables written by "
                         "xraypack segment and the bundled samples have it; else give the segmentation result)")
    shape = tuple(int(v) for v in _numbers(table.meta["volume_shape"], 3, "volume_shape", where))
    rot = IDENTITY
    if "volume_rotation" in table.meta:
        m = _numbers(table.meta["volume_rotation"], 9, "volume_rotation", where)
        rot = (m[0:3], m[3:6], m[6:9])
    return FrameGrid(shape=shape, voxel_size=_numbers(table.meta["voxel_size"], 3, "voxel_size", where),
                     origin=_numbers(table.meta["volume_origin"], 3, "volume_origin", where), rotation=rot)


def _from_report(report: dict) -> FrameGrid:
    from .segment.container import axis_rotation

    try:
        c = report["container"]
        o = np.array([float(c["center_x"]), float(c["center_y"]), float(c["floor"])])
        r = axis_rotation(c.get("axis", (1.0, 0.0, 0.0)))
        shape, vs = tuple(report["shape"]), tuple(report["voxel_size"])
    except (KeyError, TypeError, ValueError):
        raise InputError("segmentation report: no shape, voxel_size and container (center_y, center_x, "
                         "floor), so no voxel grid") from None
    # frame = R^T (volume - O): the corner of voxel 0 is at -R^T O, and M = R^T
    corner = -(r.T @ o)
    return FrameGrid(shape=shape, voxel_size=vs, origin=tuple(corner[::-1]), rotation=tuple(map(tuple, r.T)))


def voxel_grid(source: object) -> FrameGrid:
    """The voxel grid of a segmented volume in the container frame of its rod table.

    Parameters
    ----------
    source : SegmentResult, RodTable or dict
        What :func:`~xraypack.segment.segment_volume` returned (or its
        ``report``); or a rod table with the metadata ``volume_shape``,
        ``volume_origin`` and ``voxel_size`` (and ``volume_rotation`` for a
        tilted container).

    Returns
    -------
    FrameGrid
        ``shape``, ``voxel_size`` ``(dz, dy, dx)``, ``origin`` ``(z0, y0,
        x0)`` in mm and ``rotation``; :meth:`FrameGrid.to_mm` maps voxel
        indices ``(k, j, i)`` to ``(x, y, z)`` in the table's frame and
        :meth:`FrameGrid.to_index` maps back.

    Raises
    ------
    InputError
        A table without that metadata, or a report without the container.

    Examples
    --------
    >>> from xraypack.rodtable import read_rod_table
    >>> from xraypack.samples import DEMO
    >>> grid = voxel_grid(read_rod_table(DEMO.rods))
    >>> bool(np.allclose(grid.to_index(grid.to_mm([0, 0, 0])), 0.0))
    True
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
    grid : Grid or FrameGrid
        The voxel grid of a volume in the container frame.

    Returns
    -------
    dict
        ``volume_shape`` ``[nz, ny, nx]`` and ``volume_origin`` ``[z0, y0, x0]`` (mm);
        ``volume_rotation`` (nine numbers, row by row) when the grid is rotated.
    """
    out = {"volume_shape": [int(n) for n in grid.shape], "volume_origin": [float(v) for v in grid.origin]}
    if isinstance(grid, FrameGrid) and grid.rotated:
        out["volume_rotation"] = [float(v) for row in grid.rotation for v in row]
    return out
