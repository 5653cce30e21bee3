"""Exact Euclidean distance to the background, with the voxel spacing.

Uses the ``edt`` package (exact, multi-threaded, about 10x faster than
:func:`scipy.ndimage.distance_transform_edt`). Voxels beyond the faces of the
volume count as material (``black_border=False``): a rod cut by the volume
edge keeps its full core up to the edge.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["distance_map", "available_threads"]


def available_threads() -> int:
    """CPUs this process may run on (its affinity mask, else the CPU count)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def distance_map(binary, spacing, *, threads: int | None = None) -> np.ndarray:
    """Distance (mm, float32) from every foreground voxel to the nearest background voxel.

    Parameters
    ----------
    binary : (nz, ny, nx) bool ndarray
    spacing : (dz, dy, dx) mm
    threads : int, optional
        Default: the number of CPUs available to this process.
    """
    import edt

    if threads is None:
        threads = available_threads()
    b = np.ascontiguousarray(binary, dtype=np.uint8)
    return edt.edt(b, anisotropy=tuple(float(s) for s in spacing), black_border=False,
                   parallel=int(threads)).astype(np.float32, copy=False)
