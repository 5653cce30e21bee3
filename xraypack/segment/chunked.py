"""Segmentation of a volume larger than memory, by z-slabs with overlap.

:func:`segment_volume_chunked` gives the rod table of
:func:`~xraypack.segment.segment_volume` while holding only one slab of the
volume (and its intermediate images) in memory at a time:

1. **Global measurements, once**: the noise, the container (from the whole
   stack read slice by slice) and the binarisation thresholds (from the same
   regular subsample of the volume the in-memory pipeline uses; with
   denoising, that subsample is taken from the slabs smoothed one at a time),
   the rod radius from the distance map of the same central crop.
2. **Slabs**: the volume is cut in z into *cores* of ``chunk_size`` slices;
   each slab is its core plus ``overlap`` slices above and below (the halo).
   On every slab the in-memory stages run unchanged: binarise with the global
   thresholds, distance transform, rod cores, rod-model repair, flood,
   geometry.
3. **Ownership**: a rod belongs to the slab whose core contains its centroid
   and is taken whole from that slab (the overlap is at least a rod length
   plus a margin, so the rod and its neighbours lie inside the slab); the
   copies found by the other slabs are dropped. Label IDs are made global as
   ``(slab, rank)`` and renumbered consecutively at the end.

Estimates that the in-memory pipeline takes over the whole volume (the core
fraction, the rod length from the cores, its check against the rods found)
are made from every slab's owned rods in extra passes over the slabs, so that
the same options give the same decisions. Without a rod-length hint this is
three or four passes; with ``rod_length`` and ``rod_diameter`` two.

Without Dask the slabs are processed one after another (peak memory: one
slab). With ``workers`` (or ``scheduler``) they are Dask tasks on a local
cluster of that many single-threaded processes (peak memory: one slab per
worker); a memory-mapped TIFF is reopened inside each worker, so no volume
data travels through the scheduler.

The label volume, when asked for (``labels=PATH``), is written to disk slab
by slab (never held in memory): ``.npy`` (int32, memory-mapped back as
``result.labels``) or ``.tif`` (ImageJ, uint16 or float32 like ``xraypack
segment --labels``, uncompressed so that it can be memory-mapped back).
"""

from __future__ import annotations

import math
import mmap
import os
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..progress import Bar
from ..volume import Volume, check_voxel_size
from .binarise import BinariseReport, _otsu, denoise_decision, measure_noise, midpoint_threshold, \
    sample_voxels, smooth, threshold_from_sample
from .container import find_container
from .distance import distance_map
from .flood import flood
from .geometry import RodGeometry, label_sums, moments_from_sums, rod_geometry
from .markers import CORE_LEVEL, core_markers, estimate_length, estimate_radius
from .pipeline import CORE_GREY, SegmentResult, _check_hints, _check_options, _Clock, _grey_crops, _to_table
from .relabel import relabel
from .repair import RodModel, _shape_stats, absorb_fragments, repair_markers, split_overfull
from .topcut import apply_top_cut

__all__ = ["segment_volume_chunked", "default_overlap"]

#: Bits of a staged label given to the rank of a rod within its slab (the rest: the slab).
RANK_BITS = 20
#: Side (voxels) of the central crop the rod radius is measured on (as in the pipeline).
RADIUS_CROP = 160
#: Side (voxels) of the central probe the first rod-length guess (for the overlap) comes from.
PROBE = 192
#: Relative change of the rod length that makes the pipeline repair again (as in pipeline.py).
LENGTH_RECHECK = 0.03
#: Bytes read through a memory map before its pages are handed back to the OS.
RELEASE_BYTES = 256 * 2**20


def default_overlap(length, diameter, voxel_z) -> int:
    """Halo (slices) above and below each slab core: one rod length plus a diameter plus 4 voxels."""
    return int(math.ceil((length + diameter) / voxel_z)) + 4


# --------------------------------------------------------------------------- reading

def _release(data) -> None:
    """Hand the pages of a read-only memory map back to the OS (they stay in the page cache)."""
    mm = getattr(data, "_mmap", None)
    if isinstance(mm, mmap.mmap) and hasattr(mm, "madvise"):
        try:
            mm.madvise(mmap.MADV_DONTNEED)
        except (OSError, ValueError):
            pass


class _Paged:
    """Array-like view of a (memory-mapped or Dask) volume that reads with ``np.asarray``.

    Pages of a memory map are released every :data:`RELEASE_BYTES`, so that a
    pass over the whole stack (the container, the sample) does not leave it
    resident in this process.
    """

    def __init__(self, data):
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
            _release(self.data)
            self._read = 0
        return out

    def slab(self, e0, e1):
        out = self[e0:e1]
        _release(self.data)
        self._read = 0
        return out


