"""Hints that contradict the volume or the data: refused before the run, or warned with the measured reason.

- A container given by `--container-center` (and `--container-radius`) must
  meet the volume's footprint, and a radius more than :data:`MAX_RADIUS_VIEWS`
  times the footprint's width is refused (a typing slip, not a region of
  interest of a larger container).
- A `--container-radius` that leaves more than :data:`OUTSIDE_SHARE` of the
  material above the threshold outside it is warned of, with the share
  (:func:`warn_outside`); so is a `--container-center` with no wall seen, whose
  container is the field of view's cylinder about it (:func:`.table.to_table`
  leaves the rods centred outside it out of the table).
- A rod length hint shorter than the rod diameter hint gives discs, not rods:
  warned of (refused for spherocylinders, whose length holds both caps).
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .container import ContainerMask
    from .options import Hints

__all__ = ["MAX_RADIUS_VIEWS", "OUTSIDE_SHARE", "check_container_hints", "material_outside", "percent",
           "warn_outside"]

#: Largest given container radius, in widths of the volume's footprint.
MAX_RADIUS_VIEWS = 10.0
#: Share of the material above the threshold that may lie outside a given container radius.
OUTSIDE_SHARE = 0.1

log = logging.getLogger(__name__)


def check_container_hints(shape_zyx: tuple[int, int, int], vs: tuple[float, float, float], hints: Hints) -> None:
    """InputError when the given container misses the volume; a warning for a disc-like rod hint.

    Parameters
    ----------
    shape_zyx : (nz, ny, nx)
        Shape of the volume, in voxels.
    vs : (dz, dy, dx)
        Voxel size, in mm.
    hints : Hints
        The user's hints, in mm (centre as ``(y, x)``, volume corner at 0).

    Raises
    ------
    InputError
        When `container_radius` exceeds :data:`MAX_RADIUS_VIEWS` times the
        footprint's diagonal, or the container given by `container_center`
        (and `container_radius`) lies outside the footprint.
    """
    ny, nx = shape_zyx[1] * vs[1], shape_zyx[2] * vs[2]
    width = math.hypot(ny, nx)
    r = hints.container_radius
    if r is not None and r > MAX_RADIUS_VIEWS * width:
        raise InputError(f"container_radius: {r:g} mm is more than {MAX_RADIUS_VIEWS:g} times the volume's "
                         f"width ({width:.4g} mm across)")
    if hints.center_yx is not None:
        cy, cx = hints.center_yx
        # distance from the axis to the footprint [0, ny] x [0, nx]
        gap = math.hypot(max(0.0, -cy, cy - ny), max(0.0, -cx, cx - nx))
        if gap > (r if r is not None else 0.0):
            raise InputError(f"container_center: ({cx:g}, {cy:g}) mm (x, y) puts the container"
                             + (f" of radius {r:g} mm" if r is not None else "'s axis")
                             + f" outside the volume (x 0 to {nx:.4g} mm, y 0 to {ny:.4g} mm)")
    d, L = hints.rod_diameter, hints.rod_length
    if d is not None and L is not None and L < d:
        log.warning("segment: rod_length %g mm is shorter than rod_diameter %g mm: the rods are cut into "
                    "discs of that length", L, d)


def material_outside(data: ArrayLike, mask: ContainerMask | np.ndarray, region: ContainerMask | np.ndarray,
                     threshold: float, *, n: int = 2_000_000) -> float:
    """Share of the voxels of `region` above `threshold` that lie outside `mask` (a regular subsample).

    `mask` and `region` are :class:`~.container.ContainerMask` (or boolean
    arrays): the container interior, and where material counts (above the floor).

    Parameters
    ----------
    data : (nz, ny, nx) array_like
        Grey values.
    mask, region : ContainerMask or (nz, ny, nx) bool ndarray
        The container interior, and where material counts.
    threshold : float
        Grey value between air and material.
    n : int
        About how many voxels to sample (every ``step``-th along each axis,
        ``step = round((size / n)^(1/3))``).

    Returns
    -------
    float
        0 to 1; 0 when no sampled voxel of `region` is above `threshold`.
    """
    step = max(1, int(round((data.size / n) ** (1 / 3))))
    sl = (slice(None, None, step),) * 3
    sub = (np.asarray(data[sl]) > threshold) & np.asarray(region[sl], dtype=bool)
    inside = np.asarray(mask[sl], dtype=bool)
    total = int(np.count_nonzero(sub))
    return float(np.count_nonzero(sub & ~inside)) / total if total else 0.0


def percent(share: float) -> str:
    """`share` as a percentage of 3 digits that reads 0 or 100 only when it is.

    Parameters
    ----------
    share : float
        0 to 1.

    Returns
    -------
    str
        E.g. ``'99.7 %'``, ``'more than 99.9 %'``.
    """
    text = f"{100 * share:.3g} %"
    if 0 < share < 1 and text in ("0 %", "100 %"):
        return "less than 0.1 %" if share < 0.5 else "more than 99.9 %"
    return text


def warn_outside(radius: float, share: float) -> None:
    """Warn when a given container radius leaves more than :data:`OUTSIDE_SHARE` of the material outside.

    Parameters
    ----------
    radius : float
        The given radius, mm.
    share : float
        Share of the material above the threshold outside it (:func:`material_outside`).
    """
    if share > OUTSIDE_SHARE:
        log.warning("segment: container_radius %g mm leaves %s of the material above the threshold outside the "
                    "container (%s inside it)", radius, percent(share), percent(1 - share))
