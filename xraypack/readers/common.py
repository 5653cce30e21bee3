"""What every reader shares: the source it returns, dtypes, units and the size checks.

A reader never allocates the grey values before the checks here have passed:
the byte count a header claims is compared with the bytes the file holds (and,
for compressed data, with what any compression can give), and what has to be
read into memory is compared with the memory available.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from ..errors import InputError

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import DTypeLike

__all__ = [
    "UNIT_TO_MM", "ACCEPTED_DTYPES", "Source", "LazyStack", "unit_to_mm", "natural_key", "check_dtype",
    "check_grey_shape", "check_stored", "check_ratio", "check_memory", "available_memory", "human_bytes",
    "raw_source", "inflate_slices", "finite_float", "MAX_RATIO", "PageStore",
]

#: Length units, as mm per unit (keys lower case).
UNIT_TO_MM = {
    "mm": 1.0, "millimeter": 1.0, "millimetre": 1.0, "millimeters": 1.0, "millimetres": 1.0,
    "um": 1e-3, "µm": 1e-3, "\\u00b5m": 1e-3, "micron": 1e-3, "microns": 1e-3, "micrometer": 1e-3,
    "micrometre": 1e-3, "micrometers": 1e-3, "micrometres": 1e-3,
    "cm": 10.0, "centimeter": 10.0, "centimetre": 10.0, "dm": 100.0, "decimeter": 100.0,
    "m": 1000.0, "meter": 1000.0, "metre": 1000.0,
    "nm": 1e-6, "nanometer": 1e-6, "nanometre": 1e-6, "pm": 1e-9, "picometer": 1e-9,
    "å": 1e-7, "angstrom": 1e-7, "in": 25.4, "inch": 25.4,
}

#: Grey-value dtypes read as they are (any byte order).
ACCEPTED_DTYPES = ("uint8", "uint16", "uint32", "int8", "int16", "int32", "float32", "float64")
#: Dtypes converted on reading, to the dtype named.
CONVERTED_DTYPES = {"float16": "float32"}

#: Largest ratio of decoded to stored bytes taken from deflate (zlib, gzip), LZW or PackBits
#: data: deflate cannot do better than about 1032:1.
MAX_RATIO = 1100


def unit_to_mm(text: str | None) -> float | None:
    """mm per unit of length.

    Parameters
    ----------
    text : str or None
        ``'µm'``, ``'micrometer'``, ``'mm'``, ... (any case; Greek mu or micro sign).

    Returns
    -------
    float or None
        None if `text` is not a known length unit.
    """
    if text is None:
        return None
    t = str(text).strip().lower().replace("\u03bc", "\u00b5")
    return UNIT_TO_MM.get(t)


def natural_key(p: Path) -> list:
    """Sort key of a file name with its numbers compared as numbers (``s2`` before ``s10``).

    Parameters
    ----------
    p : Path

    Returns
    -------
    list of int and str
    """
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", p.name)]


def human_bytes(n: float) -> str:
    """A byte count for messages.

    Parameters
    ----------
    n : float
        Bytes.

    Returns
    -------
    str
        ``'1896 bytes'``, ``'15.8 kiB'``, ``'63.0 GiB'``.
    """
    if n < 1e4:
        return f"{int(n)} bytes"
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("kiB", 2**10)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{int(n)} bytes"  # pragma: no cover


def check_dtype(dtype: np.dtype | str, where: str) -> tuple[np.dtype, str | None]:
    """The dtype a stored dtype is read as.

    Parameters
    ----------
    dtype : dtype-like
        As stored (any byte order).
    where : str
        Names the file in errors.

    Returns
    -------
    read_as : numpy.dtype
        The stored dtype if accepted, else what it is converted to.
    note : str or None
        The conversion, in words (None when read as stored).

    Raises
    ------
    InputError
        A dtype neither accepted nor converted.
    """
    dt = np.dtype(dtype)
    name = dt.name  # whatever the byte order
    if name in ACCEPTED_DTYPES:
        return dt, None
    if name in CONVERTED_DTYPES:
        to = np.dtype(CONVERTED_DTYPES[name])
        return to, f"{name} converted to {to.name} on reading"
    raise InputError(f"{where}: dtype {name} is not supported (expected {', '.join(ACCEPTED_DTYPES[:-1])} "
                     f"or {ACCEPTED_DTYPES[-1]})")


def check_grey_shape(shape: tuple, where: str) -> tuple[int, int, int]:
    """A grey-value shape as ``(nz, ny, nx)``.

    Parameters
    ----------
    shape : sequence of int
    where : str
        Names the file in errors.

    Returns
    -------
    (nz, ny, nx)

    Raises
    ------
    InputError
        Not 3-D, or no voxels.
    """
    shape = tuple(int(n) for n in shape)
    if len(shape) != 3:
        raise InputError(f"{where}: is {len(shape)}-D with shape {shape}; expected a 3-D stack (z, y, x)")
    if min(shape) < 1:
        raise InputError(f"{where}: has no voxels (shape {shape})")
    return shape


def check_stored(where: str, claimed: int, offset: int, size: int, what: str = "the header") -> None:
    """InputError unless ``offset + claimed`` bytes fit in a file of `size` bytes.

    Parameters
    ----------
    where : str
        Names the file in errors.
    claimed : int
        Bytes the header says follow.
    offset : int
        Where they start.
    size : int
        Bytes in the file.
    what : str
        What makes the claim.

    Raises
    ------
    InputError
        If `offset` is negative or the file ends before ``offset + claimed``.
    """
    if offset < 0 or offset + claimed > size:
        have = max(size - offset, 0)
        raise InputError(f"{where}: {what} claims {human_bytes(claimed)} of data from byte {offset}, but the file "
                         f"holds {human_bytes(have)} there ({human_bytes(size)} in all): truncated or damaged")


def check_ratio(where: str, decoded: int, stored: int, codec: str, what: str = "the header") -> None:
    """InputError when `decoded` bytes could not come from `stored` bytes of `codec` data.

    Parameters
    ----------
    where : str
        Names the file in errors.
    decoded, stored : int
        Bytes claimed once decoded, and bytes stored.
    codec : str
        ``'gzip'``, ``'zlib'``, ...; no codec gives more than ``MAX_RATIO`` : 1.
    what : str
        What makes the claim.

    Raises
    ------
    InputError
        If `decoded` exceeds ``MAX_RATIO`` times `stored` (at least 1 byte).
    """
    if decoded > MAX_RATIO * max(stored, 1):
        raise InputError(f"{where}: {what} claims {human_bytes(decoded)} from {human_bytes(stored)} of {codec} "
                         f"data, more than {codec} can give: damaged or hostile")


def _address_space_left() -> int | None:
    """Bytes this process may still map under its address-space limit (``ulimit -v``); None without one."""
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
    except (ImportError, OSError, ValueError, AttributeError):  # pragma: no cover
        return None
    if soft == resource.RLIM_INFINITY:
        return None
    used = 0
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    used = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    return max(int(soft) - used, 0)


def available_memory() -> int:
    """Bytes of memory available now.

    Returns
    -------
    int
        ``MemAvailable`` of ``/proc/meminfo`` (else the physical memory), or
        less when the address-space limit (``ulimit -v``) leaves less to map.
    """
    have = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    have = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if have is None:
        try:
            have = int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError, AttributeError):  # pragma: no cover
            have = 2**63
    left = _address_space_left()
    return have if left is None else min(have, left)


def check_memory(where: str, nbytes: int, hint: str = "crop it (--crop)") -> None:
    """InputError when reading `nbytes` into memory would exceed the memory available.

    Parameters
    ----------
    where : str
        Names the file in errors.
    nbytes : int
        Bytes the read needs.
    hint : str
        What to do instead, for the message.

    Raises
    ------
    InputError
        If `nbytes` exceeds :func:`available_memory`.
    """
    have = available_memory()
    if nbytes > have:
        raise InputError(f"{where}: reading it needs {human_bytes(nbytes)} of memory, more than the "
                         f"{human_bytes(have)} available; {hint}")


class LazyStack:
    """A ``(z, y, x)`` view of an array store (zarr array, HDF5 dataset, memory map) read on demand.

    Indexing with integers and slices (any step) reads only what the key
    covers and returns an ndarray; ``np.asarray`` reads the whole view. Store
    axes other than z, y, x must have length 1 and are indexed at 0.

    Parameters
    ----------
    store : array-like
        Anything indexable by a tuple of slices and integers with positive steps.
    axes : tuple of 3 int
        The store's axes that are z, y and x.
    dtype : dtype, optional
        Convert to this on reading (default: the store's).
    owner : object, optional
        Kept alive with the view (an open file).
    name : str
        How the volume is named in errors.
    """

    def __init__(self, store, axes=None, *, dtype=None, owner=None, box=None, flip=False, name="volume"):
        self.store, self.owner, self.name = store, owner, name
        ndim = len(store.shape)
        self.axes = tuple(axes) if axes is not None else tuple(range(ndim - 3, ndim))
        full = [(0, int(store.shape[a])) for a in self.axes]
        self.box = tuple(box) if box is not None else tuple(full)
        self.flip = bool(flip)
        self.dtype = np.dtype(dtype) if dtype is not None else np.dtype(store.dtype)
        self.shape = tuple(b - a for a, b in self.box)
        self.ndim = 3
        self.size = int(np.prod(self.shape))
        self.nbytes = self.size * self.dtype.itemsize

    def view(self, box: tuple | None = None, flip: bool = False) -> LazyStack:
        """A sub-view, nothing read.

        Parameters
        ----------
        box : sequence of three (start, stop), optional
            In this view's indices.
        flip : bool
            Reverse z.

        Returns
        -------
        LazyStack
        """
        nb = list(self.box)
        if box is not None:
            for axis, (a, b) in enumerate(box):
                lo, hi = self.box[axis]
                if axis == 0 and self.flip:
                    nb[0] = (hi - b, hi - a)
                else:
                    nb[axis] = (lo + a, lo + b)
        return LazyStack(self.store, self.axes, dtype=self.dtype, owner=self.owner, box=nb,
                         flip=self.flip != bool(flip), name=self.name)

    def __len__(self):
        return self.shape[0]

    def __repr__(self):
        return f"LazyStack(shape={self.shape}, dtype={self.dtype}, store={type(self.store).__name__})"

    def __array__(self, dtype=None, copy=None):
        check_memory(self.name, self.nbytes, "segment it slab by slab (--chunk-size) or crop it (--crop)")
        out = self[:, :, :]
        return out.astype(dtype, copy=False) if dtype is not None else out

    def __getitem__(self, key):
        if not isinstance(key, tuple):
            key = (key,)
        if any(k is Ellipsis for k in key):
            i = key.index(Ellipsis)
            key = key[:i] + (slice(None),) * (3 - len(key) + 1) + key[i + 1:]
        if len(key) > 3:
            raise IndexError(f"too many indices for a 3-D volume: {len(key)}")
        key = tuple(key) + (slice(None),) * (3 - len(key))
        store_key = [0] * len(self.store.shape)
        flips, drops, empty = [], [], False
        for axis, (k, n) in enumerate(zip(key, self.shape)):
            lo, hi = self.box[axis]
            rev = axis == 0 and self.flip
            if isinstance(k, slice):
                r = range(*k.indices(n))
            else:
                i = int(k)
                if not -n <= i < n:
                    raise IndexError(f"index {i} is out of bounds for axis {axis} with size {n}")
                r = range(i % n, i % n + 1)
                drops.append(axis)
            if len(r) == 0:
                empty = True
                store_key[self.axes[axis]] = slice(lo, lo)
                continue
            first, last = r[0], r[-1]
            s0, s1 = (hi - 1 - first, hi - 1 - last) if rev else (lo + first, lo + last)
            step = -r.step if rev else r.step
            if step > 0:
                store_key[self.axes[axis]] = slice(s0, s1 + 1, step)
            else:
                store_key[self.axes[axis]] = slice(s1, s0 + 1, -step)
                flips.append(axis)
        if empty:
            shape = [len(range(*k.indices(n))) if isinstance(k, slice) else 1 for k, n in zip(key, self.shape)]
            out = np.zeros(shape, dtype=self.dtype)
        else:
            out = np.asarray(self.store[tuple(store_key)])
            # the store dropped its own axes (indexed at 0); what is left is (z, y, x) in store order
            order = np.argsort(np.argsort(self.axes))
            out = out.transpose(order) if out.ndim == 3 else out
            for axis in flips:
                out = np.flip(out, axis)
            out = np.asarray(out, dtype=self.dtype)
        if drops:
            out = out[tuple(0 if a in drops else slice(None) for a in range(3))]
        return np.ascontiguousarray(out)


@dataclass
class Source:
    """What a reader found: the grey values (or how to read them) and the metadata.

    Exactly one of `array` (an ndarray, memory map or :class:`LazyStack`,
    sliced without reading when it is not an in-memory array) and `pages`
    (``pages(z0, z1)`` reads slices ``z0:z1`` of the stored order into memory)
    is set. `seekable` pages are read as cheaply at any slice (TIFF pages,
    slice files), so a volume larger than memory is read on demand through a
    :class:`PageStore`; a compressed stream is not.

    Attributes
    ----------
    shape : (nz, ny, nx) tuple of int
        Voxels, in the stored order.
    dtype : numpy.dtype
        The grey values' dtype once read.
    format : str
        The format's name, for messages and reports.
    voxel_size : (dz, dy, dx) tuple of float or None
        mm, from the metadata.
    array : object
        ndarray, memory map or :class:`LazyStack`; or None.
    pages : callable or None
        ``pages(z0, z1)`` -> ``(z1 - z0, ny, nx)`` ndarray.
    note : str or None
        What the reader did or assumed, for the report.
    close : callable or None
        Closes the file once the data is read (left open for a lazy read).
    no_voxel_size : str
        Why the metadata gives no voxel size, for the message.
    seekable : bool
        `pages` reads any slice as cheaply as the first.
    """

    shape: tuple
    dtype: np.dtype
    format: str
    voxel_size: tuple | None = None
    array: object = None
    pages: Callable | None = None
    note: str | None = None
    close: Callable | None = None
    no_voxel_size: str = "no voxel size in the file's metadata"
    seekable: bool = False


class PageStore:
    """A ``(nz, ny, nx)`` store that reads whole slices with ``pages(z0, z1)`` (for :class:`LazyStack`).

    Indexed by three slices with positive steps; only the slices the key
    covers are read, a few at a time.

    Parameters
    ----------
    pages : callable
        ``pages(z0, z1)`` -> ``(z1 - z0, ny, nx)`` ndarray of slices ``z0:z1``.
    shape : (nz, ny, nx) sequence of int
        Voxels.
    dtype : dtype-like
        Of the slices.
    step : int
        Slices read per call of `pages`.
    """

    def __init__(self, pages: Callable, shape: Sequence[int], dtype: DTypeLike, step: int = 16) -> None:
        self.pages, self.shape, self.dtype, self.step = pages, tuple(shape), np.dtype(dtype), step

    def __getitem__(self, key):
        kz, ky, kx = key
        zs = range(*kz.indices(self.shape[0]))
        probe = np.empty((1,) + self.shape[1:], dtype=np.bool_)[:, ky, kx]
        out = np.empty((len(zs),) + probe.shape[1:], dtype=self.dtype)
        if zs.step == 1:
            for a in range(0, len(zs), self.step):
                b = min(a + self.step, len(zs))
                out[a:b] = self.pages(zs[a], zs[a] + b - a)[:, ky, kx]
        else:
            for i, z in enumerate(zs):
                out[i] = self.pages(z, z + 1)[0, ky, kx]
        return out


def raw_source(path: Path, where: str, *, shape: tuple, dtype: np.dtype | str, offset: int, encoding: str,
               fmt: str, voxel_size: tuple | None, mmap: bool = True, what: str = "the header") -> Source:
    """A :class:`Source` of raw voxels in `path` from byte `offset`.

    The claimed byte count is checked against the file before anything is read;
    raw data is memory-mapped, compressed data is decompressed slice by slice.

    Parameters
    ----------
    path : Path
    where : str
        Names the file in errors.
    shape : (nz, ny, nx)
    dtype : dtype-like
        As stored.
    offset : int
        Byte where the voxels start.
    encoding : {'raw', 'gzip', 'zlib', 'bzip2'}
    fmt : str
        The format's name (:attr:`Source.format`).
    voxel_size : (dz, dy, dx) or None
        From the header, mm.
    mmap : bool
        Memory-map raw data (else read it into memory).
    what : str
        What makes the claims, for messages.

    Returns
    -------
    Source

    Raises
    ------
    InputError
        A bad shape or dtype, or more data claimed than the file holds.
    """
    shape = check_grey_shape(shape, where)
    stored = np.dtype(dtype)
    read_as, note = check_dtype(stored, where)
    size = path.stat().st_size
    claimed = int(np.prod(shape)) * stored.itemsize
    if encoding == "raw":
        check_stored(where, claimed, offset, size, what)
        if stored.byteorder not in ("=", "|") and not stored.isnative:
            note = note or f"stored {'big' if stored.byteorder == '>' else 'little'}-endian"
        if mmap and read_as == stored:
            try:
                data = np.memmap(path, dtype=stored, mode="r", offset=offset, shape=shape)
            except (ValueError, OSError) as err:
                raise InputError(f"{where}: cannot memory-map the data ({err})") from None
            return Source(shape, stored, fmt, voxel_size, array=data, note=note)

        def pages(z0, z1):
            m = np.memmap(path, dtype=stored, mode="r", offset=offset, shape=shape)
            out = np.array(m[z0:z1], dtype=read_as.newbyteorder("="))
            del m
            return out
        return Source(shape, read_as, fmt, voxel_size, pages=pages, note=note, seekable=True)
    if encoding in ("gzip", "zlib", "bzip2"):
        if offset > size:
            check_stored(where, 1, offset, size, what)
        check_ratio(where, claimed, size - offset, encoding, what)
        native = stored.newbyteorder("=")
        if not stored.isnative:
            note = note or f"stored {'big' if stored.byteorder == '>' else 'little'}-endian, " \
                           "converted to the native byte order"

        def pages(z0, z1):
            out = inflate_slices(path, where, offset, encoding, stored, shape, z0, z1)
            if not stored.isnative:
                out = out.byteswap(inplace=True).view(native)
            return out.astype(read_as.newbyteorder("="), copy=False)
        return Source(shape, read_as.newbyteorder("="), fmt, voxel_size, pages=pages, note=note)
    raise InputError(f"{where}: encoding {encoding!r} is not supported (raw, gzip, zlib or bzip2)")


def _pieces(f, encoding):
    """Decompressed pieces (at most 16 MiB each) of the gzip, zlib or bzip2 stream read from `f`."""
    import bz2
    import zlib

    # 32 + MAX_WBITS: a zlib or a gzip stream, told by its header
    dec = zlib.decompressobj(32 + zlib.MAX_WBITS) if encoding in ("gzip", "zlib") else bz2.BZ2Decompressor()
    while True:
        raw = f.read(1 << 20)
        if not raw:
            return
        if encoding in ("gzip", "zlib"):
            while raw:
                piece = dec.decompress(raw, 1 << 24)
                raw = dec.unconsumed_tail
                yield piece
                if dec.eof:
                    return
        else:
            yield dec.decompress(raw, 1 << 24)
            while not dec.eof and not dec.needs_input:
                yield dec.decompress(b"", 1 << 24)
            if dec.eof:
                return


def inflate_slices(path: Path, where: str, offset: int, encoding: str, dtype: np.dtype | str, shape: tuple,
                   z0: int, z1: int) -> np.ndarray:
    """Slices ``z0:z1`` of a compressed stream of voxels.

    Parameters
    ----------
    path : Path
    where : str
        Names the file in errors.
    offset : int
        Byte where the stream starts.
    encoding : {'gzip', 'zlib', 'bzip2'}
    dtype : dtype-like
    shape : (nz, ny, nx)
    z0, z1 : int
        Stored slices to return.

    Returns
    -------
    (z1 - z0, ny, nx) ndarray

    Raises
    ------
    InputError
        A stream that cannot be decompressed or ends early.
    """
    import zlib

    dtype = np.dtype(dtype)
    per_slice = int(shape[1]) * int(shape[2]) * dtype.itemsize
    skip, want = z0 * per_slice, (z1 - z0) * per_slice
    out = np.empty((z1 - z0,) + tuple(shape[1:]), dtype=dtype)
    buf = out.reshape(-1).view(np.uint8)
    got = 0
    try:
        with open(path, "rb") as f:
            f.seek(offset)
            for piece in _pieces(f, encoding):
                if skip:
                    cut = min(skip, len(piece))
                    piece, skip = piece[cut:], skip - cut
                n = min(len(piece), want - got)
                buf[got:got + n] = np.frombuffer(piece, np.uint8, n)
                got += n
                if got >= want:
                    break
    except (zlib.error, OSError, EOFError, ValueError) as err:
        raise InputError(f"{where}: cannot decompress the {encoding} data ({err})") from None
    if got < want:
        raise InputError(f"{where}: the {encoding} data ends early ({human_bytes(z0 * per_slice + got)} of "
                         f"{human_bytes(z1 * per_slice)}): truncated")
    return out


def finite_float(text: str, where: str, what: str) -> float:
    """A header value as a finite float.

    Parameters
    ----------
    text : str
    where : str
        Names the file in errors.
    what : str
        Names the value in errors.

    Returns
    -------
    float

    Raises
    ------
    InputError
        Not a number, or not finite.
    """
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise InputError(f"{where}: {what} {text!r} is not a number") from None
    if not math.isfinite(v):
        raise InputError(f"{where}: {what} {text!r} is not finite")
    return v
