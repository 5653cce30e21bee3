"""Label lookup ``lut[labels]`` on a whole volume, in parallel.

NumPy's fancy indexing does it on one core (1.5-2.5 s on the 630 x 630 x 370
large container, twice per run); :func:`relabel` gives the same array on
every core.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["relabel"]


@numba.njit(parallel=True, cache=True)
def _relabel(labels, lut, out, bad):
    nz, ny, nx = labels.shape
    n = lut.size
    for k in numba.prange(nz):
        for j in range(ny):
            for i in range(nx):
                v = labels[k, j, i]
                if v < 0 or v >= n:
                    bad[k] = True
                    out[k, j, i] = 0
                else:
                    out[k, j, i] = lut[v]


def relabel(labels: np.ndarray, lut: np.ndarray, *, out: np.ndarray | None = None) -> np.ndarray:
    """``lut[labels]`` as an int32 array (new, or `out`).

    Parameters
    ----------
    labels : (nz, ny, nx) int ndarray
        Values ``0 .. len(lut) - 1``.
    lut : (n,) int ndarray
        New label of every old label.
    out : (nz, ny, nx) int32 C-contiguous ndarray, optional
        Where to write the result; may be `labels` itself (each voxel is read
        before it is written).

    Returns
    -------
    (nz, ny, nx) int32 ndarray
        `out` when given. Labels that are not a 3-D integer array go through
        ``lut[labels]`` (NumPy's indexing, its shape and errors).

    Raises
    ------
    ValueError
        If a label is negative or not below ``len(lut)``.
    """
    lab = np.ascontiguousarray(labels)
    if lab.ndim != 3 or lab.dtype.kind not in "iu":
        return np.asarray(lut, dtype=np.int32)[lab]
    if out is None:
        out = np.empty(lab.shape, dtype=np.int32)
    elif out.shape != lab.shape or out.dtype != np.int32 or not out.flags.c_contiguous:
        raise ValueError(f"relabel: out must be a C-contiguous int32 array of shape {lab.shape}")
    bad = np.zeros(max(lab.shape[0], 1), dtype=np.bool_)
    _relabel(lab, np.ascontiguousarray(lut, dtype=np.int32), out, bad)
    if bad.any():
        raise ValueError(f"relabel: labels outside 0 .. {len(lut) - 1}")
    return out
