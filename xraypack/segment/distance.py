"""Exact Euclidean distance to the background, with the voxel spacing.

Uses the ``edt`` package (exact, multi-threaded, about 10x faster than
:func:`scipy.ndimage.distance_transform_edt`) on the bounding box of the
material only. Voxels beyond the faces of the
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
    binary = np.asarray(binary)
    # Only the bounding box of the material is transformed (most of a scan
    # can be air around the container), with one layer of background on the
    # sides that are not faces of the volume: every background voxel beyond
    # that layer is farther from the material than the layer itself, so the
    # distances are those of the whole volume.
    if not binary.size:
        return np.zeros(binary.shape, dtype=np.float32)
    pyx = binary.any(axis=0)
    box, pad = [], []
    for n, proj in zip(binary.shape, (binary.any(axis=(1, 2)), pyx.any(axis=1), pyx.any(axis=0))):
        hit = np.flatnonzero(proj)
        if hit.size == 0:
            return np.zeros(binary.shape, dtype=np.float32)
        lo, hi = int(hit[0]), int(hit[-1]) + 1
        box.append(slice(lo, hi))
        pad.append((int(lo > 0), int(hi < n)))
    crop = np.pad(np.asarray(binary[tuple(box)], dtype=np.uint8), pad)
    d = edt.edt(crop, anisotropy=tuple(float(s) for s in spacing), black_border=False,
                parallel=int(threads)).astype(np.float32, copy=False)
    if all(b.start == 0 and b.stop == n for b, n in zip(box, binary.shape)):
        return d
    out = np.zeros(binary.shape, dtype=np.float32)
    out[tuple(box)] = d[tuple(slice(p0, p0 + (b.stop - b.start)) for (p0, _), b in zip(pad, box))]
    return out
