"""Seeded flooding of the distance map (marker-controlled watershed).

:func:`flood` gives every foreground voxel the label of the marker it is
reached from first when the foreground is flooded in order of decreasing
distance to the background: the marker-controlled watershed of ``-distance``
(as :func:`skimage.segmentation.watershed` with 6-connectivity), with the
priority queue replaced by a bucket queue of ``levels`` quantised distance
levels. On a 239 x 239 x 376 rod volume this takes 0.3 s where
scikit-image's heap-based watershed takes 5 s, which alone would exceed the
pipeline's time budget.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["flood"]


@numba.njit(cache=True)
def _flood(labels, mask, dist, dmax, levels, nxt):
    nz, ny, nx = labels.shape
    n = nz * ny * nx
    lab = labels.reshape(n)
    msk = mask.reshape(n)
    d = dist.reshape(n)
    head = np.full(levels, -1, dtype=np.int64)
    tail = np.full(levels, -1, dtype=np.int64)
    scale = (levels - 1) / dmax if dmax > 0 else 0.0
    offs = np.array([-ny * nx, ny * nx, -nx, nx, -1, 1], dtype=np.int64)
    for p in range(n):
        if lab[p] != 0:
            # only seeds with a neighbour left to flood enter the queue
            k = p // (ny * nx)
            rem = p - k * ny * nx
            j = rem // nx
            i = rem - j * nx
            open_nb = False
            for t in range(6):
                if (t == 0 and k == 0) or (t == 1 and k == nz - 1) or (t == 2 and j == 0) \
                        or (t == 3 and j == ny - 1) or (t == 4 and i == 0) or (t == 5 and i == nx - 1):
                    continue
                q = p + offs[t]
                if msk[q] and lab[q] == 0:
                    open_nb = True
                    break
            if not open_nb:
                continue
            lev = int((dmax - d[p]) * scale)
            lev = min(max(lev, 0), levels - 1)
            if tail[lev] == -1:
                head[lev] = p
            else:
                nxt[tail[lev]] = p
            tail[lev] = p
    cl = 0
    while cl < levels:
        p = head[cl]
        if p == -1:
            cl += 1
            continue
        head[cl] = nxt[p]
        if head[cl] == -1:
            tail[cl] = -1
        k = p // (ny * nx)
        rem = p - k * ny * nx
        j = rem // nx
        i = rem - j * nx
        lp = lab[p]
        for t in range(6):
            if t == 0 and k == 0:
                continue
            if t == 1 and k == nz - 1:
                continue
            if t == 2 and j == 0:
                continue
            if t == 3 and j == ny - 1:
                continue
            if t == 4 and i == 0:
                continue
            if t == 5 and i == nx - 1:
                continue
            q = p + offs[t]
            if msk[q] and lab[q] == 0:
                lab[q] = lp
                lev = int((dmax - d[q]) * scale)
                lev = min(max(lev, cl), levels - 1)
                nxt[q] = -1
                if tail[lev] == -1:
                    head[lev] = q
                else:
                    nxt[tail[lev]] = q
                tail[lev] = q
    return labels


def flood(markers, mask, distance, *, levels: int = 1024):
    """Grow labelled markers over a mask in order of decreasing distance.

    Parameters
    ----------
    markers : (nz, ny, nx) int32 ndarray
        Seeds, 0 elsewhere. Not modified.
    mask : (nz, ny, nx) bool ndarray
        Where labels may grow (the foreground).
    distance : (nz, ny, nx) float ndarray
        Distance to the background (higher is flooded first).
    levels : int, optional
        Number of quantised distance levels of the bucket queue.

    Returns
    -------
    (nz, ny, nx) int32 ndarray
        Every mask voxel connected to a marker carries its label; others 0.
    """
    if markers.shape != mask.shape or markers.shape != distance.shape:
        raise ValueError(
            f"flood: markers {markers.shape}, mask {mask.shape} and distance {distance.shape} differ"
        )
    labels = np.ascontiguousarray(markers, dtype=np.int32).copy()
    m = np.ascontiguousarray(mask, dtype=np.bool_)
    d = np.ascontiguousarray(distance, dtype=np.float32)
    dmax = float(d.max()) if d.size else 0.0
    # int32 links halve the queue's memory whenever the volume allows it
    idx = np.int32 if labels.size < 2**31 - 1 else np.int64
    nxt = np.full(labels.size, -1, dtype=idx)
    return _flood(labels, m, d, dmax, int(levels), nxt)