class _MemmapSlab:
    """A slab of a memory-mapped volume, reopened where it is read (picklable, tiny)."""

    def __init__(self, root: np.memmap, key, e0, e1):
        self.filename, self.offset = root.filename, root.offset
        self.dtype, self.shape, self.key = root.dtype, root.shape, key
        self.e0, self.e1 = e0, e1

    def read(self):
        m = np.memmap(self.filename, dtype=self.dtype, mode="r", offset=self.offset, shape=self.shape)
        out = np.array(m[self.key][self.e0:self.e1])
        del m
        return out


def _memmap_key(a):
    """``(root memmap, key)`` with ``root[key]`` the same view as ``a``; None if not such a view."""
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


# --------------------------------------------------------------------------- masks

@dataclass(frozen=True)
class _Mask:
    """The pipeline's container mask, computed for any block of the volume (never whole).

    ``kind`` None: no mask; ``'floor'``: above the floor; ``'full'``: above the
    floor and inside the inner radius.
    """

    kind: str | None
    shape: tuple
    spacing: tuple
    floor: float = 0.0
    center: tuple = (0.0, 0.0)
    radius: float = math.inf

    def __getitem__(self, key):
        key = key if isinstance(key, tuple) else (key,)
        key = key + (slice(None),) * (3 - len(key))
        idx = [np.arange(n)[k] for n, k in zip(self.shape, key)]
        z, y, x = ((np.atleast_1d(i) + 0.5) * d for i, d in zip(idx, self.spacing))
        m = np.broadcast_to((z > self.floor)[:, None, None], (z.size, y.size, x.size))
        if self.kind == "full":
            disk = (y[:, None] - self.center[0]) ** 2 + (x[None, :] - self.center[1]) ** 2 < self.radius ** 2
            m = m & disk[None]
        m = np.ascontiguousarray(m)
        return m.reshape(tuple(i.size for i in idx if np.ndim(i)))


# --------------------------------------------------------------------------- per slab

@dataclass(frozen=True)
class _Params:
    """Everything a slab task needs (small and picklable)."""

    nz: int
    spacing: tuple
    mask: _Mask
    method: str
    sigma: float
    threshold: float
    core_threshold: float
    contrast: float
    peaks: tuple
    shape: str
    radius: float = float("nan")      # core ridge radius a
    length: float = float("nan")      # rod length L
    a_full: float = float("nan")      # rod radius for the geometry's trimming
    labels_path: str | None = None
    labels_offset: int = 0


def _binarise_slab(raw, e0, p: _Params):
    """Binary and core binary of a slab, with the global thresholds (as :func:`.binarise.binarise`)."""
    work = smooth(raw, p.sigma) if p.sigma > 0 else raw
    if p.method != "hysteresis":
        binary = work > p.threshold
    else:
        from skimage.filters import apply_hysteresis_threshold

        q = 0.25 * p.contrast
        binary = apply_hysteresis_threshold(work, p.threshold - q, p.threshold + q)
    mask = None
    if p.mask.kind is not None:
        mask = p.mask[e0:e0 + raw.shape[0]]
        binary &= mask
    core = (work > p.core_threshold) & binary
    return binary, core, mask


def _owned(center_z, e0, c0, c1, dz):
    """Rows whose centroid (slab coordinates, mm) lies in the core slices ``c0..c1``."""
    z = center_z + e0 * dz
    return np.isfinite(z) & (z >= c0 * dz) & (z < c1 * dz)


