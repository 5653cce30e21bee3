"""Reading a volume slab by slab: memory maps, Dask arrays and in-memory arrays alike.

A pass over a memory-mapped stack hands its pages back to the OS as it goes
(:func:`release`), so that the process never holds the whole stack; a slab of
a memory-mapped file travels to a worker as its file name and offsets
(:class:`MemmapSlab`), never as data.
"""

from __future__ import annotations

import mmap
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["RELEASE_BYTES", "release", "PagedVolume", "MemmapSlab", "memmap_key"]

#: Bytes read through a memory map before its pages are handed back to the OS.
RELEASE_BYTES = 256 * 2**20


def release(data: object) -> None:
    """Hand the pages of a read-only memory map back to the OS (they stay in the page cache).

    Parameters
    ----------
    data : object
        A :class:`numpy.memmap` (or a view with its ``_mmap``); anything else
        is left alone, as are maps the OS refuses to advise.
    """
    mm = getattr(data, "_mmap", None)
    if isinstance(mm, mmap.mmap) and hasattr(mm, "madvise"):
        try:
            mm.madvise(mmap.MADV_DONTNEED)
        except (OSError, ValueError):
            pass


class PagedVolume:
    """Array-like view of a (memory-mapped or Dask) volume that reads with ``np.asarray``.

    Pages of a memory map are released every :data:`RELEASE_BYTES`, so that a
    pass over the whole stack (the container, the sample) does not leave it
    resident in this process.

    Parameters
    ----------
    data : (nz, ny, nx) array_like
        Memory map, Dask array or ndarray (``shape``, ``dtype`` and slicing).
    """

    def __init__(self, data: ArrayLike) -> None:
        self.data = data
        self.shape = tuple(data.shape)
        self.dtype = data.dtype
        self.ndim = len(self.shape)
        self.size = int(np.prod(self.shape))
        self._read = 0

    def __getitem__(self, key):
        out = np.array(self.data[key])
        self._read += out.nbytes
        if self._read > RELEASE_BYTES:
            release(self.data)
            self._read = 0
        return out

    def slab(self, e0: int, e1: int) -> np.ndarray:
        """Slices ``e0:e1`` as an ndarray; the map's pages are released after.

        Parameters
        ----------
        e0, e1 : int
            First and one-past-last slice.

        Returns
        -------
        (e1 - e0, ny, nx) ndarray
            A copy, in the volume's dtype.
        """
        out = self[e0:e1]
        release(self.data)
        self._read = 0
        return out


class MemmapSlab:
    """A slab of a memory-mapped volume, reopened where it is read (picklable, tiny).

    Parameters
    ----------
    root : numpy.memmap
        The whole file's map (its file name, offset, dtype and shape are kept).
    key : tuple of slice
        ``root[key]`` is the volume (:func:`memmap_key`).
    e0, e1 : int
        Slices ``e0:e1`` of that volume.
    """

    def __init__(self, root: np.memmap, key: tuple[slice, ...], e0: int, e1: int) -> None:
        self.filename, self.offset = root.filename, root.offset
        self.dtype, self.shape, self.key = root.dtype, root.shape, key
        self.e0, self.e1 = e0, e1

    def read(self) -> np.ndarray:
        """The slab's grey values as an ndarray.

        Returns
        -------
        (e1 - e0, ny, nx) ndarray
            A copy, in the file's dtype.
        """
        m = np.memmap(self.filename, dtype=self.dtype, mode="r", offset=self.offset, shape=self.shape)
        out = np.array(m[self.key][self.e0:self.e1])
        del m
        return out


def memmap_key(a: np.ndarray) -> tuple[np.memmap, tuple[slice, ...]] | None:
    """``(root memmap, key)`` with ``root[key]`` the same view as ``a``; None if not such a view.

    Parameters
    ----------
    a : ndarray
        Possibly a strided view of a C-contiguous, file-backed memory map of
        the same number of dimensions.

    Returns
    -------
    (numpy.memmap, tuple of slice) or None
        The root map and the slices (one per axis) that give `a` again.
    """
    root = a
    while isinstance(root.base, np.ndarray):
        root = root.base
    if not isinstance(root, np.memmap) or root.filename is None or not root.flags.c_contiguous \
            or root.ndim != a.ndim:
        return None
    off = a.__array_interface__["data"][0] - root.__array_interface__["data"][0]
    key = []
    for n, rs, s in zip(a.shape, root.strides, a.strides):
        start, off = divmod(off, rs)
        step = s // rs if n > 1 else 1
        stop = start + step * n
        key.append(slice(start, stop if stop >= 0 else None, step))
    key = tuple(key)
    v = root[key]
    if v.shape != a.shape or v.strides != a.strides or \
            v.__array_interface__["data"][0] != a.__array_interface__["data"][0]:
        return None
    return root, key
