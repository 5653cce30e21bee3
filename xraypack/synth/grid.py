"""The voxel grid of a rendered volume and its exact mapping to the container frame.

A :class:`Grid` is a shape ``(nz, ny, nx)``, a voxel size ``(dz, dy, dx)`` in mm
and an origin ``(z0, y0, x0)`` in mm: the outer corner of voxel ``(0, 0, 0)``.
Voxel ``(k, j, i)`` is the box

    ``z0 + k dz <= z < z0 + (k + 1) dz`` (likewise y with j, x with i)

in the container frame of the rod table (origin on the container axis at the
inner floor, z up), so its centre is at
``(x, y, z) = (x0 + (i + 0.5) dx, y0 + (j + 0.5) dy, z0 + (k + 0.5) dz)``.
Array axis 0 is z, 1 is y, 2 is x; all three increase with the index.

:func:`default_grid` puts the container axis at the centre of the x-y plane
(``x0 = -nx dx / 2``, ``y0 = -ny dy / 2``) and the floor ``z = 0`` on a voxel
face: the bottom face of slice 0 when there is no floor (``z0 = 0``), or
``floor + margin`` above the bottom of the volume when there is one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..rodtable import RodTable
from ..volume import check_voxel_size

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["Grid", "default_grid", "rod_bounds"]


@dataclass(frozen=True)
class Grid:
    """Shape, voxel size and origin of a volume in the container frame.

    Attributes
    ----------
    shape : (nz, ny, nx) tuple of int
        Voxels.
    voxel_size : (dz, dy, dx) tuple of float
        mm (checked by :func:`xraypack.volume.check_voxel_size`).
    origin : (z0, y0, x0) tuple of float
        mm, the outer corner of voxel (0, 0, 0).

    Raises
    ------
    InputError
        A shape not of three positive counts, an origin not of three finite
        numbers, or a bad voxel size.
    """

    shape: tuple[int, int, int]
    voxel_size: tuple[float, float, float]
    origin: tuple[float, float, float]

    def __post_init__(self):
        shape = tuple(int(n) for n in self.shape)
        if len(shape) != 3 or min(shape) < 1:
            raise InputError(f"shape: expected three positive voxel counts (nz, ny, nx), got {self.shape!r}")
        origin = tuple(float(v) for v in np.asarray(self.origin, dtype=float).reshape(-1))
        if len(origin) != 3 or not all(math.isfinite(v) for v in origin):
            raise InputError(f"origin: expected three finite numbers (z0, y0, x0) in mm, got {self.origin!r}")
        object.__setattr__(self, "shape", shape)
        object.__setattr__(self, "voxel_size", check_voxel_size(self.voxel_size))
        object.__setattr__(self, "origin", origin)

    @property
    def lower(self) -> np.ndarray:
        """(x, y, z) of the lower corner of the volume, mm."""
        return np.array(self.origin[::-1])

    @property
    def upper(self) -> np.ndarray:
        """(x, y, z) of the upper corner of the volume, mm."""
        return np.array([o + n * d for o, n, d in zip(self.origin, self.shape, self.voxel_size)][::-1])

    def centres(self, axis: int) -> np.ndarray:
        """Voxel-centre coordinates along one array axis.

        Parameters
        ----------
        axis : int
            0 = z, 1 = y, 2 = x.

        Returns
        -------
        (n,) ndarray
            mm, in the container frame.
        """
        return self.origin[axis] + (np.arange(self.shape[axis]) + 0.5) * self.voxel_size[axis]

    def to_mm(self, index: ArrayLike) -> np.ndarray:
        """Voxel indices to points of the container frame.

        Parameters
        ----------
        index : (..., 3) array_like
            ``(k, j, i)``, may be fractional (a whole number is a voxel centre).

        Returns
        -------
        (..., 3) ndarray
            ``(x, y, z)`` in mm.
        """
        idx = np.asarray(index, dtype=np.float64)
        zyx = np.asarray(self.origin) + (idx + 0.5) * np.asarray(self.voxel_size)
        return zyx[..., ::-1]

    def to_index(self, points: ArrayLike) -> np.ndarray:
        """Points of the container frame to fractional voxel indices: the inverse of :meth:`to_mm`.

        Parameters
        ----------
        points : (..., 3) array_like
            ``(x, y, z)`` in mm.

        Returns
        -------
        (..., 3) ndarray
            ``(k, j, i)``; a voxel centre maps to whole numbers.
        """
        zyx = np.asarray(points, dtype=np.float64)[..., ::-1]
        return (zyx - np.asarray(self.origin)) / np.asarray(self.voxel_size) - 0.5


def rod_bounds(table: RodTable) -> tuple[np.ndarray, np.ndarray]:
    """Exact axis-aligned bounding boxes of every rod.

    A flat-ended cylinder reaches ``a sqrt(1 - u_i^2)`` beyond its end centres
    along axis i; a spherocylinder reaches ``a``.

    Parameters
    ----------
    table : RodTable

    Returns
    -------
    lower, upper : (N, 3) ndarray
        ``(x, y, z)`` corners, in the table's units.
    """
    p, q = table.endpoints()
    a = 0.5 * table.diameters[:, None]
    if table.shape == "cylinder":
        reach = a * np.sqrt(np.clip(1.0 - table.axes**2, 0.0, 1.0))
    else:
        reach = np.broadcast_to(a, p.shape)
    return np.minimum(p, q) - reach, np.maximum(p, q) + reach


def default_grid(table: RodTable, voxel_size: float | tuple[float, float, float], *,
                 margin: float | None = None, wall: float = 0.0,
                 floor: float | None = None) -> Grid:
    """The grid that holds the container (and its wall and floor) and every rod.

    Parameters
    ----------
    table : RodTable
    voxel_size : float or (dz, dy, dx)
        mm.
    margin : float, optional
        Air around the outside (mm) laterally, above, and below the floor when
        there is one; default two voxels.
    wall, floor : float, optional
        Container wall and floor thickness, mm (default no wall; `floor`
        defaults to `wall`).

    Returns
    -------
    Grid
        The container axis at the centre of the x-y plane; ``z = 0`` (the
        inner floor) on a voxel face: the bottom of slice 0 when there is no
        floor and no rod reaches more than half a voxel below it. A periodic box gets exactly the box
        ``[-S/2, S/2]^2 x [0, S]``, rounded up to whole voxels.
    """
    vs = check_voxel_size(voxel_size)
    dz, dy, dx = vs
    if table.is_periodic:
        size = float(table.meta["box_size"])
        nz, ny, nx = (max(1, math.ceil(size / d - 1e-9)) for d in vs)
        return Grid((nz, ny, nx), vs, (0.0, -0.5 * ny * dy, -0.5 * nx * dx))
    wall = float(wall or 0.0)
    floor = wall if floor is None else float(floor)
    if margin is None:
        margin_xy, margin_z = 2 * max(dx, dy), 2 * dz
    else:
        margin_xy = margin_z = float(margin)
    if table.n:
        lo, hi = rod_bounds(table)
        reach_xy = float(np.max(np.abs(np.concatenate([lo[:, :2], hi[:, :2]]))))
        bottom, top = float(lo[:, 2].min()), float(hi[:, 2].max())
    else:
        reach_xy, bottom, top = 0.0, 0.0, 0.0
    half_x = max(table.container_radius + wall, reach_xy) + margin_xy
    nx = math.ceil(2 * half_x / dx - 1e-9)
    ny = math.ceil(2 * half_x / dy - 1e-9)
    if floor > 0:
        below = max(floor, -bottom) + margin_z
    else:
        # a rod reaching less than half a voxel below the floor (a simulation's
        # soft contact) keeps z = 0 at the bottom of slice 0; its sliver is cut
        below = -bottom if -bottom > 0.5 * dz else 0.0
    z0 = -math.ceil(below / dz - 1e-9) * dz
    z_top = max(table.container_height, top) + margin_z
    nz = math.ceil((z_top - z0) / dz - 1e-9)
    return Grid((nz, ny, nx), vs, (z0, -0.5 * ny * dy, -0.5 * nx * dx))
