"""The region of interest of a scan (``segment --roi``), checked against the scanned volume and the container.

The region is given in mm in the container frame (:mod:`xraypack.analyse.window`
parses it); once the frame is known it must lie inside the scanned volume
(to half a voxel) and meet the container.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..analyse.window import Region, Window

if TYPE_CHECKING:
    from ..frame import FrameGrid
    from .container import Container

__all__ = ["ROI_RADIUS", "check_roi", "roi_radius"]

#: ``container_radius_from`` of a scan with no wall in view and a region of interest.
ROI_RADIUS = "region of interest (no wall seen)"
#: Voxels a region may reach beyond the scanned volume's faces.
FACE_SLACK = 0.5


def check_roi(roi: Region, grid: FrameGrid, cont: Container) -> None:
    """Refuse a region reaching out of the scanned volume, or missing the container.

    Parameters
    ----------
    roi : Region
    grid : FrameGrid
        The voxels in the container frame.
    cont : Container
        The container found (its radius, unless no wall was seen).

    Raises
    ------
    InputError
        One line naming the face of the volume the region crosses and by how
        much, or saying that it misses the container.
    """
    idx = grid.to_index(roi.corners())          # (M, 3) fractional k, j, i
    names = ("z", "y", "x")
    for axis in range(3):
        n = grid.shape[axis]
        lo, hi = float(idx[:, axis].min()), float(idx[:, axis].max())
        over = max(-0.5 - lo, hi - (n - 0.5))
        if over > FACE_SLACK:
            vs = grid.voxel_size[axis]
            raise InputError(f"roi: {roi.text()} reaches {over * vs:.4g} mm ({over:.1f} voxels) beyond the "
                             f"scanned volume along the volume's {names[axis]} (container frame, mm; see "
                             "the table's volume_origin)")
    if cont.status != "not seen" and math.isfinite(cont.radius):
        w = Window((roi,))
        if not float(w.volume([cont.radius], [0.0], [math.inf])[0]) > 0:
            raise InputError(f"roi: {roi.text()} lies outside the container (radius {cont.radius:.4g} mm, "
                             "above the floor)")


def roi_radius(roi: Region, grid: FrameGrid) -> float:
    """The radius of the upright cylinder about the frame's axis that holds the region inside the scanned volume.

    Parameters
    ----------
    roi : Region
    grid : FrameGrid
        The voxels in the container frame (an upright grid's box clips the region).

    Returns
    -------
    float
        mm.
    """
    parts = [roi]
    if not grid.rotated:
        (z0, y0, x0), (nz, ny, nx), (dz, dy, dx) = grid.origin, grid.shape, grid.voxel_size
        parts.append(Region("box", (x0, x0 + nx * dx, y0, y0 + ny * dy, z0, z0 + nz * dz)))
    return float(np.nextafter(Window(tuple(parts)).farthest(), math.inf))