def _slab_task(slab, c0, c1, e0, p: _Params, what: tuple, index: int = 0) -> dict:
    """Run the stages named in `what` on one slab; return the owned results (small)."""
    raw = slab.read() if isinstance(slab, _MemmapSlab) else np.asarray(slab)
    out = {}
    if "sample" in what:
        # Smoothed grey values on the pipeline's subsample grid, inside this core.
        work = smooth(raw, p.sigma)
        step = _sample_step(p)
        k = np.arange(((c0 + step - 1) // step) * step, c1, step)
        vals = work[k - e0, ::step, ::step]
        if p.mask.kind is not None:
            vals = vals[p.mask[k[0]:k[-1] + 1:step, ::step, ::step]] if k.size else vals.reshape(-1)
        out["sample"] = vals.reshape(-1).astype(np.float64)
        return out
    if raw.dtype.kind == "f" and not np.isfinite(raw).all():
        raise InputError(f"volume: contains NaN or infinite values (slices {e0}..{e0 + raw.shape[0]})")
    vs = p.spacing
    binary, core, mask = _binarise_slab(raw, e0, p)
    cs = slice(c0 - e0, c1 - e0)
    if "stats" in what:
        out["n_binary"] = int(np.count_nonzero(binary[cs]))
        out["n_core"] = int(np.count_nonzero(core[cs]))
        out["projection"] = binary[cs].any(axis=0)
    if not ({"cores", "pieces", "rods"} & set(what)):
        return out
    dist = distance_map(core, vs)
    del core
    vmax = max(vs)
    markers, n_cores = core_markers(dist, p.radius)
    if "cores" in what:
        sums = label_sums(markers, n_cores, spacing=vs)
        mom = moments_from_sums(sums)
        out["core_sums"] = sums[_owned(mom.centroid[:, 0], e0, c0, c1, vs[0])]
    grey = _grey_crops(raw, BinariseReport(p.threshold, p.method, 0, p.contrast, 0, p.sigma, "", peaks=p.peaks),
                       mask)
    if "pieces" in what:
        rough = RodModel(radius=p.radius, length=p.length, voxel=vmax, length_known=False)
        pieces, n_pieces, _ = repair_markers(markers.copy(), n_cores, dist, rough, spacing=vs, grey=grey)
        sums = label_sums(pieces, n_pieces, spacing=vs)
        del pieces
        out["piece_sums"] = sums[_owned(moments_from_sums(sums).centroid[:, 0], e0, c0, c1, vs[0])]
    if "rods" in what:
        out.update(_rods(markers, n_cores, dist, binary, grey, raw.shape, c0, c1, e0, p, index))
    return out


def _rods(markers, n_cores, dist, binary, grey, shape, c0, c1, e0, p: _Params, index):
    """Repair, flood and geometry on a slab (the pipeline's steps); the owned rods."""
    vs, vmax = p.spacing, max(p.spacing)
    model = RodModel(radius=p.radius, length=p.length, voxel=vmax)
    markers, n, rrep = repair_markers(markers, n_cores, dist, model, spacing=vs, grey=grey)
    seed_sums = label_sums(markers, n, spacing=vs)
    labels = flood(markers, binary, dist, out=markers)  # the markers are not needed after
    del markers
    geo = rod_geometry(labels, n, spacing=vs, radius_hint=p.a_full, shape=p.shape,
                       init=moments_from_sums(seed_sums))
    again, n_again, _ = split_overfull(labels, geo, dist, model, spacing=vs, grey=grey)
    if again is not None:
        seed_sums = label_sums(again, n_again, spacing=vs)
        labels, n = flood(again, binary, dist, out=again), n_again
        del again
        geo = rod_geometry(labels, n, spacing=vs, radius_hint=p.a_full, shape=p.shape,
                           init=moments_from_sums(seed_sums))
    del dist, binary
    labels, n_merged, absorbed, mapping = absorb_fragments(labels, geo, model, spacing=vs)
    if absorbed:
        merged = np.zeros((n_merged, seed_sums.shape[1]))
        np.add.at(merged, mapping[1:] - 1, seed_sums)
        n = n_merged
        geo = rod_geometry(labels, n, spacing=vs, radius_hint=p.a_full, shape=p.shape,
                           init=moments_from_sums(merged))
    own = _owned(geo.center[:, 0], e0, c0, c1, vs[0])
    # Faces: the slab's y and x faces are the volume's; its z faces only at the ends.
    e1 = e0 + shape[0]
    real = [labels[:, 0], labels[:, -1], labels[:, :, 0], labels[:, :, -1]]
    inner = []
    (real if e0 == 0 else inner).append(labels[0])
    (real if e1 == p.nz else inner).append(labels[-1])
    edge, cut = np.zeros(n + 1, bool), np.zeros(n + 1, bool)
    for f in real:
        edge[np.unique(f)] = True
    for f in inner:
        cut[np.unique(f)] = True
    ids = np.flatnonzero(own)
    if ids.size >= 2**RANK_BITS:
        raise InputError(f"chunk_size: slab {index} holds {ids.size} rods; use a smaller chunk size")
    center = geo.center[ids].copy()
    center[:, 0] += e0 * vs[0]
    rows = {"center": center, "axis": geo.axis[ids], "length": geo.length[ids], "diameter": geo.diameter[ids],
            "n_voxels": geo.n_voxels[ids], "fill": geo.fill[ids], "residual": geo.residual[ids],
            "edge": edge[1:][ids]}
    if p.labels_path is not None:
        lut = np.zeros(n + 1, dtype=np.int32)
        lut[ids + 1] = (index << RANK_BITS) + np.arange(1, ids.size + 1, dtype=np.int32)
        staged = relabel(labels, lut)
        ny, nx = shape[1:]
        m = np.memmap(p.labels_path, dtype=np.int32, mode="r+", shape=shape,
                      offset=p.labels_offset + e0 * ny * nx * 4)
        sel = staged > 0
        m[sel] = staged[sel]
        m.flush()
        del m
    return {"rows": rows, "cut": int(cut[1:][ids].sum()), "repair": rrep.as_dict(), "absorbed": absorbed}


def _sample_step(p: _Params) -> int:
    from .binarise import SAMPLE

    size = p.nz * p.mask.shape[1] * p.mask.shape[2]
    return max(1, int(round((size / SAMPLE) ** (1 / 3))))


# --------------------------------------------------------------------------- the driver

class _Runner:
    """Runs a pass of slab tasks: a plain loop, or Dask tasks on a local cluster."""

    def __init__(self, data, workers, scheduler, bars=False):
        self.data, self.paged = data, _Paged(data)
        self.client = self.cluster = None
        self.bars = bars
        mk = _memmap_key(data) if isinstance(data, np.ndarray) else None
        self.memmap = mk
        if workers not in (None, 1) or scheduler is not None:
            try:
                import distributed  # noqa: F401
            except ImportError:
                raise InputError("workers: running slabs in parallel needs Dask; "
                                 "install it with pip install 'xraypack[dask]'") from None
            from ..sweep import _client

            self.client, self.cluster = _client(int(workers or 1), scheduler)

    def close(self):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def _slab(self, e0, e1):
        if self.memmap is not None:
            return _MemmapSlab(*self.memmap, e0, e1)
        return self.data[e0:e1]

    def run(self, layout, p: _Params, what: tuple, label: str):
        results = [None] * len(layout)
        with Bar(f"segment: {label:<10}", len(layout), enabled=self.bars) as bar:
            if self.client is None:
                for i, (c0, c1, e0, e1) in enumerate(layout):
                    slab = self.paged.slab(e0, e1) if self.memmap is None else _MemmapSlab(*self.memmap, e0, e1)
                    results[i] = _slab_task(slab, c0, c1, e0, p, what, i)
                    del slab
                    bar.update()
                return results
            import dask
            from distributed import as_completed

            tasks = [dask.delayed(_slab_task, pure=False)(self._slab(e0, e1), c0, c1, e0, p, what, i)
                     for i, (c0, c1, e0, e1) in enumerate(layout)]
            futures = self.client.compute(tasks)
            index = {f.key: i for i, f in enumerate(futures)}
            for f in as_completed(futures):
                results[index[f.key]] = f.result()
                bar.update()
        return results


def _layout(nz, chunk_size, overlap):
    """Slabs as ``(core start, core stop, slab start, slab stop)`` slices."""
    starts = range(0, nz, chunk_size)
    return [(c0, min(c0 + chunk_size, nz), max(c0 - overlap, 0), min(c0 + chunk_size + overlap, nz))
            for c0 in starts]


def _global_threshold(src, mask, method, denoise, where, run_sample):
    """The thresholds :func:`.binarise.binarise` would choose for the whole volume.

    The same steps as there, on the whole volume's subsample; with
    denoising, the subsample of the smoothed volume comes from
    ``run_sample(sigma)`` (slab by slab).
    """
    if method not in ("midpoint", "otsu", "hysteresis"):
        raise InputError(f"threshold: {method!r} is not 'midpoint', 'otsu' or 'hysteresis'")
    noise = measure_noise(src, mask, where=where)
    sigma, decision = denoise_decision(noise, denoise, CORE_GREY)
    if sigma > 0:
        values = run_sample(sigma)
        thr = _otsu(values)
    else:
        values = sample_voxels(src, mask)
        thr = noise.threshold
    thr, peaks = threshold_from_sample(values, thr, noise, sigma, method)
    rep = BinariseReport(threshold=thr, method=method, noise_sigma=noise.sigma, contrast=noise.contrast,
                         cnr=noise.cnr, denoise_sigma=sigma, decision=decision,
                         peaks=(float(peaks[0]), float(peaks[1])))
    rep.core_threshold = float(peaks[0] + CORE_GREY * (peaks[1] - peaks[0]))
    return rep


def _probe(src, p: _Params, side, halo):
    """Distance map of a central box (``side`` a side, plus ``halo``) and its inner slices."""
    box, inner = [], []
    for n in src.shape:
        s0 = max(0, (n - side) // 2)
        s1 = s0 + min(n, side)
        b0, b1 = max(s0 - halo, 0), min(s1 + halo, n)
        box.append(slice(b0, b1))
        inner.append(slice(s0 - b0, s1 - b0))
    raw = src[tuple(box)]
    work = smooth(raw, p.sigma) if p.sigma > 0 else raw
    binary = work > p.threshold
    if p.mask.kind is not None:
        binary &= p.mask[tuple(box)]
    core = (work > p.core_threshold) & binary
    if not core.any():
        core = binary
    return distance_map(core, p.spacing), tuple(inner), tuple(box)


def segment_volume_chunked(volume, *, chunk_size: int | None = None, overlap: int | None = None,
                           workers: int | None = None, scheduler: str | None = None, labels=None,
                           rod_diameter=None, rod_length=None, top_cut=None, container_radius=None,
                           container_center=None, voxel_size=None, shape: str = "cylinder",
                           threshold: str = "midpoint", denoise="auto", verbose: bool = False,
                           progress=None, bars=False) -> SegmentResult:
    """Reconstruct every rod of a CT volume too large for memory, slab by slab.

    Parameters
    ----------
    volume : Volume, (nz, ny, nx) ndarray or memory map, or Dask array
        Grey values, rods brighter than air; slice 0 at the bottom. A
        read-only memory map from :func:`~xraypack.volume.read_volume` is read
        one slab at a time.
    chunk_size : int, optional
        Slices in the core of each slab. Default ``max(4 * overlap, 64)``.
    overlap : int, optional
        Slices added above and below each core (the halo); at least half a rod
        length plus a diameter. Default :func:`default_overlap` (one rod length
        plus a diameter plus 4 voxels), from the hints or a first estimate.
    workers : int, optional
        Process the slabs as Dask tasks on a local cluster of this many
        processes (needs ``xraypack[dask]``); default: one after another.
    scheduler : str, optional
        Address of an existing Dask scheduler instead (the volume's file and
        `labels` must be on a file system the workers share).
    labels : path-like, optional
        Write the label volume here (``.npy``: int32; ``.tif``: ImageJ uint16 or
        float32), slab by slab; ``result.labels`` is then a read-only memory
        map of it. Default: no label volume (``result.labels`` is None).
    rod_diameter, rod_length, top_cut, container_radius, container_center, voxel_size, shape, \
threshold, denoise, verbose, progress
        As in :func:`~xraypack.segment.segment_volume`.
    bars : bool or None
        A progress bar per pass over the slabs (None: when stderr is a
        terminal; True always; False, the default, never).

    Returns
    -------
    SegmentResult
        The rods, as :func:`~xraypack.segment.segment_volume` gives them;
        ``report['chunks']`` describes the slabs and ``report['chunks']['cut_rods']``
        counts owned rods that reached the end of their slab (0 unless the
        overlap is too small).

    Raises
    ------
    InputError
        As :func:`~xraypack.segment.segment_volume`, and for a bad `chunk_size`,
        `overlap` or `labels` path, or `workers` without Dask.
    """
    clock = _Clock(verbose, progress, bars)
    if isinstance(volume, Volume):
        data, vs = volume.data, check_voxel_size(voxel_size if voxel_size is not None else volume.voxel_size)
        where = f"volume {volume.path}" if volume.path is not None else "volume"
    else:
        if voxel_size is None:
            raise InputError("voxel_size: needed when the volume is a bare array")
        data, vs = volume, check_voxel_size(voxel_size)
        where = "volume"
    if not hasattr(data, "shape") or not hasattr(data, "dtype"):
        data = np.asarray(data)
    if len(data.shape) != 3:
        raise InputError(f"{where}: is {len(data.shape)}-D with shape {tuple(data.shape)}; "
                         "expected a 3-D stack (z, y, x)")
    if shape not in ("cylinder", "spherocylinder"):
        raise InputError(f"shape: {shape!r} is not 'cylinder' or 'spherocylinder'")
    for name, v in (("chunk_size", chunk_size), ("overlap", overlap), ("workers", workers)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < (0 if name == "overlap" else 1)):
            raise InputError(f"{name}: must be a positive whole number of {'slices' if name != 'workers' else 'processes'}, got {v!r}")
    d_hint, l_hint, cut, r_hint, center_yx = _check_options(
        data.shape, vs, shape=shape, rod_diameter=rod_diameter, rod_length=rod_length, top_cut=top_cut,
        container_radius=container_radius, container_center=container_center)
    extent = tuple(n * d for n, d in zip(data.shape, vs))
    nz, ny, nx = data.shape
    labels_path = None
    if labels is not None:
        labels_path = Path(labels)
        if labels_path.suffix.lower() not in (".npy", ".tif", ".tiff"):
            raise InputError(f"labels {labels_path}: must end in .npy, .tif or .tiff")
        if not labels_path.parent.is_dir():
            raise InputError(f"labels {labels_path}: folder {labels_path.parent} does not exist")
    report: dict = {"shape": [nz, ny, nx], "voxel_size": list(vs), "rod_shape": shape}

    runner = _Runner(data, workers, scheduler, clock.bars)
    staged = None
    try:
        src = runner.paged
        # --- container (the whole stack, slice by slice)
        try:
            noise0 = measure_noise(src, where=where)
        except InputError:
            if data.dtype.kind == "f" and not np.isfinite(sample_voxels(src)).all():  # the slabs check every voxel
                raise InputError(f"{where}: contains NaN or infinite values") from None
            raise
        thr0 = midpoint_threshold(sample_voxels(src), noise0.threshold, noise0.sigma)
        cont = find_container(src, vs, thr0, radius=r_hint, center=center_yx)
        _release(data)
        known_radius = math.isfinite(cont.radius)
        kind = None
        if cont.wall_found or cont.floor_found or r_hint is not None:
            kind = "full" if known_radius else "floor"
        mask = _Mask(kind, (nz, ny, nx), vs, cont.floor, tuple(cont.center), cont.radius)
        height = extent[0] - cont.floor
        if cut is not None and cut > height:
            raise InputError(f"top_cut: {cut:g} mm is above the top of the volume ({height:g} mm above the floor)")
        clock.lap("container", f"wall {'found' if cont.wall_found else 'not seen'}, "
                  f"floor {'found' if cont.floor_found else 'not seen'}")
        if known_radius:
            _check_hints(d_hint, l_hint, cont.radius, height)

        # --- thresholds (global)
        base = _Params(nz=nz, spacing=vs, mask=mask, method=threshold, sigma=0.0, threshold=0.0,
                       core_threshold=0.0, contrast=0.0, peaks=(0.0, 0.0), shape=shape)

        def run_sample(sigma):
            halo = int(4.0 * sigma + 0.5) + 1
            lay = _layout(nz, max(chunk_size or 64, 2 * halo), halo)
            parts = runner.run(lay, replace(base, sigma=sigma), ("sample",), "sample")
            return np.concatenate([q["sample"] for q in parts])

        brep = _global_threshold(src, None if kind is None else mask, threshold, denoise, where, run_sample)
        _release(data)
        p = replace(base, sigma=brep.denoise_sigma, threshold=brep.threshold,
                    core_threshold=brep.core_threshold, contrast=brep.contrast, peaks=brep.peaks)
        report["binarise"] = brep.as_dict()
        clock.lap("binarise", brep.decision)

        # --- rod radius (central crop, as the pipeline) and a first length for the overlap
        vmax = max(vs)
        a = a_from = None
        if d_hint is None:
            halo = 16
            while True:
                dist, inner, _ = _probe(src, p, RADIUS_CROP, halo)
                if float(dist[inner].max(initial=0.0)) < 0.5 * halo * min(vs) or halo >= max(data.shape):
                    break
                halo *= 2
            a, a_from = estimate_radius(dist[inner], crop=RADIUS_CROP), "estimated from the distance map"
            del dist
            _release(data)
        if overlap is None:
            if l_hint is not None:
                L0 = l_hint
            else:
                L0 = _first_length(src, p, a if a is not None else 0.5 * d_hint * 0.8, vs)
                _release(data)
            D0 = d_hint if d_hint is not None else 2.5 * a
            ov = default_overlap(L0, D0, vs[0])
        else:
            ov = int(overlap)
        cs = int(chunk_size) if chunk_size is not None else max(4 * ov, 64)
        layout = _layout(nz, cs, ov)
        if len(layout) >= 2**(31 - RANK_BITS):
            raise InputError(f"chunk_size: {cs} slices give {len(layout)} slabs; at most "
                             f"{2**(31 - RANK_BITS) - 1} (use a larger chunk size)")
        clock.lap("markers", f"slabs of {cs} slices + {ov} above and below: {len(layout)} slabs")

        # --- pass 1: counts (core fraction), material footprint, and the cores when possible
        with_cores = l_hint is None and a is not None
        what = ("stats", "cores") if with_cores else ("stats",)
        res = runner.run(layout, replace(p, radius=a if a is not None else 1.0), what, "stats")
        n_bin = sum(r["n_binary"] for r in res)
        if n_bin == 0:
            raise InputError(f"{where}: no voxel is above the threshold {brep.threshold:g} inside the container")
        core_fraction = sum(r["n_core"] for r in res) / max(float(n_bin), 1.0)
        projection = np.logical_or.reduce([r["projection"] for r in res])
        if a is None:
            a, a_from = 0.5 * d_hint * math.sqrt(core_fraction), "option"
        p = replace(p, radius=a)
        clock.lap("distance", f"core fraction {core_fraction:.3f}")

        # --- rod length from the owned cores (as the pipeline)
        L, L_from = l_hint, "option"
        if l_hint is None:
            if not with_cores:
                res = runner.run(layout, p, ("cores",), "cores")
            sums = np.concatenate([r["core_sums"] for r in res])
            _, clen, cwid, _ = _shape_stats(sums)
            L, L_from = estimate_length(clen, cwid, a, CORE_LEVEL, voxel=0.5 * vmax), "estimated from the rod cores"
            rough = RodModel(radius=a, length=L, voxel=vmax, length_known=False)
            # share of the core volume in joined cores (as the pipeline)
            joined_share = float(sums[cwid > rough.max_width(CORE_LEVEL), 0].sum() / max(sums[:, 0].sum(), 1.0))
            if joined_share > 0.05:
                res = runner.run(layout, replace(p, length=L), ("pieces",), "pieces")
                _, plen, pwid, _ = _shape_stats(np.concatenate([r["piece_sums"] for r in res]))
                L = estimate_length(plen, pwid, a, CORE_LEVEL, voxel=0.5 * vmax, quantile=85.0)
            clock.lap("markers", f"core radius {a:.4g} mm, L = {L:.4g} mm ({L_from})")
        a_full = 0.5 * d_hint if d_hint else a / math.sqrt(max(core_fraction, 1e-6))
        need = int(math.ceil((0.5 * L + 2 * a_full) / vs[0]))
        if ov < need:
            if overlap is not None:
                raise InputError(f"overlap: {ov} slices is less than half a rod length plus a diameter "
                                 f"({need} slices); rods would be cut")
            ov = default_overlap(L, 2 * a_full, vs[0])
            layout = _layout(nz, max(cs, 4 * ov) if chunk_size is None else cs, ov)

        # --- pass 3: the rods (twice when the length estimate is off by > LENGTH_RECHECK)
        if labels_path is not None:
            staged = _stage(labels_path, (nz, ny, nx))
        for attempt in range(2):
            pr = replace(p, length=L, a_full=a_full,
                         labels_path=None if staged is None else str(staged[0]),
                         labels_offset=0 if staged is None else staged[1])
            res = runner.run(layout, pr, ("rods",), "rods")
            geo = _concat([r["rows"] for r in res])
            clock.lap("flood", f"{len(geo.length)} rods owned by {len(layout)} slabs")
            if l_hint is not None:
                break
            whole = ~geo.edge & np.isfinite(geo.length) & (geo.n_voxels > 0)
            L_found = float(np.median(geo.length[whole])) if whole.any() else L
            if abs(L_found - L) <= LENGTH_RECHECK * L:
                break
            L, L_from = L_found, "estimated from the rods found (second pass)"
            if staged is not None:
                _zero(staged, (nz, ny, nx))
        rrep = {}
        for r in res:
            for k, v in r["repair"].items():
                rrep[k] = rrep.get(k, 0) + v
        report["repair"] = rrep
        report["fragments_absorbed"] = int(sum(r["absorbed"] for r in res))
        report["chunks"] = {"chunk_size": cs, "overlap": ov, "slabs": len(layout),
                            "workers": workers or 1, "cut_rods": int(sum(r["cut"] for r in res))}
        clock.lap("geometry")
        if not known_radius:
            jj, ii = np.nonzero(projection)
            r = np.hypot((jj + 0.5) * vs[1] - cont.center[0], (ii + 0.5) * vs[2] - cont.center[1])
            cont.radius = float(r.max() + 0.5 * max(vs[1], vs[2])) if r.size else 0.5 * min(extent[1:])
            cont.source["radius"] = "extent of the rod material (no wall seen)"
            _check_hints(d_hint, l_hint, cont.radius, height)
        result_labels = None
        if staged is not None:
            counts = [len(r["rows"]["length"]) for r in res]
            result_labels = _finish_labels(staged, labels_path, (nz, ny, nx), counts, vs)
            staged = None
    finally:
        runner.close()
        if staged is not None:
            Path(staged[0]).unlink(missing_ok=True)

    table = _to_table(geo, cont, vs, shape, height, report)
    report.update({"container": cont.as_dict(), "core_ridge_radius": a, "rod_radius_from": a_from,
                   "rod_length_used": L, "rod_length_from": L_from, "rods": table.n})
    _summarise(table, report)
    if cut is not None:
        table = apply_top_cut(table, cut)
        report["top_cut_removed"] = table.meta["top_cut_removed"]
    table.meta.update({
        "voxel_size": vs[0] if len(set(vs)) == 1 else list(vs),
        "rod_diameter_hint": d_hint if d_hint is not None else "none",
        "rod_length_hint": l_hint if l_hint is not None else "none",
        "rod_diameter_estimate": report.get("rod_diameter_found", float("nan")),
        "rod_length_estimate": report.get("rod_length_found", float("nan")),
        "threshold": brep.threshold, "threshold_method": threshold, "denoise": brep.decision,
        "container_radius_from": cont.source.get("radius"), "container_center_from": cont.source.get("center"),
        "floor_from": cont.source.get("floor"), "wall_fit_residual": cont.residual,
        "chunk_size": cs, "chunk_overlap": ov,
    })
    clock.lap("table", f"{table.n} rods")
    report["timings"] = dict(clock.timings)
    return SegmentResult(table=table, labels=result_labels, timings=dict(clock.timings), report=report)


def _summarise(table, report):
    """Median rod size and dominant orientation into the report (as the pipeline)."""
    from ..rodtable import canonical_axes

    if not table.n:
        return
    report["rod_length_found"] = float(np.median(table.lengths))
    report["rod_diameter_found"] = float(np.median(table.diameters))
    q = np.einsum("n,ni,nj->ij", table.lengths, table.axes, table.axes) / table.lengths.sum()
    w, v = np.linalg.eigh(q)
    report["dominant_axis"] = [float(c) for c in canonical_axes(v[:, -1])[0]]
    report["dominant_order"] = float(1.5 * w[-1] - 0.5)
    report["S_vertical"] = float(np.mean(1.5 * table.axes[:, 2] ** 2 - 0.5))


def _first_length(src, p: _Params, a, vs):
    """A first rod length (mm) for the overlap: cores of a central probe not cut by its faces."""
    dist, _, box = _probe(src, p, PROBE, 0)
    markers, n = core_markers(dist, a)
    del dist
    if n == 0:
        raise InputError("volume: no rod cores found to estimate the rod length from")
    cut = np.zeros(n + 1, bool)
    for axis, sl in enumerate(box):
        for end, at_volume_face in ((0, sl.start == 0), (-1, sl.stop == src.shape[axis])):
            if not at_volume_face:
                cut[np.unique(np.take(markers, end, axis=axis))] = True
    sums = label_sums(markers, n, spacing=vs)
    _, clen, cwid, _ = _shape_stats(sums)
    whole = ~cut[1:]
    if not whole.any():
        # every core crosses the probe: rods are longer than it
        return float(PROBE * max(vs))
    return estimate_length(clen[whole], cwid[whole], a, CORE_LEVEL, voxel=0.5 * max(vs))


def _concat(parts) -> RodGeometry:
    keys = ("center", "axis", "length", "diameter", "n_voxels", "fill", "residual", "edge")
    return RodGeometry(**{k: np.concatenate([q[k] for q in parts]) if parts else np.zeros((0, 3) if k in
                          ("center", "axis") else 0) for k in keys})


# --------------------------------------------------------------------------- label volume on disk

def _stage(path: Path, shape):
    """A zeroed int32 .npy next to `path` for the slabs to write into: ``(file, data offset)``."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".staged.npy", dir=path.parent)
    os.close(fd)
    m = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.int32, shape=shape)
    offset = m.offset
    del m
    return Path(tmp), offset


def _zero(staged, shape):
    m = np.memmap(staged[0], dtype=np.int32, mode="r+", offset=staged[1], shape=shape)
    for k in range(0, shape[0], 64):
        m[k:k + 64] = 0
    m.flush()
    del m


def _finish_labels(staged, path: Path, shape, counts, vs):
    """Staged ``(slab, rank)`` labels -> consecutive rod labels, written to `path`; a read-only map."""
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    n = int(sum(counts))
    m = np.memmap(staged[0], dtype=np.int32, mode="r+", offset=staged[1], shape=shape)
    step = 32

    def pages():
        for k in range(0, shape[0], step):
            v = np.asarray(m[k:k + step])
            g = np.where(v > 0, first[v >> RANK_BITS] + (v & (2**RANK_BITS - 1)), 0)
            yield k, g

    if path.suffix.lower() == ".npy":
        for k, g in pages():
            m[k:k + step] = g
        m.flush()
        _release(m)
        del m
        os.replace(staged[0], path)
        return np.load(path, mmap_mode="r")
    import tifffile

    from ..outputs import atomic_file

    dtype = np.uint16 if n < 65536 else np.float32
    with atomic_file(path, what="label volume") as tmp:
        out = tifffile.memmap(tmp, shape=shape, dtype=dtype, imagej=True, photometric="minisblack",
                              resolution=(1.0 / vs[2], 1.0 / vs[1]),
                              metadata={"spacing": vs[0], "unit": "mm", "axes": "ZYX"})
        for k, g in pages():
            out[k:k + step] = g.astype(dtype)
            if k % (8 * step) == 0:
                out.flush()
                _release(out)
        out.flush()
        del out
    del m
    Path(staged[0]).unlink(missing_ok=True)
    return tifffile.memmap(path, mode="r")
