"""The artificial top cut of the paper (section 3.2).

Every rod with any part above the cut height is removed, and the table's
``container_height`` becomes the cut height. The highest point of a rod is
exact for its shape and tilt: a flat-ended cylinder of half length ``h`` and
radius ``a`` reaches ``z + h |u_z| + a sqrt(1 - u_z^2)`` (the rim of its upper
face); a spherocylinder ``z + h |u_z| + a`` (its cap).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from ..rodtable import RodTable

__all__ = ["rod_tops", "apply_top_cut"]


def rod_tops(table: RodTable) -> np.ndarray:
    """Height of the highest point of every rod.

    Parameters
    ----------
    table : RodTable
        Rods in the container frame, mm.

    Returns
    -------
    (n,) float64 ndarray
        z of each rod's highest point, mm (container frame).
    """
    h = table.segment_half_lengths()
    a = 0.5 * table.diameters
    uz = np.abs(table.axes[:, 2])
    if table.shape == "cylinder":
        return table.centers[:, 2] + h * uz + a * np.sqrt(np.maximum(1.0 - uz * uz, 0.0))
    return table.centers[:, 2] + h * uz + a


def apply_top_cut(table: RodTable, cut: float) -> RodTable:
    """Drop every rod reaching above ``cut``; ``container_height = cut``.

    Parameters
    ----------
    table : RodTable
        Rods in the container frame, mm (not modified).
    cut : float
        Cut height, mm above the floor.

    Returns
    -------
    RodTable
        The rods whose top (:func:`rod_tops`) is at most `cut`; its meta
        gains ``top_cut`` and ``top_cut_removed``.

    Raises
    ------
    InputError
        If ``cut`` is not a positive finite number.
    """
    if not (isinstance(cut, (int, float, np.floating)) and math.isfinite(cut) and cut > 0):
        raise InputError(f"top_cut: must be a positive height, got {cut!r}")
    keep = rod_tops(table) <= cut
    out = table.subset(keep)
    out.container_height = float(cut)
    out.meta["top_cut"] = float(cut)
    out.meta["top_cut_removed"] = int((~keep).sum())
    return out
