"""The label volume on disk: written by the slabs, renumbered, never held whole in memory.

Each slab writes its owned rods as ``(slab, rank)`` labels into a staged int32
``.npy`` beside the target; :func:`finish_labels` renumbers them
consecutively (rod row ``i`` of the table is label ``i + 1``) into the target,
``.npy`` (int32) or ``.tif`` (ImageJ, uint16 or float32, with the voxel size).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .slabs import RANK_BITS
from .source import release

if TYPE_CHECKING:
    from collections.abc import Sequence

__all__ = ["stage_labels", "zero_labels", "finish_labels", "write_labels"]


def stage_labels(path: Path, shape: tuple[int, int, int]) -> tuple[Path, int]:
    """A zeroed int32 .npy next to `path` for the slabs to write into.

    Staged files of the same target left by killed runs are removed first
    (:func:`xraypack.outputs.make_temp`).

    Parameters
    ----------
    path : Path
        The label volume to be written.
    shape : (nz, ny, nx) tuple of int
        Voxels.

    Returns
    -------
    file : Path
        The staged ``.npy``.
    offset : int
        Byte offset of its data (for :class:`numpy.memmap`).
    """
    from ..outputs import make_temp

    tmp = make_temp(Path(path), "label volume", suffix=".staged.npy")
    m = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.int32, shape=shape)
    offset = m.offset
    del m
    return Path(tmp), offset


def zero_labels(staged: tuple[Path, int], shape: tuple[int, int, int]) -> None:
    """Clear the staged label volume (for a second pass).

    Parameters
    ----------
    staged : (Path, int)
        From :func:`stage_labels`.
    shape : (nz, ny, nx) tuple of int
        As given to :func:`stage_labels`.
    """
    m = np.memmap(staged[0], dtype=np.int32, mode="r+", offset=staged[1], shape=shape)
    for k in range(0, shape[0], 64):
        m[k:k + 64] = 0
    m.flush()
    del m


def label_dtype(n: int) -> type[np.generic]:
    """The TIFF dtype that holds labels up to `n` exactly.

    Parameters
    ----------
    n : int
        Highest label.

    Returns
    -------
    type
        :class:`numpy.uint16` below 65536, else :class:`numpy.float32` (exact to 2**24).
    """
    return np.uint16 if n < 65536 else np.float32


def write_labels(path: Path, labels: np.ndarray, vs: Sequence[float]) -> None:
    """An in-memory label volume to `path` (``.npy`` int32, or a zlib ImageJ TIFF).

    Parameters
    ----------
    path : Path
        ``.npy``, or a TIFF (dtype :func:`label_dtype`); written atomically.
    labels : (nz, ny, nx) int ndarray
        0 is background.
    vs : (dz, dy, dx) sequence of float
        Voxel size, mm (the TIFF's resolution and spacing).
    """
    from ..outputs import atomic_file
    from ..volume import write_volume

    if path.suffix.lower() == ".npy":
        with atomic_file(path, what="label volume") as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, labels.astype(np.int32, copy=False))
        return
    n = int(labels.max(initial=0))
    write_volume(path, labels.astype(label_dtype(n)), voxel_size=vs, compress=True)


def finish_labels(staged: tuple[Path, int], path: Path, shape: tuple[int, int, int], counts: Sequence[int],
                  vs: Sequence[float]) -> np.ndarray:
    """Staged ``(slab, rank)`` labels -> consecutive rod labels, written to `path`.

    A staged label ``(slab << RANK_BITS) | rank`` becomes ``sum(counts[:slab]) + rank``.

    Parameters
    ----------
    staged : (Path, int)
        From :func:`stage_labels`; moved to `path` (``.npy``) or removed (TIFF).
    path : Path
        ``.npy`` (int32, renumbered in place) or a TIFF (dtype :func:`label_dtype`).
    shape : (nz, ny, nx) tuple of int
        Voxels.
    counts : sequence of int
        Rods owned by each slab, in slab order.
    vs : (dz, dy, dx) sequence of float
        Voxel size, mm (the TIFF's resolution and spacing).

    Returns
    -------
    (nz, ny, nx) ndarray
        A read-only memory map of the file written.
    """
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
