"""Seeded flooding of the distance map (marker-controlled watershed).

:func:`flood` gives every foreground voxel the label of the marker it is
reached from first when the foreground is flooded in order of decreasing
distance to the background: the marker-controlled watershed of ``-distance``
(as :func:`skimage.segmentation.watershed` with 6-connectivity), with the
priority queue replaced by a bucket queue of ``levels`` quantised distance
levels, first in first out within a level (ties go to the label that
arrived first; seeds enter in raster order).

Speed (measured on the 630 x 630 x 370 large container, 69 M foreground
voxels): the state of every voxel (label, or level still to flood, or
background) is packed in one int32 array with a border of background, so
that no bounds are checked, and each level's queue is a chain of fixed-size
blocks read in order, so that the next voxel to flood is known without
chasing a per-voxel link. The flood takes 7-9 s there, where a queue linked
through a per-voxel "next" array took 16-20 s (each step waited on a cache
miss) and scikit-image's heap-based watershed takes about 5 s on a volume
seven times smaller (239 x 239 x 376).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numba
import numpy as np

if TYPE_CHECKING:
    from collections.abc import Callable

__all__ = ["flood"]

#: Entries per block of a level's queue.
BLOCK = 1024
#: Level ranges the flood is cut into when it reports progress.
PROGRESS_STEPS = 32


@numba.njit(parallel=True, cache=True)
def _pack(markers, mask, dist, dmax, levels, state):
    """``state`` (padded by one voxel): label > 0, ``-(level + 1)`` to flood, 0 background."""
    nz, ny, nx = markers.shape
    scale = (levels - 1) / dmax if dmax > 0 else 0.0
    for k in numba.prange(nz):
        for j in range(ny):
            for i in range(nx):
                m = markers[k, j, i]
                if m != 0:
                    state[k + 1, j + 1, i + 1] = m
                elif mask[k, j, i]:
                    lev = int((dmax - dist[k, j, i]) * scale)
                    lev = min(max(lev, 0), levels - 1)
                    state[k + 1, j + 1, i + 1] = -(lev + 1)


@numba.njit(parallel=True, cache=True)
def _unpack(state, out):
    nz, ny, nx = out.shape
    for k in numba.prange(nz):
        for j in range(ny):
            for i in range(nx):
                v = state[k + 1, j + 1, i + 1]
                out[k, j, i] = v if v > 0 else 0


@numba.njit(cache=True)
def _seed(state, pool, link, hb, hp, tb, tp, markers, dist, dmax, levels):
    """Queue the seeds with a neighbour left to flood, in raster order; returns the blocks used."""
    nz, ny, nx = markers.shape
    flat = state.reshape(state.size)
    sy = state.shape[2]
    sz = state.shape[1] * sy
    offs = np.array([-sz, sz, -sy, sy, -1, 1], dtype=np.int64)
    used = 0
    scale = (levels - 1) / dmax if dmax > 0 else 0.0
    for k in range(nz):
        for j in range(ny):
            for i in range(nx):
                if markers[k, j, i] == 0:
                    continue
                p = (k + 1) * sz + (j + 1) * sy + i + 1
                open_nb = False
                for t in range(6):
                    if flat[p + offs[t]] < 0:
                        open_nb = True
                        break
                if not open_nb:
                    continue
                lev = int((dmax - dist[k, j, i]) * scale)
                lev = min(max(lev, 0), levels - 1)
                # append p to the queue of level lev (written out twice: a
                # function call here doubled the run time)
                if tb[lev] == -1 or tp[lev] == BLOCK:
                    if tb[lev] == -1:
                        hb[lev] = used
                        hp[lev] = 0
                    else:
                        link[tb[lev]] = used
                    tb[lev] = used
                    tp[lev] = 0
                    used += 1
                pool[tb[lev], tp[lev]] = p
                tp[lev] += 1
    return used


@numba.njit(cache=True)
def _drain(state, pool, link, hb, hp, tb, tp, used, cl, stop):
    """Flood the queued voxels of levels ``cl .. stop - 1``; returns (blocks used, voxels popped)."""
    flat = state.reshape(state.size)
    sy = state.shape[2]
    sz = state.shape[1] * sy
    offs = np.array([-sz, sz, -sy, sy, -1, 1], dtype=np.int64)
    popped = 0
    while cl < stop:
        blk = hb[cl]
        pos = hp[cl]
        if blk == -1 or (blk == tb[cl] and pos == tp[cl]):
            cl += 1  # nothing is pushed below the current level
            continue
        if pos == BLOCK:
            blk = link[blk]
            hb[cl] = blk
            pos = 0
        p = pool[blk, pos]
        hp[cl] = pos + 1
        popped += 1
        lp = flat[p]
        for t in range(6):
            q = p + offs[t]
            v = flat[q]
            if v < 0:
                flat[q] = lp
                lev = max(-v - 1, cl)
                if tb[lev] == -1 or tp[lev] == BLOCK:
                    if tb[lev] == -1:
                        hb[lev] = used
                        hp[lev] = 0
                    else:
                        link[tb[lev]] = used
                    tb[lev] = used
                    tp[lev] = 0
                    used += 1
                pool[tb[lev], tp[lev]] = q
                tp[lev] += 1
    return used, popped


def flood(markers: np.ndarray, mask: np.ndarray, distance: np.ndarray, *, levels: int = 1024,
          out: np.ndarray | None = None, progress: Callable[[int, int], None] | None = None) -> np.ndarray:
    """Grow labelled markers over a mask in order of decreasing distance.

    Parameters
    ----------
    markers : (nz, ny, nx) int ndarray
        Seeds (positive labels), 0 elsewhere. Not modified unless it is `out`.
    mask : (nz, ny, nx) bool ndarray
        Where labels may grow (the foreground).
    distance : (nz, ny, nx) float ndarray
        Distance to the background (higher is flooded first).
    levels : int, optional
        Number of quantised distance levels of the bucket queue.
    out : (nz, ny, nx) int32 C-contiguous ndarray, optional
        Where to write the labels (may be `markers` itself, to save memory).
    progress : callable, optional
        ``progress(done, total)``: voxels taken from the queue so far, out of
        at most the seeds plus the mask (called a few dozen times; at the end
        with ``done == total``).

    Returns
    -------
    (nz, ny, nx) int32 ndarray
        Every mask voxel connected to a marker carries its label; others 0.

    Raises
    ------
    ValueError
        When the shapes differ, `out` is not a C-contiguous int32 array of
        that shape, or a marker is negative.
    """
    if markers.shape != mask.shape or markers.shape != distance.shape:
        raise ValueError(
            f"flood: markers {markers.shape}, mask {mask.shape} and distance {distance.shape} differ"
        )
    if out is not None and (out.shape != markers.shape or out.dtype != np.int32 or not out.flags.c_contiguous):
        raise ValueError(f"flood: out must be a C-contiguous int32 array of shape {markers.shape}")
    m = np.ascontiguousarray(markers, dtype=np.int32)
    if m.size and m.min() < 0:
        raise ValueError("flood: markers must be positive labels (0 = no seed)")
    msk = np.ascontiguousarray(mask, dtype=np.bool_)
    d = np.ascontiguousarray(distance, dtype=np.float32)
    dmax = float(d.max()) if d.size else 0.0
    state = np.zeros(tuple(s + 2 for s in m.shape), dtype=np.int32)
    _pack(m, msk, d, dmax, int(levels), state)
    # every voxel enters a queue at most once: the seeds, then the voxels flooded
    pushes = int(np.count_nonzero(msk)) + int(np.count_nonzero(m))
    levels = int(levels)
    idx = np.int32 if state.size < 2**31 - 1 else np.int64
    pool = np.empty((pushes // BLOCK + levels + 2, BLOCK), dtype=idx)
    link = np.full(pool.shape[0], -1, dtype=np.int64)
    hb = np.full(levels, -1, dtype=np.int64)  # head block and position of each level's queue
    hp = np.zeros(levels, dtype=np.int64)
    tb = np.full(levels, -1, dtype=np.int64)  # tail block and its fill
    tp = np.zeros(levels, dtype=np.int64)
    used = _seed(state, pool, link, hb, hp, tb, tp, m, d, dmax, levels)
    # in a few dozen level ranges when progress is reported (the queues persist between them)
    step = levels if progress is None else max(1, levels // PROGRESS_STEPS)
    done = 0
    for cl in range(0, levels, step):
        used, popped = _drain(state, pool, link, hb, hp, tb, tp, used, cl, min(cl + step, levels))
        done += popped
        if progress is not None:
            progress(min(done, pushes), pushes)
    if progress is not None:
        progress(pushes, pushes)
    del pool
    if out is None:
        out = np.empty(m.shape, dtype=np.int32)
    _unpack(state, out)
    return out
