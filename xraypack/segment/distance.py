"""Exact Euclidean distance to the background, with the voxel spacing.

Uses the ``edt`` package (exact, multi-threaded, about 10x faster than
:func:`scipy.ndimage.distance_transform_edt`) on the bounding box of the
material only. Voxels beyond the faces of the
volume count as material (``black_border=False``): a rod cut by the volume
edge keeps its full core up to the edge.

With a `progress` callback the transform runs in z-slabs with a halo, one
report per slab. A slab's distances are kept only when every one of them is
shorter than its halo reaches (then each voxel's nearest background voxel
lies inside the slab, so the distance is the whole volume's); otherwise the
halo is doubled and the slab done again.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from numpy.typing import ArrayLike

__all__ = ["distance_map", "available_threads"]


def available_threads() -> int:
    """CPUs this process may run on (its affinity mask, else the CPU count).

    Returns
    -------
    int
        At least 1.
    """
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def distance_map(binary: ArrayLike, spacing: Sequence[float], *, threads: int | None = None,
                 progress: Callable[[int, int], None] | None = None, slab: int = 64) -> np.ndarray:
    """Distance (mm, float32) from every foreground voxel to the nearest background voxel.

    Parameters
    ----------
    binary : (nz, ny, nx) bool array_like
        Foreground (material).
    spacing : (dz, dy, dx) sequence of float
        Voxel size, mm.
    threads : int, optional
        Default: the number of CPUs available to this process.
    progress : callable, optional
        Called as ``progress(done, total)`` after each z-slab of `slab`
        slices (the transform then runs slab by slab; same distances).
    slab : int, optional
        Slices per slab when `progress` is given.

    Returns
    -------
    (nz, ny, nx) float32 ndarray
        mm; 0 on the background (all 0 without foreground).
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
    anisotropy = tuple(float(s) for s in spacing)
    if progress is None or crop.shape[0] <= slab:
        d = edt.edt(crop, anisotropy=anisotropy, black_border=False,
                    parallel=int(threads)).astype(np.float32, copy=False)
        if progress is not None:
            progress(1, 1)
    else:
        d = _edt_slabs(crop, anisotropy, int(threads), progress, int(slab))
    if all(b.start == 0 and b.stop == n for b, n in zip(box, binary.shape)):
        return d
    out = np.zeros(binary.shape, dtype=np.float32)
    out[tuple(box)] = d[tuple(slice(p0, p0 + (b.stop - b.start)) for (p0, _), b in zip(pad, box))]
    return out


def _edt_slabs(crop, anisotropy, threads, progress, slab):
    """The EDT of `crop` slab by slab along z, each exact (see the module docstring)."""
    import edt

    nz = crop.shape[0]
    out = np.empty(crop.shape, dtype=np.float32)
    starts = range(0, nz, slab)
    for k, z0 in enumerate(starts):
        z1 = min(z0 + slab, nz)
        halo = 16
        while True:
            a, b = max(0, z0 - halo), min(nz, z1 + halo)
            d = edt.edt(np.ascontiguousarray(crop[a:b]), anisotropy=anisotropy, black_border=False,
                        parallel=threads)[z0 - a:z1 - a]
            # how far (mm) the slab reaches beyond the core; no limit at the volume's faces
            below = (z0 - a) * anisotropy[0] if a > 0 else math.inf
            above = (b - z1) * anisotropy[0] if b < nz else math.inf
            if float(d.max()) < min(below, above) or (a == 0 and b == nz):
                break
            halo *= 2
        out[z0:z1] = d
        progress(k + 1, len(starts))
    return out
