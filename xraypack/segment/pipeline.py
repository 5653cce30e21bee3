"""The scan pipeline: CT volume -> rod table (the paper's section 3.2).

Stages (each its own module): container -> binarise -> distance -> markers ->
repair -> flood -> geometry -> top cut. :func:`segment_volume` chains them and
records the time of each stage and what it estimated or decided.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..progress import Bar, bars_enabled
from ..rodtable import RodTable, canonical_axes
from ..volume import Volume, check_voxel_size
from .binarise import binarise, measure_noise, midpoint_threshold, sample_voxels
from .container import find_container
from .distance import distance_map
from .flood import flood
from .geometry import rod_geometry
from .markers import CORE_LEVEL, core_markers, estimate_length, estimate_radius
from .repair import RodModel, _shape_stats, absorb_fragments, repair_markers, split_overfull
from .geometry import label_sums, moments_from_sums
from .topcut import apply_top_cut

__all__ = ["SegmentResult", "segment_volume", "QUALITY_FLAGS", "CORE_GREY"]

#: Grey level (fraction of the air-to-rod contrast) of the binary the markers come from.
CORE_GREY = 0.75

#: Bits of the per-rod ``quality`` column (0 = a whole rod fitting the model).
QUALITY_FLAGS = {"edge": 1, "short": 2, "long": 4, "diameter": 8, "fill": 16}


@dataclass
class SegmentResult:
    """What :func:`segment_volume` found.

    Attributes
    ----------
    table : RodTable
        The rods (source ``'scan'``), container frame, mm.
    labels : (nz, ny, nx) int32 ndarray
        Label ``i + 1`` marks the voxels of rod ``i`` of the table *before* the
        top cut (``table.columns['label']`` gives each rod's label).
    timings : dict
        Seconds per stage.
    report : dict
        What was measured, estimated and decided.
    """

    table: RodTable
    labels: np.ndarray
    timings: dict = field(default_factory=dict)
    report: dict = field(default_factory=dict)


class _Clock:
    """Times stages; with `verbose`, one line per stage on stderr (and, on big
    volumes, a "stage ..." line when a stage starts, overwritten on a terminal).

    ``bars`` (None: when stderr is a terminal; True; False) enables the
    progress bars of :meth:`bar`.
    """

    def __init__(self, verbose, progress, bars=False):
        self.t = time.perf_counter()
        self.timings = {}
        self.verbose = verbose
        self.progress = progress
        self.big = False
        self.bars = bars_enabled(bars)

    def begin(self, stage):
        if self.verbose and self.big:
            end = "\r" if sys.stderr.isatty() else "\n"
            sys.stderr.write(f"segment: {stage:<10} ...{end}")
            sys.stderr.flush()

    def bar(self, stage, total) -> Bar:
        """A progress bar for `stage` (drawn only when bars are enabled)."""
        return Bar(f"segment: {stage:<10}", total, enabled=self.bars)

    def lap(self, stage, note=""):
        now = time.perf_counter()
        dt = now - self.t
        self.timings[stage] = self.timings.get(stage, 0.0) + dt
        self.t = now
        if self.verbose:
            sys.stderr.write(f"segment: {stage:<10} {dt:7.2f} s  {note}\n")
            sys.stderr.flush()
        if self.progress is not None:
            self.progress(stage, dt)


def _positive(value, name):
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: {value!r} is not a number") from None
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"{name}: must be a positive length in mm, got {value!r}")
    return v


def _check_options(shape_zyx, vs, *, shape, rod_diameter, rod_length, top_cut, container_radius,
                   container_center):
    """Validated hints: ``(d_hint, l_hint, cut, r_hint, center_yx)``; InputError naming the bad one."""
    if shape not in ("cylinder", "spherocylinder"):
        raise InputError(f"shape: {shape!r} is not 'cylinder' or 'spherocylinder'")
    d_hint = _positive(rod_diameter, "rod_diameter")
    l_hint = _positive(rod_length, "rod_length")
    cut = _positive(top_cut, "top_cut")
    r_hint = _positive(container_radius, "container_radius")
    height = shape_zyx[0] * vs[0]
    if cut is not None and cut > height:
        raise InputError(f"top_cut: {cut:g} mm is above the top of the volume ({height:g} mm)")
    if d_hint is not None and l_hint is not None and l_hint < d_hint and shape == "spherocylinder":
        raise InputError(f"rod_length: {l_hint:g} mm is shorter than rod_diameter {d_hint:g} mm")
    center_yx = None
    if container_center is not None:
        cc = np.asarray(container_center, dtype=np.float64).reshape(-1)
        if cc.size != 2 or not np.isfinite(cc).all():
            raise InputError(f"container_center: expected two numbers (x, y) in mm, got {container_center!r}")
        center_yx = (float(cc[1]), float(cc[0]))
    return d_hint, l_hint, cut, r_hint, center_yx


def segment_volume(volume, *, rod_diameter=None, rod_length=None, top_cut=None,
                   container_radius=None, container_center=None, voxel_size=None,
                   shape: str = "cylinder", threshold: str = "midpoint", denoise="auto",
                   verbose: bool = False, progress=None, bars=False) -> SegmentResult:
    """Reconstruct every rod of a CT volume.

    Parameters
    ----------
    volume : Volume or (nz, ny, nx) ndarray
        Grey values, rods brighter than air; slice 0 at the bottom.
    rod_diameter, rod_length : float, optional
        Hints in mm; estimated from the data when not given.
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
        Needed when `volume` is a bare array.
    shape : {'cylinder', 'spherocylinder'}
        Rod model (flat ends as in the experiment, or the simulator's caps).
    threshold : {'midpoint', 'otsu', 'hysteresis'}
        See :func:`.binarise.binarise`.
    denoise : 'auto', bool or float
        See :func:`.binarise.binarise`.
    verbose : bool
        Print the time and result of every stage on stderr.
    progress : callable, optional
        ``progress(stage, seconds)`` after every stage.
    bars : bool or None
        Progress bars on stderr for the long stages (flood, geometry): None
        when stderr is a terminal, True always, False (default) never.

    Returns
    -------
    SegmentResult

    Raises
    ------
    InputError
        Bad input: not 3-D, NaNs, no contrast, a bad voxel size, a top cut above
        the volume, rod hints larger than the container.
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
    data = np.asarray(data) if not isinstance(data, np.ndarray) else data
    if data.ndim != 3:
        raise InputError(f"{where}: is {data.ndim}-D with shape {data.shape}; expected a 3-D stack (z, y, x)")
    if data.dtype.kind == "f" and not np.isfinite(data).all():
        raise InputError(f"{where}: contains NaN or infinite values")
    d_hint, l_hint, cut, r_hint, center_yx = _check_options(
        data.shape, vs, shape=shape, rod_diameter=rod_diameter, rod_length=rod_length, top_cut=top_cut,
        container_radius=container_radius, container_center=container_center)
    extent = tuple(n * d for n, d in zip(data.shape, vs))
    report: dict = {"shape": list(data.shape), "voxel_size": list(vs), "rod_shape": shape}
    clock.big = data.size > 20_000_000
    clock.begin("container")

    # --- container
    noise0 = measure_noise(data, where=where)
    # The wall's surface is where the grey value is half way from air to material.
    thr0 = midpoint_threshold(sample_voxels(data), noise0.threshold, noise0.sigma)
    cont = find_container(data, vs, thr0, radius=r_hint, center=center_yx)
    known_radius = math.isfinite(cont.radius)
    mask = cont.mask(data.shape, vs) if (cont.wall_found or cont.floor_found or r_hint is not None) else None
    if mask is not None and not known_radius:
        mask = (np.arange(data.shape[0]) + 0.5)[:, None, None] * vs[0] > cont.floor
        mask = np.broadcast_to(mask, data.shape)
    height = extent[0] - cont.floor
    if cut is not None and cut > height:
        raise InputError(f"top_cut: {cut:g} mm is above the top of the volume ({height:g} mm above the floor)")
    clock.lap("container", f"wall {'found' if cont.wall_found else 'not seen'}, "
              f"floor {'found' if cont.floor_found else 'not seen'}")
    if known_radius:
        _check_hints(d_hint, l_hint, cont.radius, height)

    # --- binarise
    clock.begin("binarise")
    with clock.bar("binarise", 1) as bar:
        binary, core, brep = binarise(data, None if mask is None else np.asarray(mask), method=threshold,
                                      denoise=denoise, where=where, core_level=CORE_GREY, progress=bar)
    report["binarise"] = brep.as_dict()
    clock.lap("binarise", brep.decision)

    # --- distance transform
    clock.begin("distance")
    # The distance map of the core binary (above 3/4 contrast) has deep necks
    # between touching rods; the flood then fills the whole (midpoint) binary.
    with clock.bar("distance", 1) as bar:  # slab by slab only when the bar is drawn
        dist = distance_map(core, vs, progress=bar if bar.enabled else None)
    core_fraction = float(np.count_nonzero(core)) / max(float(np.count_nonzero(binary)), 1.0)
    del core
    clock.lap("distance")

    # --- markers
    # The core level is relative to the ridge height of the core distance map
    # (the rod radius less the blur's erosion at 3/4 contrast), always measured.
    # With a diameter hint, the core radius follows from the volume ratio of the
    # core and full binaries, (a_core / a)^2.
    if d_hint is not None:
        a, a_from = 0.5 * d_hint * math.sqrt(core_fraction), "option"
    else:
        a, a_from = estimate_radius(dist), "estimated from the distance map"
    vmax = max(vs)
    markers, n_cores = core_markers(dist, a)
    if l_hint is not None:
        L, L_from = l_hint, "option"
    else:
        sums = label_sums(markers, n_cores, spacing=vs)
        _, clen, cwid, _ = _shape_stats(sums)
        L, L_from = estimate_length(clen, cwid, a, CORE_LEVEL, voxel=0.5 * vmax), "estimated from the rod cores"
    clock.lap("markers", f"{n_cores} cores, core radius {a:.4g} mm, L = {L:.4g} mm ({L_from})")
    grey_crop = _grey_crops(data, brep, mask)
    joined_share = 0.0
    if l_hint is None and n_cores:
        rough = RodModel(radius=a, length=L, voxel=vmax, length_known=False)
        # share of the core volume in joined cores (a few big ones matter, crumbs do not)
        joined_share = float(sums[cwid > rough.max_width(CORE_LEVEL), 0].sum() / max(sums[:, 0].sum(), 1.0))
    if l_hint is None and joined_share > 0.05:
        # Without a length hint the first guess (from cores, some of them
        # joined) can be far off: split joined cores on the radius alone, and
        # take the length from the pieces.
        rough = RodModel(radius=a, length=L, voxel=vmax, length_known=False)
        with clock.bar("markers", 1) as bar:
            pieces, n_pieces, _ = repair_markers(markers.copy(), n_cores, dist, rough, spacing=vs,
                                                 grey=grey_crop, progress=bar)
        _, plen, pwid, _ = _shape_stats(label_sums(pieces, n_pieces, spacing=vs))
        del pieces
        L = estimate_length(plen, pwid, a, CORE_LEVEL, voxel=0.5 * vmax, quantile=85.0)
        L_from = "estimated from the rod cores"
        clock.lap("markers", f"L = {L:.4g} mm from {n_pieces} split cores")
    cores = markers.copy() if l_hint is None else None
    for attempt in range(2):
        model = RodModel(radius=a, length=L, voxel=vmax)
        # --- rod-model repair
        clock.begin("repair")
        with clock.bar("repair", 1) as bar:
            markers, n_markers, rrep = repair_markers(markers, n_cores, dist, model, spacing=vs, grey=grey_crop,
                                                      progress=bar)
        report["repair"] = rrep.as_dict()
        clock.lap("repair", f"{rrep.debris} debris, {rrep.split} split into {rrep.pieces}, "
                  f"{rrep.merged} merged -> {n_markers} markers")
        # --- flood
        clock.begin("flood")
        seed_sums = label_sums(markers, n_markers, spacing=vs)
        seeds = moments_from_sums(seed_sums)
        with clock.bar("flood", 1) as bar:
            labels = flood(markers, binary, dist, out=markers, progress=bar)  # the markers are not needed after
        del markers
        clock.lap("flood")
        # --- geometry (starting from the markers' axes)
        clock.begin("geometry")
        bar = clock.bar("geometry", 3)  # geometry, fragments, geometry of the merged rods
        a_full = 0.5 * d_hint if d_hint else a / math.sqrt(max(core_fraction, 1e-6))
        geo = rod_geometry(labels, n_markers, spacing=vs, radius_hint=a_full, shape=shape, init=seeds)
        again, n_again, n_split = split_overfull(labels, geo, dist, model, spacing=vs, grey=grey_crop)
        if again is not None:
            # labels holding several rods: their cores split, everything flooded again
            seed_sums = label_sums(again, n_again, spacing=vs)
            seeds = moments_from_sums(seed_sums)
            labels, n_markers = flood(again, binary, dist, out=again), n_again
            del again
            geo = rod_geometry(labels, n_markers, spacing=vs, radius_hint=a_full, shape=shape, init=seeds)
        report["labels_split"] = n_split
        bar.update()
        labels, n_merged, absorbed, mapping = absorb_fragments(labels, geo, model, spacing=vs)
        bar.update()
        if absorbed:
            # moment sums are additive: the merged rods' markers are the sums of theirs
            merged_sums = np.zeros((n_merged, seed_sums.shape[1]))
            np.add.at(merged_sums, mapping[1:] - 1, seed_sums)
            seeds = moments_from_sums(merged_sums)
            n_markers = n_merged
            geo = rod_geometry(labels, n_markers, spacing=vs, radius_hint=a_full, shape=shape, init=seeds)
        bar.update()
        bar.close()
        report["fragments_absorbed"] = absorbed
        clock.lap("geometry", f"{absorbed} fragments absorbed" if absorbed else "")
        if cores is None:
            break
        # The length estimate is checked against the rods found; if it was
        # off by more than 3 %, the repair runs again with their median length.
        whole = ~geo.edge & np.isfinite(geo.length) & (geo.n_voxels > 0)
        L_found = float(np.median(geo.length[whole])) if whole.any() else L
        if abs(L_found - L) <= 0.03 * L:
            break
        L, L_from = L_found, "estimated from the rods found (second pass)"
        markers, cores = cores, None
        clock.lap("markers", f"length re-estimated: L = {L:.4g} mm; repairing again")
    del dist

    # container radius from the rod material when neither given nor seen
    if not known_radius:
        proj = binary.any(axis=0)
        jj, ii = np.nonzero(proj)
        r = np.hypot((jj + 0.5) * vs[1] - cont.center[0], (ii + 0.5) * vs[2] - cont.center[1])
        cont.radius = float(r.max() + 0.5 * max(vs[1], vs[2])) if r.size else 0.5 * min(extent[1:])
        cont.source["radius"] = "extent of the rod material (no wall seen)"
        _check_hints(d_hint, l_hint, cont.radius, height)
    del binary

    table = _to_table(geo, cont, vs, shape, height, report)
    report["container"] = cont.as_dict()
    report["core_ridge_radius"] = a
    report["rod_radius_from"] = a_from
    report["rod_length_used"] = L
    report["rod_length_from"] = L_from
    if table.n:
        report["rod_length_found"] = float(np.median(table.lengths))
        report["rod_diameter_found"] = float(np.median(table.diameters))
    report["rods"] = table.n
    if table.n:
        # Dominant orientation: principal axis of the length-weighted order tensor.
        q = np.einsum("n,ni,nj->ij", table.lengths, table.axes, table.axes) / table.lengths.sum()
        w, v = np.linalg.eigh(q)
        report["dominant_axis"] = [float(c) for c in canonical_axes(v[:, -1])[0]]
        report["dominant_order"] = float(1.5 * w[-1] - 0.5)
        report["S_vertical"] = float(np.mean(1.5 * table.axes[:, 2] ** 2 - 0.5))
    if cut is not None:
        table = apply_top_cut(table, cut)
        report["top_cut_removed"] = table.meta["top_cut_removed"]
    table.meta.update({
        "voxel_size": vs[0] if len(set(vs)) == 1 else list(vs),
        "rod_diameter_hint": d_hint if d_hint is not None else "none",
        "rod_length_hint": l_hint if l_hint is not None else "none",
        "rod_diameter_estimate": report.get("rod_diameter_found", float("nan")),
        "rod_length_estimate": report.get("rod_length_found", float("nan")),
        "threshold": brep.threshold, "threshold_method": threshold,
        "denoise": brep.decision,
        "container_radius_from": cont.source.get("radius"),
        "container_center_from": cont.source.get("center"),
        "floor_from": cont.source.get("floor"),
        "wall_fit_residual": cont.residual,
    })
    clock.lap("table", f"{table.n} rods")
    report["timings"] = dict(clock.timings)
    return SegmentResult(table=table, labels=labels, timings=dict(clock.timings), report=report)


def _grey_crops(data, brep, mask):
    """``crop(slices)``: grey values of a crop smoothed (GREY_SMOOTH), air 0 and rod 1.

    The rod level is the 99th percentile of the smoothed crop: at a few voxels
    per diameter the blurred rods never reach a plateau that the histogram
    peak would show.
    """
    from scipy import ndimage

    from .repair import GREY_SMOOTH

    air = brep.peaks[0]
    pad = int(math.ceil(3 * GREY_SMOOTH))

    def crop(sl):
        big = tuple(slice(max(q.start - pad, 0), min(q.stop + pad, n)) for q, n in zip(sl, data.shape))
        g = ndimage.gaussian_filter(np.asarray(data[big], dtype=np.float32), GREY_SMOOTH)
        inner = tuple(slice(q.start - b.start, q.stop - b.start) for q, b in zip(sl, big))
        g = g[inner]
        rod = float(np.percentile(g, 99))
        g = (g - np.float32(air)) * np.float32(1.0 / (rod - air) if rod > air else 1.0)
        if mask is not None:
            g = np.where(np.asarray(mask[sl]), g, 0.0)
        return g

    return crop


def _check_hints(d_hint, l_hint, radius, height):
    if d_hint is not None and d_hint >= 2 * radius:
        raise InputError(f"rod_diameter: {d_hint:g} mm does not fit in the container (diameter {2 * radius:g} mm)")
    diag = math.hypot(2 * radius, height)
    if l_hint is not None and l_hint > diag:
        raise InputError(f"rod_length: {l_hint:g} mm does not fit in the container "
                         f"(radius {radius:g} mm, height {height:g} mm)")


def _to_table(geo, cont, vs, shape, height, report) -> RodTable:
    """Rod geometry (image order, volume corner) -> rod table (container frame, x y z)."""
    ok = np.isfinite(geo.length) & np.isfinite(geo.diameter) & (geo.n_voxels > 0)
    ok &= np.isfinite(geo.center).all(axis=1) & (geo.length > 0) & (geo.diameter > 0)
    if shape == "spherocylinder":
        ok &= geo.length >= geo.diameter
    idx = np.flatnonzero(ok)
    c = geo.center[idx]
    centers = np.column_stack([c[:, 2] - cont.center[1], c[:, 1] - cont.center[0], c[:, 0] - cont.floor])
    ax = geo.axis[idx][:, ::-1]
    L, D = geo.length[idx], geo.diameter[idx]
    # Quality flags against the median rod of the scan.
    Lm = float(np.median(L)) if idx.size else 0.0
    Dm = float(np.median(D)) if idx.size else 0.0
    q = np.zeros(idx.size, dtype=np.int64)
    q |= np.where(geo.edge[idx], QUALITY_FLAGS["edge"], 0)
    q |= np.where(L < 0.8 * Lm, QUALITY_FLAGS["short"], 0)
    q |= np.where(L > 1.2 * Lm, QUALITY_FLAGS["long"], 0)
    q |= np.where(np.abs(D - Dm) > 0.15 * Dm, QUALITY_FLAGS["diameter"], 0)
    q |= np.where(np.abs(geo.fill[idx] - 1.0) > 0.25, QUALITY_FLAGS["fill"], 0)
    report["dropped_degenerate"] = int((~ok).sum())
    report["quality_counts"] = {k: int(((q & v) > 0).sum()) for k, v in QUALITY_FLAGS.items()}
    return RodTable(
        centers=centers, axes=ax, lengths=L, diameters=D, shape=shape,
        container_radius=cont.radius, container_height=height, source="scan",
        columns={"label": (idx + 1).astype(np.int64), "n_voxels": geo.n_voxels[idx].astype(np.int64),
                 "volume_ratio": geo.fill[idx], "fit_residual": geo.residual[idx],
                 "edge": geo.edge[idx].astype(np.int64), "quality": q},
    )
