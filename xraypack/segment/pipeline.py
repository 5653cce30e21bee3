"""The scan pipeline: CT volume -> rod table (the paper's section 3.2).

One driver for a volume in memory and for a stack larger than memory:

1. **Global measurements, once** (:mod:`.survey`): the noise, the container,
   the binarisation thresholds, the rod radius and the rod length.
2. **The per-slab chain** (:mod:`.slabs`): binarise -> distance -> markers ->
   repair -> flood -> geometry, on one slab (the whole volume, the default)
   or on z-slabs of ``chunk_size`` slices with a halo, one after another or
   as Dask tasks (:class:`~xraypack.parallel.Executor`).
3. **Ownership**: a rod belongs to the slab whose core holds its centroid.
4. **The table** (:mod:`.table`), the top cut (:mod:`.topcut`) and the
   label volume (:mod:`.labelfile`).

:func:`segment_volume` records the time of each stage and what it
estimated or decided.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..parallel import Executor
from ..rodtable import RodTable
from .binarise import CORE_GREY, MIN_MATERIAL_RATIO, class_peaks, gaussian_noise_factor
from .clock import Clock, clock_for_call
from .labelfile import finish_labels, stage_labels, write_labels, zero_labels
from .phase import apply_phase
from .options import check_options, check_slab_options, volume_input
from .slabs import RANK_BITS, SlabParams, Slab, concat_rows, layout, slab_task
from .source import MemmapSlab, PagedVolume, memmap_key, release
from . import greycheck
from .hintcheck import check_container_hints, material_outside, warn_outside
from .markers import CORE_LEVEL, core_length_spread
from .material import growth_width
from .orient import along_halo
from .containerblur import container_level
from .repair import GREY_SMOOTH, MIN_VOXELS_PER_DIAMETER, shape_stats, split_grey_along
from .survey import (LENGTH_RECHECK, default_overlap, first_length, global_thresholds, length_from_cores,
                     measure_container, probe_blur, probe_radius, refine_frame)
from .table import QUALITY_FLAGS, apply_nominal, frame_meta, summarise, to_table
from .roi import ROI_RADIUS, check_roi, roi_radius
from .shapecheck import shape_check
from .shells import shell_voids
from .sharpen import noise_gain, reach, sharpen_plan
from ..analyse.window import Region, Window, parse_roi, scanned_box
from ..frame import grid_meta
from .survey import ends_seen, length_seen
from .topcut import apply_top_cut, rod_tops

if TYPE_CHECKING:
    import os
    from collections.abc import Callable

    from ..progress import Bars
    from ..volume import Volume

__all__ = ["SegmentResult", "segment_volume", "QUALITY_FLAGS", "CORE_GREY"]

log = logging.getLogger(__name__)

#: Voxels above which the stages say when they start (verbose).
BIG_VOLUME = 20_000_000
#: Axis tilt (degrees) above which the grey-value check (an upright cylinder) is skipped.
MAX_GREY_TILT = 0.25
#: Slices of a slab core when slabs are asked for (workers) without a chunk size: at least this.
MIN_CHUNK = 64
#: The rod diameter of the distance ridges (voxels) below which the same is warned of (they read
#: 0.93-0.99 of the true diameter: 5.9 at 6 voxels per diameter, 4.7-4.8 at 4.5-5).
MIN_RIDGE_VOXELS = 5.5
#: Measured contrast-to-noise ratio (before denoising) below which rods come out joined and broken (warned of):
#: alpha4 by projection CT at 8 voxels per diameter gave recall 0.92, precision 0.89 at a measured CNR of 0.90
#: (20 photons per pixel), 0.995 and 0.995 at 1.18 (30 photons; benchmarks/results/synth_projection.csv).
MIN_CNR = 1.0
#: How each noise measurement (``report['binarise']['noise_from']``) is named in the warnings.
NOISE_FROM = {"flat": "noise of single voxels in flat regions", "residual": "noise of the 6-neighbour residual"}
#: Share of the labelled material in objects around voids (:mod:`.shells`) from which the objects
#: are warned of as tiles of shells: 0 in every solid packing measured, 0.20 on the real nerve tubes.
MIN_SHELL_SHARE = 0.05
#: PSF width over the rod diameter above which the rods' sizes and phi are warned of as uncertain. On the
#: alpha8_narrow sample at 8 voxels per diameter (benchmarks/bench_phi_accuracy.py, three noise draws): a blur
#: of 1.5 voxels read 0.18 (phi_inf within 0.002 of the truth), of 2 voxels 0.23-0.25 (phi_inf off by up to
#: 0.007, diameters up to 1.2 % large), of 2.5 voxels 0.34 (diameters 21 % small, phi_inf 0.15 low).
MAX_BLUR_PER_DIAMETER = 0.21
#: The rods' PSF width stands for the scan's when within this factor of the edge fit's (the real nerve-tube crop's
#: matrix, not rods, fitted 4.0 voxels, the end of the range, for the edge fit's 1.2).
RODS_BLUR_RATIO = 1.5


@dataclass
class SegmentResult:
    """What :func:`segment_volume` found.

    Attributes
    ----------
    table : RodTable
        The rods (source ``'scan'``), container frame, mm.
    labels : (nz, ny, nx) int ndarray or None
        Label ``i + 1`` marks the voxels of rod ``i`` of the table *before* the
        top cut (``table.columns['label']`` gives each rod's label). A
        run over slabs gives a read-only memory map of the file `labels`
        (None without one).
    timings : dict
        Seconds per stage.
    report : dict
        What was measured, estimated and decided.
    """

    table: RodTable
    labels: np.ndarray | None
    timings: dict = field(default_factory=dict)
    report: dict = field(default_factory=dict)


class _Passes:
    """Runs passes of the slab chain: on one kept slab in this process, or as slab tasks."""

    def __init__(self, data, executor: Executor, clock: Clock, single: bool):
        self.data, self.executor, self.clock, self.single = data, executor, clock, single
        self.memmap = memmap_key(data) if isinstance(data, np.ndarray) else None
        self.kept = None

    def _source(self, e0, e1):
        return MemmapSlab(*self.memmap, e0, e1) if self.memmap is not None else self.data[e0:e1]

    def run(self, slabs, p: SlabParams, what: tuple, label: str) -> list:
        if self.single:
            if self.kept is None:
                nz = self.data.shape[0]
                self.kept = Slab(self.data, 0, nz, 0, nz, clock=self.clock)
            return [self.kept.run(p, what)]
        calls = [(self._source(e0, e1), c0, c1, e0, p, what, i) for i, (c0, c1, e0, e1) in enumerate(slabs)]
        with self.clock.bar(label, len(slabs)) as bar:
            out = self.executor.map(slab_task, calls, done=lambda i: bar.update())
        release(self.data)
        return out

    def close(self):
        if self.kept is not None:
            self.kept.release()
            self.kept = None


def _roi(roi) -> Region | None:
    """The region of interest of `roi` (text or :class:`~xraypack.analyse.window.Region`), or None."""
    if roi is None or isinstance(roi, Region):
        return roi
    return parse_roi(roi, what="roi")


class _ScanRun:
    """The state of one segmentation run between its stages (see :func:`segment_volume`)."""

    def __init__(self, volume, voxel_size, opts: dict, slab_opts: dict, clock: Clock):
        self.clock = clock
        data, self.vs, self.where = volume_input(volume, voxel_size)
        self.shape, self.method, self.denoise = opts["shape"], opts["threshold"], opts["denoise"]
        self.nominal = bool(opts.get("nominal", False))
        self.roi = _roi(opts.get("roi"))
        if self.nominal and opts["rod_diameter"] is None and opts["rod_length"] is None:
            raise InputError("nominal: needs rod_diameter and/or rod_length (the manufactured sizes)")
        self.hints = check_options(data.shape, self.vs, shape=self.shape, rod_diameter=opts["rod_diameter"],
                                   rod_length=opts["rod_length"], top_cut=opts["top_cut"],
                                   container_radius=opts["container_radius"],
                                   container_center=opts["container_center"])
        check_container_hints(data.shape, self.vs, self.hints)
        cs, ov, workers, scheduler = (slab_opts[k] for k in ("chunk_size", "overlap", "workers", "scheduler"))
        self.labels_path = check_slab_options(cs, ov, workers, slab_opts["labels"])
        self.single = cs is None and workers in (None, 1) and scheduler is None
        self.chunk_size, self.overlap, self.workers = cs, ov, workers
        if self.single:
            data = np.asarray(data) if not isinstance(data, np.ndarray) else data
            if data.dtype.kind == "f" and not np.isfinite(data).all():
                raise InputError(f"{self.where}: contains NaN or infinite values")
        # the one place the grey values are inverted: every stage after sees bright objects
        data, phase, phase_from = apply_phase(data, opts.get("phase", "bright"), in_memory=self.single)
        self.data = data
        self.src = data if self.single else PagedVolume(data)
        self.report = {"shape": list(data.shape), "voxel_size": list(self.vs), "rod_shape": self.shape,
                       "phase": phase, "phase_from": phase_from}
        clock.big = int(np.prod(data.shape)) > BIG_VOLUME
        self.executor = Executor(workers, scheduler, what="workers")
        self.passes = _Passes(data, self.executor, clock, self.single)
        self.staged = None
        self.labels = None

    def close(self):
        self.passes.close()
        self.executor.close()
        if self.staged is not None:
            Path(self.staged[0]).unlink(missing_ok=True)
            self.staged = None

    # ---------------------------------------------------------------- global measurements

    def measure(self):
        """Container and thresholds: ``self.cont``, ``self.height``, ``self.brep``, ``self.p``."""
        clock, src = self.clock, self.src
        clock.begin("container")
        try:
            self.cont, mask, self.height = measure_container(src, self.vs, self.hints, self.where)
        except InputError:
            if not self.single and self.data.dtype.kind == "f":
                from .binarise import sample_voxels

                if not np.isfinite(sample_voxels(src)).all():  # the slabs check every voxel
                    raise InputError(f"{self.where}: contains NaN or infinite values") from None
            raise
        release(self.data)
        cont = self.cont
        clock.lap("container", f"wall {'found' if cont.wall_found else 'not seen'}, "
                  f"floor {'found' if cont.floor_found else 'not seen'}")
        clock.begin("binarise")
        base = SlabParams(nz=self.data.shape[0], spacing=self.vs, mask=mask, method=self.method, sigma=0.0,
                          threshold=0.0, core_threshold=0.0, contrast=0.0, air=0.0, shape=self.shape,
                          check_finite=not self.single)
        self.base = base
        self.brep = brep = global_thresholds(src, mask, self.method, self.denoise, self.where,
                                             lambda sigma: self._sample(base, sigma, along=self.denoise == "along"))
        release(self.data)
        self.p = replace(base, sigma=brep.denoise_sigma, along=brep.along, threshold=brep.threshold,
                         core_threshold=brep.core_threshold, contrast=brep.contrast, air=brep.peaks[0],
                         rod_level=brep.peaks[1])
        self.report["binarise"] = brep.as_dict()
        along = split_grey_along(brep.cnr, brep.denoise_sigma) and not brep.along
        self.p = replace(self.p, grey_along=along)
        self.report["split_grey"] = ("denoised values averaged along the rods' local axes" if along else
                                     f"raw values through a Gaussian of {GREY_SMOOTH:g} voxels")
        self.blur = probe_blur(src, self.p)
        clock.lap("binarise", f"blur (PSF sigma) {self.blur['sigma']:.2f} voxels")
        clock.begin("container")
        self.cont, mask, self.height = refine_frame(src, self.vs, self.cont, self.hints, threshold=brep.threshold,
                                                    sigma_vox=self.blur["sigma"])
        release(self.data)
        clock.lap("container", f"surfaces fitted: radius {self.cont.radius:.4g} mm, floor {self.cont.floor:.4g} mm, "
                  f"axis tilt {self.cont.tilt:.2f} deg")
        self.p = replace(self.p, mask=mask, growth=growth_width(self.blur["sigma"]), deficit=self.blur["deficit"],
                         blur=self.blur["sigma"])
        self.report["blur"] = {**self.blur, "growth_voxels": self.p.growth}
        self._container_image()
        self._sharpen()
        if self.roi is not None:
            check_roi(self.roi, self.grid(), self.cont)

    def _container_image(self):
        """The container's grey level and PSF width, so that its blurred image is taken out before binarising."""
        cont, p = self.cont, self.p
        wall = cont.wall_found and cont.source.get("radius") != "option"
        floor = cont.floor_found
        if p.mask.kind is None or not (wall or floor) or not math.isfinite(self.blur["sigma"]):
            self.report["container_image"] = {"taken_out": False}
            return
        sigma = math.hypot(self.blur["sigma"], p.sigma) * min(self.vs)   # the PSF and the denoising's Gaussian
        # the contrasts the surface fits give the faces' steps; the median deep inside the material without them
        c_wall = float(cont.fits.get("wall_contrast", math.nan)) if wall else math.nan
        c_floor = float(cont.fits.get("floor_contrast", math.nan)) if floor else math.nan
        weight, level_from = 1.0, "surface fits"
        if math.isfinite(c_floor) and c_floor > 0:
            level = p.air + c_floor
            if math.isfinite(c_wall) and c_wall > 0:
                weight = c_wall / c_floor
        elif math.isfinite(c_wall) and c_wall > 0:
            level = p.air + c_wall
        else:
            level = container_level(self.src, p.mask, sigma=sigma, wall=wall, floor=floor, threshold=p.threshold)
            level_from = "deep inside the material"
            release(self.data)
        self.p = replace(p, container_level=level, container_sigma=sigma, container_wall=wall, container_floor=floor,
                         container_wall_weight=weight)
        self.report["container_image"] = {"taken_out": math.isfinite(level), "level": level, "level_from": level_from,
                                          "wall_weight": weight, "sigma_vox": sigma / min(self.vs), "wall": wall,
                                          "floor": floor}

    def _sharpen(self):
        """Cores from sharpened grey values when the blur fills the wedges between touching rods (:mod:`.sharpen`)."""
        p, blur = self.p, self.blur
        # fibres smoothed along their axes keep their markers on the axis ridges (.orient)
        plan = None if p.along else sharpen_plan(blur["sigma"], blur.get("radius", math.nan), smoothing=p.sigma)
        if plan is None:
            self.report["sharpen"] = {"sharpened": False}
            return
        sharp = replace(p, sharpen=plan)
        values = self._sample(sharp, p.sigma, sharpened=True)
        left = self.brep.noise_sigma * noise_gain(*plan, smoothed=p.sigma) / gaussian_noise_factor(p.sigma)
        air, rod = class_peaks(values, noise=left)
        self.p = replace(sharp, sharp_core_threshold=float(air + CORE_GREY * (rod - air)))
        self.report["sharpen"] = {"sharpened": True, "sigma_vox": plan[0], "target_vox": plan[1],
                                  "core_threshold": self.p.sharp_core_threshold, "levels": [air, rod]}
        self.clock.lap("binarise", f"cores from grey values sharpened from a PSF width of {plan[0]:.2f} to "
                       f"{plan[1]:.2f} voxels (the blur fills the wedges between touching rods)")

    def grid(self):
        """The voxel grid in the container frame (:func:`~xraypack.frame.voxel_grid`)."""
        from ..frame import voxel_grid

        return voxel_grid({"container": self.cont.as_dict(), "shape": list(self.data.shape),
                           "voxel_size": list(self.vs)})

    def _sample(self, base: SlabParams, sigma, *, along=False, sharpened=False):
        """The smoothed (or `sharpened`) volume's regular subsample, slab by slab (halo: the filters' reach)."""
        halo = int(4.0 * sigma + 0.5) + 1 + (along_halo() if along else 0) + (reach(base.sharpen[0]) if sharpened else 0)
        nz = self.data.shape[0]
        slabs = layout(nz, None if self.single else max(self.chunk_size or MIN_CHUNK, 2 * halo), halo)
        parts = self.passes.run(slabs, replace(base, sigma=sigma, along=along),
                                ("sharp_sample" if sharpened else "sample",), "sample")
        return np.concatenate([q["sample"] for q in parts])

    # ---------------------------------------------------------------- slabs

    def plan(self):
        """The slabs: ``self.slabs``; the radius from the central probe for a run over many."""
        self.a = self.a_from = None
        self.slabs = layout(self.data.shape[0], None, 0)
        self.cs = self.ov = None
        if self.single:
            return
        vs, d_hint, l_hint = self.vs, self.hints.rod_diameter, self.hints.rod_length
        if d_hint is None:
            self.a, self.a_from = probe_radius(self.src, self.p), "estimated from the distance map"
            release(self.data)
        if self.overlap is None:
            L0 = l_hint if l_hint is not None else first_length(
                self.src, self.p, self.a if self.a is not None else 0.5 * d_hint * 0.8, vs)
            release(self.data)
            D0 = d_hint if d_hint is not None else 2.5 * self.a
            self.ov = default_overlap(L0, D0, vs[0])
        else:
            self.ov = int(self.overlap)
        self.cs = int(self.chunk_size) if self.chunk_size is not None else max(4 * self.ov, MIN_CHUNK)
        self.slabs = layout(self.data.shape[0], self.cs, self.ov)
        if len(self.slabs) >= 2**(31 - RANK_BITS):
            raise InputError(f"chunk_size: {self.cs} slices give {len(self.slabs)} slabs; at most "
                             f"{2**(31 - RANK_BITS) - 1} (use a larger chunk size)")
        self.clock.lap("markers", f"slabs of {self.cs} slices + {self.ov} above and below: {len(self.slabs)} slabs")

    def count(self):
        """Core fraction and the material's footprint; the rod cores with them when possible."""
        with_cores = not self.single and self.hints.rod_length is None and self.a is not None
        what = ("stats", "cores") if with_cores else ("stats",)
        p = replace(self.p, radius=self.a if self.a is not None else 1.0)
        res = self.passes.run(self.slabs, p, what, "stats")
        n_bin = sum(r["n_binary"] for r in res)
        if n_bin == 0:
            raise InputError(f"{self.where}: no voxel is above the threshold {self.brep.threshold:g} "
                             "inside the container")
        n_core = sum(r["n_core"] for r in res)
        if self.hints.container_radius is not None and self.p.mask.kind == "full" and not self.cont.wall_found:
            # no wall seen: the rods are the only material above the floor
            share = material_outside(self.data, self.p.mask, replace(self.p.mask, kind="floor"), self.brep.threshold)
            self.report["material_outside_given_container"] = share
            warn_outside(self.hints.container_radius, share)
        self.n_binary = int(n_bin)
        fallback = n_core == 0   # no voxel reaches the core level: the cores are the binary's
        self.core_fraction = 1.0 if fallback else n_core / max(float(n_bin), 1.0)
        self.projection = np.logical_or.reduce([r["projection"] for r in res])
        self.p = replace(self.p, core_is_binary=fallback)
        self.core_sums = self._gather(res, "core_sums") if with_cores and not fallback else None
        self.clock.lap("binarise", self.brep.decision)

    def rod_size(self):
        """The core ridge radius ``self.a`` and the rod length ``self.L`` (hints, or from the cores)."""
        clock, vs = self.clock, self.vs
        d_hint, l_hint = self.hints.rod_diameter, self.hints.rod_length
        # The core level is relative to the ridge height of the core distance map
        # (the rod radius less the blur's erosion at 3/4 contrast), always measured.
        # With a diameter hint, the core radius follows from the volume ratio of the
        # core and full binaries, (a_core / a)^2.
        if d_hint is not None:
            self.a, self.a_from = 0.5 * d_hint * math.sqrt(self.core_fraction), "option"
        elif self.a is None:
            self.a = self.passes.run(self.slabs, self.p, ("radius",), "distance")[0]["radius"]
            self.a_from = "estimated from the distance map"
        a = self.a
        self.p = replace(self.p, radius=a)
        clock.lap("distance", f"core fraction {self.core_fraction:.3f}")
        self.L, self.L_from = l_hint, "option"
        self.L_seen = 0.0   # the longest rod core seen (mm): a lower bound of the rod length
        self.spread = 0.0   # relative spread of the whole cores' lengths (the repair's tolerance)
        if l_hint is None:
            self._length_from_cores(a)
        self.core_sums = None
        self.a_full = 0.5 * d_hint if d_hint else a / math.sqrt(max(self.core_fraction, 1e-6))
        self._check_overlap(vs)

    def smooth_along_fibres(self) -> bool:
        """With ``denoise='auto'``, rods longer than the view in a noisy scan: smooth along them instead.

        A Gaussian that denoises fibres a few voxels across, packed side by
        side, also joins and breaks them (a fibre composite at CNR 5 gave
        pieces of median aspect 2); the line average along each voxel's local
        axis (:func:`.orient.smooth_along`) keeps them apart. The thresholds,
        the counts and the rod size are measured again on it. Returns True when
        it switched.
        """
        if self.denoise != "auto" or self.brep.denoise_sigma <= 0 or math.isfinite(self.L):
            return False
        cnr = self.brep.cnr
        self.passes.close()   # the kept slab's images were made with the Gaussian
        self.brep = brep = global_thresholds(self.src, self.base.mask, self.method, "along", self.where,
                                             lambda sigma: self._sample(self.base, sigma, along=True))
        release(self.data)
        brep.decision = (f"denoised along the objects' axes: measured CNR {cnr:.1f} and no rod end seen "
                         "(fibres; a Gaussian would join and break them)")
        self.p = replace(self.p, sigma=brep.denoise_sigma, along=True, threshold=brep.threshold, core_threshold=brep.core_threshold,
                         contrast=brep.contrast, air=brep.peaks[0], rod_level=brep.peaks[1], core_is_binary=False)
        self.report["binarise"] = brep.as_dict()
        if not self.single and self.ov < along_halo() + 4:
            self.ov = along_halo() + 4
            self.slabs = layout(self.data.shape[0], max(self.cs, 2 * self.ov), self.ov)
        self.a = None if self.hints.rod_diameter is None else self.a
        self.clock.lap("binarise", brep.decision)
        return True

    def _gather(self, res, key):
        """``(sums, z0)``: the moment sums `key` of every slab's result, and the z (mm) of each row's slab."""
        sums = np.concatenate([r[key] for r in res])
        z0 = np.concatenate([np.full(len(r[key]), s[2] * self.vs[0]) for r, s in zip(res, self.slabs)])
        return sums, z0

    def _length_from_cores(self, a):
        """``self.L`` from the rod cores whose two ends are seen (:func:`.survey.length_seen`); inf when none are."""
        vs, vmax, clock = self.vs, max(self.vs), self.clock
        extent = tuple(n * d for n, d in zip(self.data.shape, vs))
        if self.core_sums is None:
            self.core_sums = self._gather(self.passes.run(self.slabs, self.p, ("cores",), "cores"), "core_sums")
        sums, z0 = self.core_sums
        _, joined = length_from_cores(sums, a, vmax)
        seen = ends_seen(sums, a, vs, extent, z0)
        self.L_seen = float(shape_stats(sums)[1].max(initial=0.0) + 2 * CORE_LEVEL * a) if len(sums) else 0.0
        self.L, why = length_seen(sums, seen, a, vmax)
        self.L_from = why or "estimated from the rod cores"
        _, clen, cwid, _ = shape_stats(sums[seen])
        self.spread = core_length_spread(clen, cwid, a, CORE_LEVEL, voxel=0.5 * vmax)
        self.report["core_length_spread"] = self.spread
        clock.lap("markers", f"{len(sums)} cores ({int(seen.sum())} whole), core radius {a:.4g} mm, "
                  f"L = {self.L:.4g} mm ({self.L_from}), core lengths spread {100 * self.spread:.1f} %")
        if joined and math.isfinite(self.L):
            # The first guess (from cores, some of them joined) can be far off:
            # split joined cores on the radius alone, and take the length from the pieces.
            res = self.passes.run(self.slabs, replace(self.p, length=self.L), ("pieces",), "pieces")
            sums, z0 = self._gather(res, "piece_sums")
            self.L, why = length_seen(sums, ends_seen(sums, a, vs, extent, z0), a, vmax, pieces=True)
            self.L_from = why or self.L_from
            clock.lap("markers", f"L = {self.L:.4g} mm from split cores" + (f" ({why})" if why else ""))

    def _check_overlap(self, vs):
        """A halo of at least half a rod length plus a diameter (else rods would be cut)."""
        if self.single:
            return
        L = self.L if math.isfinite(self.L) else self.L_seen   # rods longer than the view: the longest seen
        need = int(math.ceil((0.5 * L + 2 * self.a_full) / vs[0]))
        if self.ov < need:
            if self.overlap is not None:
                raise InputError(f"overlap: {self.ov} slices is less than half a rod length plus a diameter "
                                 f"({need} slices); rods would be cut")
            self.ov = default_overlap(L, 2 * self.a_full, vs[0])
            self.cs = max(self.cs, 4 * self.ov) if self.chunk_size is None else self.cs
            self.slabs = layout(self.data.shape[0], self.cs, self.ov)

    def rods(self):
        """The rods of every slab (twice when the length used is off by more than LENGTH_RECHECK)."""
        shape = self.data.shape
        if self.labels_path is not None and not self.single:
            self.staged = stage_labels(self.labels_path, shape)
        for attempt in range(2):
            again = attempt == 0 and self.hints.rod_length is None and math.isfinite(self.L)
            p = replace(self.p, length=self.L, length_spread=self.spread, a_full=self.a_full, keep_cores=again,
                        labels_path=None if self.staged is None else str(self.staged[0]),
                        labels_offset=0 if self.staged is None else self.staged[1])
            res = self.passes.run(self.slabs, p, ("rods",), "rods")
            geo = concat_rows([r["rows"] for r in res])
            if not self.single:
                self.clock.lap("flood", f"{len(geo.length)} rods owned by {len(self.slabs)} slabs")
            if not again:
                break
            # The length estimate is checked against the rods found; if it was
            # off, the repair runs again with their median length.
            whole = ~geo.edge & np.isfinite(geo.length) & (geo.n_voxels > 0)
            L_found = float(np.median(geo.length[whole])) if whole.any() else self.L
            if abs(L_found - self.L) <= LENGTH_RECHECK * self.L:
                break
            self.L, self.L_from = L_found, "estimated from the rods found (second pass)"
            self.clock.lap("markers", f"length re-estimated: L = {self.L:.4g} mm; repairing again")
            if self.staged is not None:
                zero_labels(self.staged, shape)
        self.passes.close()
        return geo, res

    # ---------------------------------------------------------------- the result

    def label_volume(self, res):
        """The label volume: in memory for one slab (and written when asked), else the finished file."""
        if self.single:
            labels = res[0]["labels"]
            if self.labels_path is not None:
                write_labels(self.labels_path, labels, self.vs)
            self.labels = labels
            return labels
        if self.staged is None:
            return None
        counts = [len(r["rows"]["length"]) for r in res]
        labels = finish_labels(self.staged, self.labels_path, self.data.shape, counts, self.vs)
        self.staged = None
        self.labels = labels
        return labels

    def _forward(self, res):
        """The PSF width that images the found rods into the scan and their registration (:mod:`.forward`), over the slabs."""
        fits = [r["psf"] for r in res if math.isfinite(r["psf"]["sigma"])]
        n_fit = sum(f["n"] for f in fits)
        moved = sum(f["moved"] for f in fits)
        self.report["forward"] = {
            "sigma_vox": sum(f["sigma"] * f["n"] for f in fits) / n_fit if n_fit else math.nan,
            "diameter_scale": sum(f["scale"] * f["n"] for f in fits) / n_fit if n_fit else math.nan,
            "voxels": n_fit, "rods_fitted": sum(f["rods"] for f in fits), "rods_registered": moved,
            "shift_median_vox": (sum(f["shift_median_vox"] * f["moved"] for f in fits) / moved if moved
                                 else math.nan)}
        faces = [(f["container"], f["container"]["voxels"]) for f in fits if "container" in f]
        if faces and "container_image" in self.report:
            # the faces' contrasts and shifts fitted at the rods' width (containerblur.fit_container_image)
            w = sum(k for _, k in faces) or 1
            self.report["container_image"].update(
                {f"fitted_{key}": sum(q[key] * k for q, k in faces) / w
                 for key in ("floor_contrast", "wall_contrast", "floor_shift_vox", "wall_shift_vox")},
                fitted_voxels=sum(k for _, k in faces),
                fitted_faces=sorted({name for q, _ in faces for name in ("floor", "wall") if q[f"{name}_fitted"]}))
        pools = [(f["pooled"], f["rods"]) for f in fits if math.isfinite(f.get("pooled", {}).get("tau", math.nan))]
        if pools:
            # the model's diameters pooled (forward.pooled_diameters): their own errors and true spread, mm
            w = sum(k for _, k in pools) or 1
            self.report["forward"].update(
                {f"diameter_{key}_mm": sum(q[key] * k for q, k in pools) / w for key in ("error", "tau")},
                diameter_sizes=max(q["sizes"] for q, _ in pools))

    def counts(self, res):
        """Repair and geometry counts of every slab into the report."""
        rrep = {}
        for r in res:
            for k, v in r["repair"].items():
                rrep[k] = rrep.get(k, 0) + v
        self.report["repair"] = rrep
        self.report["labels_split"] = int(sum(r["labels_split"] for r in res))
        self.report["fragments_absorbed"] = int(sum(r["absorbed"] for r in res))
        self.report["junction_voxels_returned"] = int(sum(r["junction_voxels"] for r in res))
        self._forward(res)
        if not self.single:
            self.report["chunks"] = {"chunk_size": self.cs, "overlap": self.ov, "slabs": len(self.slabs),
                                     "workers": self.workers or 1, "cut_rods": int(sum(r["cut"] for r in res))}
            self.clock.lap("geometry")

    def grey_check(self, table):
        """The grey-value phi of the container beside the table's (:func:`.greycheck.grey_check`)."""
        box = scanned_box(table)
        skip = ("chunked run (the check calibrates the whole volume at once)" if not self.single else
                "no container wall seen" if not self.cont.wall_found else
                f"the container is tilted by {self.cont.tilt:.2g} degrees" if self.cont.tilt > MAX_GREY_TILT else
                "the container reaches beyond the scanned volume" if box is not None and not Window((box,)).holds(
                    table.container_radius, table.container_height) else None)
        if skip:
            self.report["grey_check"] = {"skipped": skip}
            return table
        out = greycheck.grey_check(self.data, self.vs, self.cont, self.height, table)
        self.report["grey_check"] = out
        if "phi_grey" in out:
            table = table.with_meta(phi_grey=out["phi_grey"], phi_grey_err=out["phi_grey_err"],
                                    phi_grey_agrees=out["agree"])
        return table

    def _plausibility(self, table, report):
        """The shares of the material labelled and dropped, the flagged rods; a warning for each implausible result."""
        labelled = float(np.sum(table.columns["n_voxels"])) if table.n else 0.0
        # of the material above the threshold not in the rods left out as outside the container
        share = labelled / max(self.n_binary - report.get("dropped_outside_voxels", 0), 1)
        flagged = int(np.count_nonzero(table.columns["quality"])) if table.n else 0
        big = int(np.argmax(table.columns["n_voxels"])) if table.n else -1
        biggest = float(table.columns["n_voxels"][big]) / max(labelled, 1.0) if table.n else 0.0
        report.update({"material_labelled": share, "material_dropped": 1.0 - share, "rods_flagged": flagged,
                       "largest_rod_share": biggest})
        warn = []
        if table.n and biggest > 0.5 and table.columns["quality"][big]:
            warn.append(f"one object holds {biggest:.0%} of the labelled material ({table.n} rods): the rods were "
                        "not separated (too few voxels per diameter, or the wrong --phase?)")
        if share < 0.5:
            warn.append(f"only {share:.0%} of the material above the threshold is in a rod; the rest was dropped "
                        "as debris or pieces")
        if not math.isfinite(self.L):
            warn.append(f"{self.L_from}; no rod was cut to a length")
        ratio = float(self.brep.material_ratio)
        if ratio < MIN_MATERIAL_RATIO:
            air, rod = self.brep.peaks
            warn.insert(0, f"the grey levels do not hold the material: the mean grey value reads {ratio:.2f} of the "
                        f"material above the threshold (air level {air:.4g}, material {rod:.4g}; 1 to within 0.1 "
                        "when the air level is pure air's): no voxel of the interior is pure air (pores narrower "
                        "than the blur: small spheres, a wide PSF), so the threshold lies high and the rods' sizes "
                        "and phi come out small; scan with smaller voxels or a sharper PSF")
        model = shape_check(table, self.shape)
        report["shape_check"] = model
        if model["reason"]:
            warn.append(model["reason"])
        noise = self._noise_limit(table)
        report["noise_limit"] = noise
        if not noise["enough"]:
            warn.insert(0, noise["reason"])
        res = self._resolution(table, biggest)
        report["resolution"] = res
        if not res["enough"]:
            warn.insert(0, res["reason"])
        wide = self._blur_limit(res)
        report["blur_limit"] = wide
        if not wide["enough"]:
            warn.insert(0, wide["reason"])
        shells = self._shells(res)
        if shells is not None and shells["material_share"] >= MIN_SHELL_SHARE:
            other = "dark" if report["phase"] == "bright" else "bright"
            n, m = shells["objects"], shells["hollow_bodies"]
            warn.append(f"{n} {'object tiles' if n == 1 else 'objects tile'} the shells of {m} hollow "
                        f"{'body' if m == 1 else 'bodies'} "
                        f"({shells['material_share']:.0%} of the labelled material encloses voids at least "
                        f"{shells['min_radius']:g} rod radii wide): hollow tubes or a wall, not solid rods? "
                        f"try --phase {other}" + ("" if res["enough"] else
                                                  "; below the resolution limit the rings of touching solid rods "
                                                  "close over such voids too"))
        report["warnings"] = warn
        for w in warn:
            log.warning("segment: %s", w)

    def _shells(self, res) -> dict | None:
        """``report['shells']``: the voids the labelled objects enclose (:func:`.shells.shell_voids`); None without labels.

        The unit is the rod radius, or the distance ridges' when smaller (a
        hollow tube taken whole reads as wide as its material, not its wall);
        the runs a void must make grow with the PSF width.
        """
        r = min(0.5 * res["voxels_per_diameter"] * max(self.vs), self.a_full)
        if self.labels is None or not (math.isfinite(r) and r > 0):
            self.report["shells"] = {"skipped": "no label volume" if self.labels is None else "no rod diameter"}
            return None
        # the edge fit's PSF width (the rods' is fitted to rods, which the tiles of a shell are not)
        sigma = float(self.blur.get("sigma", math.nan))
        blur = sigma * min(self.vs) if math.isfinite(sigma) and sigma > 0 else 0.0
        out = shell_voids(self.labels, voxel_size=self.vs, rod_radius=float(r), blur=float(blur))
        self.report["shells"] = out
        return out

    def _noise_limit(self, table) -> dict:
        """The measured CNR (before denoising) against ``MIN_CNR``, and the rods the rod model flags.

        Returns ``cnr``, ``noise_from``, ``limit``, ``enough``, ``rods_off_model`` (rods not cut by the
        volume's faces flagged ``short``, ``long`` or ``fill``) and ``reason`` (empty when enough).
        """
        cnr, where = float(self.brep.cnr), self.brep.noise_from
        q = table.columns["quality"] if table.n else np.zeros(0, dtype=np.int64)
        off = (q & (QUALITY_FLAGS["short"] | QUALITY_FLAGS["long"] | QUALITY_FLAGS["fill"])) > 0
        off &= (q & QUALITY_FLAGS["edge"]) == 0
        out = {"cnr": cnr, "noise_from": where, "limit": MIN_CNR, "enough": True,
               "rods_off_model": int(off.sum()), "reason": ""}
        if math.isfinite(cnr) and cnr < MIN_CNR:
            out["enough"] = False
            out["reason"] = (f"the measured contrast-to-noise ratio {cnr:.2f} (before denoising; {NOISE_FROM.get(where, where)}) is "
                             f"below {MIN_CNR:g}: at this noise rod cores join and break, so rods may be merged, "
                             f"cut in pieces or missed ({int(off.sum())} of {table.n} rods are off the rod model's "
                             "length or fill); scan with more dose (photons per pixel) or longer exposure")
        return out

    def _resolution(self, table, biggest) -> dict:
        """Voxels per rod diameter against ``MIN_VOXELS_PER_DIAMETER`` (and the distance ridges' against ``MIN_RIDGE_VOXELS``).

        The diameter is the hint's, else the median of the rods found (not
        judged when one object holds most of the material: its diameter is not
        a rod's, and that has a warning of its own). Rods joined in pairs read
        wide, so the rod radius of the distance ridges (``a_full``, which
        joined rods do not widen) is judged too.
        """
        vmax = max(self.vs)
        if self.hints.rod_diameter is not None:
            d, d_from = self.hints.rod_diameter, "rod_diameter option"
        else:
            whole = table.columns["edge"] == 0 if table.n and "edge" in table.columns else np.ones(table.n, bool)
            sel = table.diameters[whole] if whole.any() else table.diameters
            d, d_from = (float(np.median(sel)) if table.n else float("nan")), "median of the rods found"
        vpd, ridge = d / vmax, 2 * self.a_full / vmax
        out = {"voxels_per_diameter": vpd, "from": d_from, "limit": MIN_VOXELS_PER_DIAMETER,
               "ridge_voxels_per_diameter": ridge, "ridge_limit": MIN_RIDGE_VOXELS, "enough": True, "reason": ""}
        judged = d_from == "rod_diameter option" or biggest <= 0.5
        thin = ("" if not (judged and math.isfinite(vpd) and vpd < MIN_VOXELS_PER_DIAMETER) else
                f"the rods are {vpd:.1f} voxels across (diameter {d:.4g} mm, {d_from}; voxel {vmax:.4g} mm), below "
                f"the {MIN_VOXELS_PER_DIAMETER:g} voxels per diameter the segmentation needs")
        if not thin and d_from != "rod_diameter option" and ridge < MIN_RIDGE_VOXELS:
            thin = (f"the distance ridges give rods {ridge:.1f} voxels across (voxel {vmax:.4g} mm), below the "
                    f"{MIN_RIDGE_VOXELS:g} voxels that 6 voxels per diameter give")
        if thin:
            out["enough"] = False
            out["reason"] = (f"{thin}: the distance ridges (rod cores {self.a / vmax:.1f} voxels in radius) are too "
                             "thin to keep touching rods apart, so rods may be joined, broken or missed; scan with "
                             "smaller voxels")
        return out

    def _blur_limit(self, res) -> dict:
        """The PSF width over the rod diameter (`res`: :meth:`_resolution`'s) against ``MAX_BLUR_PER_DIAMETER``.

        The width is the wider of the rods' (:mod:`.forward`) and the edge
        fit's when they agree within ``RODS_BLUR_RATIO`` (both read a wide blur
        low: 1.96 and 1.56 voxels for 2, 1.78 and 2.0 for 2.5), else the edge
        fit's (objects that are not rods, such as a porous matrix, fit the
        rods' model at the end of its range).
        """
        edge = float(self.blur.get("sigma", math.nan))
        rods = float(self.report.get("forward", {}).get("sigma_vox", math.nan))
        sigma = max(rods, edge) if math.isfinite(rods) and math.isfinite(edge) and edge > 0 and \
            1.0 / RODS_BLUR_RATIO <= rods / edge <= RODS_BLUR_RATIO else edge
        vpd = res["voxels_per_diameter"]
        ratio = sigma / vpd if math.isfinite(sigma) and vpd > 0 else math.nan
        out = {"sigma_vox": sigma, "voxels_per_diameter": vpd, "blur_per_diameter": ratio,
               "limit": MAX_BLUR_PER_DIAMETER, "enough": True, "reason": ""}
        if math.isfinite(ratio) and ratio > MAX_BLUR_PER_DIAMETER:
            out["enough"] = False
            out["reason"] = (f"the PSF is {sigma:.2f} voxels wide, {ratio:.2f} of the rod diameter ({vpd:.1f} voxels, "
                             f"{res['from']}), above {MAX_BLUR_PER_DIAMETER:g}: the rods' blurred images overlap so "
                             "far that their diameters and phi are uncertain (synthetic scans at 0.25: phi_inf off "
                             "by up to 0.007, diameters by 1.2 %; at 0.34: diameters 21 % small, phi_inf 0.15 low); "
                             "scan sharper or with smaller voxels")
        return out

    def table(self, geo):
        """The rod table with its metadata, after the top cut."""
        cont, vs, report, hints = self.cont, self.vs, self.report, self.hints
        L_model = self.L if math.isfinite(self.L) else None
        table = to_table(geo, cont, vs, self.shape, self.height, report, rod_length=L_model,
                         keep_outside=self.roi is not None)
        height_from = "top of the volume"
        if hints.top_cut is None and table.n:
            top = float(rod_tops(table).max())
            if top < self.height - vs[0]:
                # air above the packing: the height phi refers to is the top of the rod material
                self.height, height_from = top, "top of the rod material"
                table = to_table(geo, cont, vs, self.shape, self.height, report, rod_length=L_model,
                                 keep_outside=self.roi is not None)
        grid = self.grid()
        if self.roi is not None and cont.status == "not seen":
            # no wall: the container is the upright cylinder about the frame's axis that holds the region
            cont.radius = roi_radius(self.roi, grid)
            table = replace(table, container_radius=cont.radius)
            cont.source["radius"] = ROI_RADIUS
        elif hints.top_cut is not None:
            height_from = "top cut"
        report["container_height_from"] = height_from
        report.update({"container": cont.as_dict(), "core_ridge_radius": self.a, "rod_radius_from": self.a_from,
                       "rod_length_used": self.L if math.isfinite(self.L) else None, "rod_length_from": self.L_from, "rods": table.n})
        summarise(table, report)
        self._plausibility(table, report)
        if hints.top_cut is not None:
            table = apply_top_cut(table, hints.top_cut)
            report["top_cut_removed"] = table.meta["top_cut_removed"]
        meta = {
            "voxel_size": vs[0] if len(set(vs)) == 1 else list(vs),
            "rod_diameter_hint": hints.rod_diameter if hints.rod_diameter is not None else "none",
            "rod_length_hint": hints.rod_length if hints.rod_length is not None else "none",
            "rod_diameter_estimate": report.get("rod_diameter_found", float("nan")),
            "rod_length_estimate": report.get("rod_length_found", float("nan")),
            "threshold": self.brep.threshold, "threshold_method": self.method, "denoise": self.brep.decision,
            **frame_meta(cont),
            "container_height_from": height_from,
            "blur_sigma_vox": self.blur["sigma"],
            "blur_sigma_rods_vox": report.get("forward", {}).get("sigma_vox", float("nan")),
            "diameter_from": "material volume (calibrated grey values)",
            "phase": report["phase"], "phase_from": report["phase_from"],
            "material_labelled": report["material_labelled"], "material_dropped": report["material_dropped"],
            "rods_flagged": report["rods_flagged"],
            "length_spread": report.get("size_tolerances", {}).get("length_spread", float("nan")),
            "diameter_spread": report.get("size_tolerances", {}).get("diameter_spread", float("nan")),
            "voxels_per_diameter": report["resolution"]["voxels_per_diameter"],
            "material_on_shells": report["shells"].get("material_share", float("nan")),
            **grid_meta(grid),
        }
        if self.roi is not None:
            meta["roi"] = self.roi.text()
        if not self.single:
            meta.update({"chunk_size": self.cs, "chunk_overlap": self.ov})
        table.meta.update(meta)
        if self.nominal:
            table = apply_nominal(table, diameter=hints.rod_diameter, length=hints.rod_length)
        else:
            table.meta["sizes"] = "measured"
        return table


def segment_volume(volume: Volume | np.ndarray | str | os.PathLike, *, rod_diameter: float | None = None,
                   rod_length: float | None = None, top_cut: float | None = None,
                   container_radius: float | None = None, container_center: tuple[float, float] | None = None,
                   voxel_size: float | tuple[float, float, float] | None = None,
                   shape: str = "cylinder", threshold: str = "midpoint", denoise: str | bool | float = "auto",
                   chunk_size: int | None = None, overlap: int | None = None, workers: int | None = None,
                   scheduler: str | None = None, labels: str | os.PathLike | None = None,
                   nominal: bool = False, grey_check: bool = False, phase: str = "bright",
                   roi: str | Region | None = None,
                   progress: bool | Callable[[str, float], None] | Bars | None = None,
                   **deprecated) -> SegmentResult:
    """Reconstruct every rod of a CT volume, in memory or slab by slab.

    Parameters
    ----------
    volume : path-like, Volume, (nz, ny, nx) ndarray or memory map, or Dask array
        Grey values, rods brighter than air (see `phase`); slice 0 at the bottom. A path is
        read with :func:`~xraypack.volume.read_volume` (any of its formats;
        `voxel_size`, when given, wins over the file's). A read-only memory
        map is read one slab at a time when `chunk_size` is given.
    rod_diameter, rod_length : float, optional
        Hints in mm; estimated from the data when not given.
    grey_check : bool, optional
        Also measure phi of the container from the grey values alone
        (:mod:`.greycheck`) and compare it with the rod table's:
        ``report['grey_check']``, the metadata ``phi_grey``/``phi_grey_err``,
        and a warning (logger ``xraypack``) when they disagree. In-memory runs
        only (it calibrates the whole volume at once).
    roi : str or Region, optional
        The region phi refers to, in mm in the container frame (origin on the
        axis at the inner floor; with no wall in view, on the vertical through
        the middle of the volume, at the floor, or at the bottom of the volume
        without one): ``'box:X0,X1,Y0,Y1,Z0,Z1'`` or
        ``'cylinder:CX,CY,R,Z0,Z1'`` (an upright cylinder). It must lie in the
        scanned volume and meet the container; it is written to the table
        (metadata ``roi``), and the analyser measures phi over its part of
        the container. With no wall seen, ``container_radius`` is that of
        the upright cylinder about the axis that holds it.
    nominal : bool, optional
        The hints are the rods' manufactured sizes: the table's diameters (and
        the lengths of the rods not cut by the volume's faces) are them, the
        measured ones kept in ``diameter_measured`` and ``length_measured``
        (metadata ``sizes``). Without it, the diameter is the one that holds
        each rod's material volume (:mod:`.material`).
    top_cut : float, optional
        Height (mm above the inner floor): every rod reaching above it is
        removed and ``container_height`` becomes the cut.
    container_radius : float, optional
        Inner radius in mm; else found from the wall, or from the extent of the
        rod material when no wall is visible.
    container_center : (x, y), optional
        Axis position in mm from the volume's corner; else found from the wall,
        or the middle of the volume.
    voxel_size : float or (dz, dy, dx), optional
        In mm; needed when `volume` is a bare array, else it wins over the
        volume's own.
    phase : {'bright', 'dark', 'auto'}
        The objects' phase: brighter than the matrix (default), darker (the
        grey values are inverted before any stage), or chosen from the
        thickness of the two phases (:func:`.phase.choose_phase`).
        ``report['phase']`` and ``report['phase_from']`` (and the metadata)
        say which and why.
    shape : {'cylinder', 'spherocylinder'}
        Rod model (flat ends as in the experiment, or the simulator's caps).
    threshold : {'midpoint', 'otsu', 'hysteresis'}
        See :func:`.binarise.binarise`.
    denoise : 'auto', 'along', bool or float
        See :func:`.binarise.binarise`. With ``'auto'``, a noisy scan in which
        no rod end is seen (fibres) is smoothed along the objects' axes
        (``'along'``) instead of by a Gaussian.
    chunk_size : int, optional
        Segment z-slabs with cores of this many slices (each with a halo of
        `overlap` slices above and below), holding one slab in memory at a
        time. Default: the whole volume as one slab (with `workers` or
        `scheduler`: ``max(4 * overlap, 64)``).
    overlap : int, optional
        The halo (slices); at least half a rod length plus a diameter. Default
        one rod length plus a diameter plus 4 voxels, from the hints or a
        first estimate.
    workers : int, optional
        Process the slabs as Dask tasks on a local cluster of this many
        processes (needs ``xraypack[dask]``); default: one after another.
    scheduler : str, optional
        Address of an existing Dask scheduler instead (the volume's file and
        `labels` must be on a file system the workers share).
    labels : path-like, optional
        Also write the label volume here (``.npy``: int32; ``.tif``: ImageJ
        uint16 or float32 with the voxel size); slab by slab, never whole in
        memory, when the run has slabs.
    progress : bool, callable or Bars, optional
        True: a progress bar for each long stage (``tqdm.auto`` when tqdm is
        installed, a widget in a notebook; else a text bar on stderr); a
        callable: ``progress(stage, seconds)`` after every stage; a
        :class:`~xraypack.progress.Bars`: those bars. Default: nothing is
        drawn. The time and result of every stage are logged at INFO level
        to ``logging.getLogger("xraypack")`` either way.
    **deprecated
        ``verbose`` (stage lines on stderr; configure logging instead) and
        ``bars`` (use `progress`), kept for one release with a
        :class:`DeprecationWarning`.

    Returns
    -------
    SegmentResult
        With slabs, ``report['chunks']`` describes them and its ``cut_rods``
        counts owned rods that reached the end of their slab (0 unless the
        overlap is too small).

    Raises
    ------
    InputError
        Bad input: not 3-D, NaNs, no contrast, a bad voxel size, a top cut above
        the volume, rod hints larger than the container, a malformed or empty
        `roi` or one outside the volume or the container, a bad `chunk_size`,
        `overlap` or `labels` path, or `workers` without Dask; a path that
        :func:`~xraypack.volume.read_volume` refuses.
    """
    clock = clock_for_call(progress, deprecated)
    opts = dict(rod_diameter=rod_diameter, rod_length=rod_length, top_cut=top_cut,
                container_radius=container_radius, container_center=container_center, shape=shape,
                threshold=threshold, denoise=denoise, nominal=nominal, phase=phase, roi=roi)
    slab_opts = dict(chunk_size=chunk_size, overlap=overlap, workers=workers, scheduler=scheduler, labels=labels)
    run = _ScanRun(volume, voxel_size, opts, slab_opts, clock)
    try:
        run.measure()
        run.plan()
        run.count()
        run.rod_size()
        if run.smooth_along_fibres():
            run.count()
            run.rod_size()
        geo, res = run.rods()
        run.counts(res)
        label_volume = run.label_volume(res)
    finally:
        run.close()
    table = run.table(geo)
    clock.lap("table", f"{table.n} rods")
    if grey_check:
        table = run.grey_check(table)
        clock.lap("grey check", "agree" if run.report["grey_check"].get("agree") else "")
    run.report["timings"] = dict(clock.timings)
    return SegmentResult(table=table, labels=label_volume, timings=dict(clock.timings), report=run.report)
