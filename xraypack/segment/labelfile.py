"""The label volume on disk: written by the slabs, renumbered, never held whole in memory.

Each slab writes its owned rods as ``(slab, rank)`` labels into a staged int32
``.npy`` beside the target; :func:`finish_labels` renumbers them
consecutively (rod row ``i`` of the table is label ``i + 1``) into the target,
``.npy`` (int32) or ``.tif`` (ImageJ, uint16 or float32, with the voxel size).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .slabs import RANK_BITS
from .source import release

__all__ = ["stage_labels", "zero_labels", "finish_labels", "write_labels"]


def stage_labels(path: Path, shape):
    """A zeroed int32 .npy next to `path` for the slabs to write into: ``(file, data offset)``.

    Staged files of the same target left by killed runs are removed first
    (:func:`xraypack.outputs.make_temp`).
    """
    from ..outputs import make_temp

    tmp = make_temp(Path(path), "label volume", suffix=".staged.npy")
    m = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.int32, shape=shape)
    offset = m.offset
    del m
    return Path(tmp), offset


def zero_labels(staged, shape):
    """Clear the staged label volume (for a second pass)."""
    m = np.memmap(staged[0], dtype=np.int32, mode="r+", offset=staged[1], shape=shape)
    for k in range(0, shape[0], 64):
        m[k:k + 64] = 0
    m.flush()
    del m


def label_dtype(n):
    """The TIFF dtype that holds labels up to `n` exactly."""
    return np.uint16 if n < 65536 else np.float32


def write_labels(path: Path, labels, vs):
    """An in-memory label volume to `path` (``.npy`` int32, or a zlib ImageJ TIFF)."""
    from ..outputs import atomic_file
    from ..volume import write_volume

    if path.suffix.lower() == ".npy":
        with atomic_file(path, what="label volume") as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, labels.astype(np.int32, copy=False))
        return
    n = int(labels.max(initial=0))
    write_volume(path, labels.astype(label_dtype(n)), voxel_size=vs, compress=True)


def finish_labels(staged, path: Path, shape, counts, vs):
    """Staged ``(slab, rank)`` labels -> consecutive rod labels, written to `path`; a read-only map."""
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    n = int(sum(counts))
    m = np.memmap(staged[0], dtype=np.int32, mode="r+", offset=staged[1], shape=shape)
    step = 32

    def pages(m):
        for k in range(0, shape[0], step):
            v = np.asarray(m[k:k + step])
            g = np.where(v > 0, first[v >> RANK_BITS] + (v & (2**RANK_BITS - 1)), 0)
            yield k, g

    if path.suffix.lower() == ".npy":
        for k, g in pages(m):
            m[k:k + step] = g
        m.flush()
        release(m)
        del m
        os.replace(staged[0], path)
        return np.load(path, mmap_mode="r")
    import tifffile

    from ..outputs import atomic_file

    dtype = label_dtype(n)
    with atomic_file(path, what="label volume") as tmp:
        out = tifffile.memmap(tmp, shape=shape, dtype=dtype, imagej=True, photometric="minisblack",
                              resolution=(1.0 / vs[2], 1.0 / vs[1]),
                              metadata={"spacing": vs[0], "unit": "mm", "axes": "ZYX"})
        for k, g in pages(m):
            out[k:k + step] = g.astype(dtype)
            if k % (8 * step) == 0:
                out.flush()
                release(out)
        out.flush()
        del out
    del m
    Path(staged[0]).unlink(missing_ok=True)
    return tifffile.memmap(path, mode="r")
