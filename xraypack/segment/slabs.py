"""The per-slab chain of the scan pipeline, and which slab owns which rod.

The volume is cut in z into *cores* of ``chunk_size`` slices; each slab is
its core plus ``overlap`` slices above and below (the halo). An in-memory run
is one slab: the whole volume, with no halo. On every slab the same chain
runs with the volume's global measurements (:class:`SlabParams`): binarise
-> distance -> rod cores -> rod-model repair -> flood -> geometry. A rod
belongs to the slab whose core holds its centroid and is taken whole from
that slab (the halo is at least half a rod length plus a diameter); a slab
that is the whole volume owns every label.

:class:`Slab` makes each image of the chain on first use and keeps it, so
that the passes of a run over one slab in memory compute every image once;
:func:`slab_task` runs passes on a slab read afresh (a worker's task).
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np
from scipy import ndimage

from ..errors import InputError
from .axisfit import AXIS_FIT_BELOW, fit_axes, refine_axes
from .binarise import SAMPLE, apply_thresholds, smooth
from .orient import RIDGE_BELOW, axis_ridges, smooth_along
from .container import ContainerMask
from .containerblur import container_image, fit_container_image
from .distance import distance_map
from .sharpen import sharpen
from .flood import flood
from .geometry import RodGeometry, label_sums, moments_from_sums, rod_geometry
from .markers import core_markers
from .forward import forward_fit, mid_section, pooled_diameters, rods_image
from .material import diameter_from_volume, material_length, material_volumes, material_voxels, wall_voxels
from .relabel import relabel
from .repair import RodModel, absorb_fragments, grey_crops, repair_markers, split_overfull
from .junctions import JUNCTION_ROUNDS, return_junction_voxels
from .source import MemmapSlab

__all__ = ["RANK_BITS", "SlabParams", "Slab", "layout", "slab_task", "owned", "concat_rows",
           "sample_step"]

#: Bits of a staged label given to the rank of a rod within its slab (the rest: the slab).
RANK_BITS = 20


def layout(nz: int, chunk_size: int | None, overlap: int) -> list[tuple[int, int, int, int]]:
    """Slabs as ``(core start, core stop, slab start, slab stop)`` slices; None: one slab.

    Parameters
    ----------
    nz : int
        Slices of the volume.
    chunk_size : int or None
        Slices of each core (the last may be shorter); None: one slab, the whole volume.
    overlap : int
        Halo slices above and below each core (clipped at the volume's ends).

    Returns
    -------
    list of (int, int, int, int)
        Per slab, in z order.
    """
    if chunk_size is None:
        return [(0, nz, 0, nz)]
    starts = range(0, nz, chunk_size)
    return [(c0, min(c0 + chunk_size, nz), max(c0 - overlap, 0), min(c0 + chunk_size + overlap, nz))
            for c0 in starts]


@dataclass(frozen=True)
class SlabParams:
    """The global measurements every slab works with (small and picklable)."""

    nz: int
    spacing: tuple
    mask: ContainerMask
    method: str
    sigma: float
    threshold: float
    core_threshold: float
    contrast: float
    air: float
    shape: str
    rod_level: float = float("nan")    # grey level of the rod material (global)
    growth: int = 3                    # voxels the labels grow by to hold the PSF (material volumes)
    deficit: float = 1.0               # share of the rod contrast on a rod's axis (material volumes)
    blur: float = float("nan")         # PSF width (voxels), fitted (material lengths)
    along: bool = False                # smoothed along the local axes (orient.smooth_along) before `sigma`
    container_level: float = float("nan")  # grey of the container material: its blurred image is taken out
    container_sigma: float = float("nan")  # PSF width (mm) of the smoothed grey values, for that image
    container_wall_weight: float = 1.0     # the wall's contrast over the floor's in that image
    container_wall: bool = False       # the wall's surface was fitted (its image is taken out)
    container_floor: bool = False      # the floor's surface was fitted
    core_is_binary: bool = False       # no voxel of the volume reaches the core level
    sharpen: tuple | None = None       # (width, target) in voxels: the cores from sharpened grey values (.sharpen)
    grey_along: bool = False           # the split's grey values averaged along the rods (.repair.split_grey_along)
    sharp_core_threshold: float = float("nan")  # the core level of the sharpened grey values
    check_finite: bool = True          # check each slab for NaN (not yet done for the volume)
    radius: float = float("nan")      # core ridge radius a
    length: float = float("nan")      # rod length L
    length_spread: float = 0.0        # relative spread of the whole cores' lengths (the repair's tolerance)
    a_full: float = float("nan")      # rod radius for the geometry's trimming
    keep_cores: bool = True            # the rods pass may run again on the same cores
    labels_path: str | None = None
    labels_offset: int = 0


def sample_step(p: SlabParams) -> int:
    """Stride of the regular grey-value subsample (as :func:`.binarise.sample_voxels`).

    Parameters
    ----------
    p : SlabParams
        The global measurements (the volume's shape).

    Returns
    -------
    int
        Voxels between samples along each axis: ``round((size / SAMPLE)^(1/3))``, at least 1.
    """
    size = p.nz * p.mask.shape[1] * p.mask.shape[2]
    return max(1, int(round((size / SAMPLE) ** (1 / 3))))


def owned(center_z: np.ndarray, e0: int, c0: int, c1: int, dz: float) -> np.ndarray:
    """Rows whose centroid (slab coordinates, mm) lies in the core slices ``c0..c1``.

    Parameters
    ----------
    center_z : (n,) float ndarray
        Centroids' z in the slab, mm.
    e0 : int
        The slab's first slice in the volume.
    c0, c1 : int
        Core slices ``c0..c1`` (stop excluded) in the volume.
    dz : float
        Slice spacing, mm.

    Returns
    -------
    (n,) bool ndarray
        True where the centroid is finite and in ``[c0 dz, c1 dz)`` of the volume.
    """
    z = center_z + e0 * dz
    return np.isfinite(z) & (z >= c0 * dz) & (z < c1 * dz)


def _mapped_sums(sums: np.ndarray, mapping: np.ndarray, m: int) -> np.ndarray:
    """Markers' moment sums of labels ``1..n`` carried to labels ``1..m`` by `mapping` (old -> new, 0 dropped).

    Moment sums are additive: merged labels' sums are the sums of theirs.
    """
    new = mapping[1:]
    out = np.zeros((m, sums.shape[1]))
    np.add.at(out, new[new > 0] - 1, sums[new > 0])
    return out


class Slab:
    """One z-slab and the images of the chain, each made on first use.

    Parameters
    ----------
    raw : (nz, ny, nx) ndarray
        Grey values of the slab (core and halo).
    c0, c1, e0 : int
        Core slices ``c0..c1`` and the slab's first slice `e0`, in the volume.
    index : int
        The slab's rank (for staged labels and errors).
    clock : Clock, optional
        Stage laps and bars (a run over one slab in this process).
    box : tuple of slices, optional
        Where `raw` lies in the volume, when it is a box rather than whole slices.
    """

    def __init__(self, raw, c0, c1, e0, nz, *, index=0, clock=None, box=None):
        self.junction_voxels = 0   # voxels of junction labels given back (:func:`.junctions.return_junction_voxels`)
        self.raw, self.c0, self.c1, self.e0, self.index, self.clock = raw, c0, c1, e0, index, clock
        self.e1 = e0 + raw.shape[0]
        self.box = (slice(self.e0, self.e1),) if box is None else box
        self.whole = c0 == 0 and c1 == nz   # the only slab: its core is the volume
        self._work = self._binary = self._core = self._dist = self._mask = self._cimg = None
        self._cores = None        # (radius, markers, count): the pristine rod cores
        self._grey = None         # (sigma, values): the repair's grey values of a denoised scan
        self._checked = False

    # ---------------------------------------------------------------- images

    def _bar(self, stage, total=1):
        return self.clock.bar(stage, total) if self.clock is not None else None

    def work(self, p: SlabParams):
        """Grey values, smoothed when the global measurements chose denoising."""
        if self._work is None:
            if p.sigma > 0 or p.along:
                bar = self._bar("binarise")
                prog = None if bar is None else (lambda k, n: bar(k, n + 1))
                raw = smooth_along(self.raw) if p.along else self.raw
                self._work = smooth(raw, p.sigma, progress=prog) if p.sigma > 0 else raw
                if bar is not None:
                    bar.close()
            else:
                self._work = self.raw
        return self._work

    def sample(self, p: SlabParams, *, sharpened: bool = False):
        """The smoothed (or `sharpened`) grey values of the volume's regular subsample inside this core (float64)."""
        work = self.work(p)
        if sharpened:
            work = sharpen(self._container_out(work, p), *p.sharpen)
        step = sample_step(p)
        k = np.arange(((self.c0 + step - 1) // step) * step, self.c1, step)
        vals = work[k - self.e0, ::step, ::step]
        if p.mask.kind is not None:
            vals = vals[p.mask[k[0]:k[-1] + 1:step, ::step, ::step]] if k.size else vals.reshape(-1)
        return vals.reshape(-1).astype(np.float64)

    def binaries(self, p: SlabParams):
        """``(binary, core)``: rod material at the global threshold, and above the core level."""
        if self._binary is None:
            raw = self.raw
            if p.check_finite and not self._checked and raw.dtype.kind == "f" and not np.isfinite(raw).all():
                raise InputError(f"volume: contains NaN or infinite values (slices {self.e0}..{self.e1})")
            self._checked = True
            work = self._container_out(self.work(p), p)
            self._binary, self._core = apply_thresholds(work, method=p.method, threshold=p.threshold,
                                                        core_threshold=p.core_threshold, contrast=p.contrast,
                                                        mask=self._mask)
            if p.sharpen is not None:
                # blur filling the wedges between touching rods: the cores from sharpened grey values
                self._core = (sharpen(work, *p.sharpen) > p.sharp_core_threshold) & self._binary
            if not p.along:
                self._work = None   # smoothed along the fibres: kept for their axis markers (cores)
        return self._binary, self._core

    def _container_out(self, work, p: SlabParams):
        """`work` less the container's blurred image (rods next to it binarise as in the interior)."""
        if p.mask.kind is not None:
            self._mask = p.mask[self.box]
            if math.isfinite(p.container_level):
                self._cimg = c = container_image(p.mask, self.box, sigma=p.container_sigma,
                                                 wall=p.container_wall, floor=p.container_floor,
                                                 wall_weight=p.container_wall_weight)
                work = np.asarray(work, dtype=np.float32) - np.float32(p.container_level - p.air) * c
        return work

    def distance(self, p: SlabParams):
        """Distance map (mm) of the core binary (of the binary where no voxel reaches the core level)."""
        if self._dist is None:
            binary, core = self.binaries(p)
            bar = self._bar("distance")
            # slab by slab only when the bar is drawn
            self._dist = distance_map(binary if p.core_is_binary else core, p.spacing,
                                      progress=bar if bar is not None and bar.enabled else None)
            if bar is not None:
                bar.close()
            self._core = None
        return self._dist

    def cores(self, p: SlabParams, *, use: str = "copy"):
        """``(markers, n)``: the rod cores at the radius ``p.radius``.

        Rods longer than the view smoothed along their axes (``p.along``, ``p.length``
        infinite: fibres) with a core radius under ``RIDGE_BELOW`` voxels get
        markers on their own axes instead (:func:`.orient.axis_ridges`): their
        cores at a few voxels across break where the contrast fades and join
        their neighbours'.
        `use` ``'read'``: the kept cores themselves, not to be changed;
        ``'copy'``: a copy to change (the cores are kept for a later pass);
        ``'take'``: the cores themselves to change, forgotten here.
        """
        fibres = p.along and math.isinf(p.length) and p.radius < RIDGE_BELOW * max(p.spacing)
        if self._cores is None or self._cores[0] != (p.radius, fibres):
            if fibres:
                binary, _ = self.binaries(p)
                markers, n = axis_ridges(self.work(p), binary)
            else:
                markers, n = core_markers(self.distance(p), p.radius)
            self._cores = ((p.radius, fibres), markers, n)
        _, markers, n = self._cores
        if use == "take":
            self._cores = None
        return (markers.copy() if use == "copy" else markers), n

    def grey(self, p: SlabParams):
        """The repair's grey-value crops of this slab.

        Of a noisy denoised scan (``p.grey_along``, :func:`.repair.split_grey_along`),
        the denoised values averaged along the rods' local axes
        (:func:`.orient.smooth_along`), unsmoothed after: the crops' own
        Gaussian of the raw values (:data:`.repair.GREY_SMOOTH`) left so much
        noise at a CNR of 1.2 that the grey levels split joined cores across
        the rods (projection CT at 30 photons per pixel: 42 of 204 labels held
        under 85 % of one rod's voxels; 10 of 196 with these). Made at the
        first crop only.
        """
        self.binaries(p)
        if p.grey_along and p.sigma > 0 and not p.along:
            return grey_crops(lambda: self._along(p), p.air, self._mask, smoothing=0.0)
        return grey_crops(self.raw, p.air, self._mask)

    def _along(self, p: SlabParams):
        """The denoised grey values averaged along the local axes (kept: the repair may run more than once)."""
        if self._grey is None or self._grey[0] != p.sigma:
            self._grey = (p.sigma, smooth_along(smooth(self.raw, p.sigma)))
        return self._grey[1]

    def own(self, center_z, dz):
        """Rows (labels ``1..n`` less one) this slab owns, from their centroids' z (slab coordinates)."""
        if self.whole:
            return np.ones(center_z.shape, dtype=bool)
        return owned(center_z, self.e0, self.c0, self.c1, dz)

    def release(self):
        """Forget every image (the slab's memory goes back)."""
        self._work = self._binary = self._core = self._dist = self._mask = self._cores = self._cimg = None
        self._grey = None

    # ---------------------------------------------------------------- passes

    def run(self, p: SlabParams, what: tuple) -> dict:
        """The results of the passes named in `what` (owned parts only, small)."""
        out = {}
        if "sample" in what:
            out["sample"] = self.sample(p)
        if "sharp_sample" in what:
            out["sample"] = self.sample(p, sharpened=True)
        if "stats" in what:
            binary, core = self.binaries(p)
            cs = slice(self.c0 - self.e0, self.c1 - self.e0)
            out["n_binary"] = int(np.count_nonzero(binary[cs]))
            out["n_core"] = int(np.count_nonzero(core[cs]))
            out["projection"] = binary[cs].any(axis=0)
        if "radius" in what:
            from .markers import estimate_radius

            out["radius"] = estimate_radius(self.distance(p))
        if "cores" in what:
            out["core_sums"] = self._core_sums(p, pieces=False)
        if "pieces" in what:
            out["piece_sums"] = self._core_sums(p, pieces=True)
        if "rods" in what:
            out.update(self.rods(p))
        return out

    def _core_sums(self, p: SlabParams, *, pieces: bool):
        """Moment sums of the owned rod cores, or (`pieces`) of the cores split on the radius alone."""
        vs = p.spacing
        markers, n = self.cores(p, use="copy" if pieces else "read")
        if pieces:
            rough = RodModel(radius=p.radius, length=p.length, voxel=max(vs), length_known=False)
            bar = self._bar("markers")
            markers, n, _ = repair_markers(markers, n, self.distance(p), rough, spacing=vs, grey=self.grey(p),
                                           progress=bar)
            if bar is not None:
                bar.close()
        sums = label_sums(markers, n, spacing=vs)
        return sums[self.own(moments_from_sums(sums).centroid[:, 0], vs[0])]

    def rods(self, p: SlabParams) -> dict:
        """Repair, flood and geometry; the owned rods as rows of :class:`RodGeometry`."""
        vs, clock = p.spacing, self.clock
        model = RodModel(radius=p.radius, length=p.length, voxel=max(vs), spread=p.length_spread)
        markers, n_cores = self.cores(p, use="copy" if p.keep_cores else "take")
        binary, _ = self.binaries(p)
        dist, grey = self.distance(p), self.grey(p)
        if clock is not None:
            clock.begin("repair")
        bar = self._bar("repair")
        markers, n, rrep = repair_markers(markers, n_cores, dist, model, spacing=vs, grey=grey, progress=bar,
                                          material=binary)
        if clock is not None:
            bar.close()
            clock.lap("repair", f"{rrep.debris} debris, {rrep.split} split into {rrep.pieces}, "
                      f"{rrep.merged} merged -> {n} markers")
            clock.begin("flood")
        seed_sums = label_sums(markers, n, spacing=vs)
        bar = self._bar("flood")
        labels = flood(markers, binary, dist, out=markers, progress=bar)  # the markers are not needed after
        del markers
        if clock is not None:
            bar.close()
            clock.lap("flood")
            clock.begin("geometry")
        geo, labels, n, n_split, absorbed = self._geometry(labels, n, seed_sums, dist, grey, model, p)
        del dist, grey
        if not p.keep_cores:
            self._dist = None   # no pass follows on these cores: 4 bytes a voxel back for the fits below
        # at a few voxels per diameter, the axes from the grey values nearest each rod's axis (:mod:`.axisfit`)
        if 2 * p.a_full < AXIS_FIT_BELOW * max(vs):
            _, geo.axis = refine_axes(self.raw, geo.center, geo.axis, geo.length, spacing=vs, air=p.air,
                                      rod=p.rod_level, radius=p.a_full, shape=p.shape, mask=self._mask,
                                      valid=geo.n_voxels > 0)
        if clock is not None:
            done = [f"{absorbed} fragments absorbed"] if absorbed else []
            if self.junction_voxels:
                done.append(f"{self.junction_voxels} voxels of junctions given back to the rods they continue")
            clock.lap("geometry", ", ".join(done))
        # the found rods imaged again: registered to the grey values, the PSF fitted to them, each rod's axis
        # deficit from their image (:mod:`.forward`)
        capsule = p.shape == "spherocylinder"
        wall = wall0 = self._container_share(p)
        fwd = forward_fit(self.raw, labels, geo.center, geo.axis, geo.length, geo.diameter,
                          spacing=vs, mask=self._mask, capsule=capsule, start=p.blur, width=p.growth,
                          fixed=None if geo.bend is None else geo.bend > 0,
                          background=wall)
        geo.center = fwd.pop("center")
        drawn = fwd.pop("drawn", None)
        sigma = fwd["sigma"]
        blur = sigma if math.isfinite(sigma) else p.blur
        if wall is not None and math.isfinite(sigma):
            # the container's image at the width fitted to the rods (the edge fit's is low at a wide blur)
            wall = self._container_share(p, sigma=sigma * min(vs))
        sized = False   # the model's rods at the sizes their images fit (fit_axes)
        fitted_length = None
        if 2 * p.a_full < AXIS_FIT_BELOW * max(vs):
            # the axes fitted to the grey values through the rods' blurred image, the neighbours' included
            rfit = fit_axes(
                self.raw, geo.center, geo.axis, geo.length, geo.diameter * fwd["scale"], spacing=vs, sigma=sigma,
                air=p.air, rod=p.rod_level, shape=p.shape, mask=self._mask, valid=geo.n_voxels > 0,
                background=wall)
            geo.axis = rfit.axis
            fitted_length = self._refit_sized(p, labels, n, geo, fwd, rfit, wall0, capsule, sigma, drawn)
            if fitted_length is not None:
                sized = True
                sigma = blur = fwd["sigma"]
        has_container, wall = wall is not None, None   # fitted again to the grey values with the rods' image, below
        kw = dict(binary=binary, mask=self._mask, width=p.growth, air=p.air, rod=p.rod_level, spacing=vs,
                  deficit=p.deficit, center=geo.center, axis=geo.axis,
                  mid_half=mid_section(geo.length, geo.diameter, sigma, max(vs)))
        image = fwd.pop("image")
        # the second pass with the model's rods as wide as their material: the labels' widths (the threshold cuts
        # into a blurred edge) no longer set the deficits. Rods imaged at the sizes their images fit need none: a
        # material diameter fed back comes back with about 0.63 of its error (the deficits follow the model's
        # diameters), so at a blur of 1.5 voxels the second pass took phi_inf from +0.0020 to +0.0040
        passes = 1 if image is None or sized else 2
        if passes == 2:
            # the voxels read, from the labels alone: the same for both passes
            kw["voxels"] = material_voxels(labels, n, binary=binary, mask=self._mask, width=p.growth, spacing=vs,
                                           walls=None if self._mask is None or has_container else
                                           wall_voxels(self.raw, self._mask, air=p.air, rod=p.rod_level),
                                           center=geo.center, axis=geo.axis, mid_half=kw["mid_half"])
        for k in range(passes):
            if k:
                image = None   # one slab-sized image at a time
                image = rods_image(geo.center, geo.axis, geo.length, d, shape=self.raw.shape, spacing=vs,
                                   capsule=capsule)
            model = image
            if model is not None:
                ndimage.gaussian_filter(image, sigma, output=model)   # in place: one slab-sized array
            # the container's blur on the axes of the rods next to it, and its share of their voxels
            wall = None if model is None or not has_container else self._container_fit(p, model, sigma, fwd)
            geo.material, var = material_volumes(self.raw, labels, n, model=model, container=wall, **kw)
            del model
            wall = None
            geo.material_length = material_length(var, geo.axis, geo.diameter, blur=blur, spacing=vs, shape=p.shape)
            if fitted_length is not None:
                geo.material_length = np.where(np.isfinite(fitted_length), fitted_length, geo.material_length)
            L = geo.material_length
            d = diameter_from_volume(geo.material, np.where(np.isfinite(L) & (L > 0), L, geo.length), p.shape)
            d = np.where(np.isfinite(d) & (d > 0), d, geo.diameter)
        del wall, image
        kw = None
        if clock is not None:
            clock.lap("material", f"labels grown by {p.growth} voxels")
        out = self._owned_rows(labels, geo, n, p, rrep.as_dict(), n_split, absorbed)
        out["psf"] = fwd
        return out

    def _refit_sized(self, p: SlabParams, labels, n, geo, fwd: dict, rfit, wall, capsule: bool, sigma: float,
                     drawn) -> np.ndarray | None:
        """The width, scale and registration fitted again (into `fwd` and ``geo.center``) to the rods at the sizes
        their images fit (`rfit`, :func:`.axisfit.fit_axes`); the straight rods' fitted lengths (NaN for the others),
        or None where this fit could not be made (``fwd['image']`` then drawn again from `drawn` if it was let go)."""
        vs = p.spacing
        fc, _, fl, fd, fitted = rfit[:5]
        # rods cut by the volume's faces keep their labels' sizes and centres (their images go on past the data)
        use = fitted & ~self._faces(labels, n, p)[0][1:]
        if not (use.any() and math.isfinite(sigma)):
            return None
        # the width fitted again to the rods as their images fit: the labels' scatter of diameters (4 %)
        # and lengths (7 %) at a blur of 2 voxels took it 1.99 -> 1.82 for 2.0, and 1.91 after this
        fc = np.where(use[:, None], fc, geo.center)
        fl = np.where(use, fl, geo.length)
        fd = np.where(use, fd / fwd["scale"], geo.diameter)
        # the model's diameters towards their common size as far as their errors ask: a rod's own is a few
        # per cent off at a blur of 2 voxels, and the model's scatter took the width 2.0 -> 1.91-1.94
        pooled, pool = pooled_diameters(np.where(use, fd, np.nan), rfit.diameter_se / fwd["scale"])
        fd = np.where(use, pooled, fd)
        fwd["image"] = None   # drawn again if this fit fails: one slab-sized rod image in it
        again = forward_fit(self.raw, labels, fc, geo.axis, fl, fd, spacing=vs, mask=self._mask, capsule=capsule,
                            start=sigma, width=p.growth, fixed=None if geo.bend is None else geo.bend > 0,
                            background=wall)
        again.pop("drawn", None)
        if not math.isfinite(again["sigma"]):
            fwd["image"] = rods_image(*drawn, shape=self.raw.shape, spacing=vs, capsule=capsule)
            return None
        # the lengths their images fit, of the straight rods: the material's axial variance reads 1 %
        # short at a blur of 2 voxels (scatter 1.5 %, these 0.35 %), and phi(z) at the floor and top with it
        straight = np.ones(n, dtype=bool) if geo.bend is None else ~(geo.bend > 0)
        fwd.update(again, pooled=pool)
        del again   # its image is fwd's now: one reference, freed when the image is drawn again
        geo.center = fwd.pop("center")
        return np.where(use & straight, fl, np.nan)

    def _container_share(self, p: SlabParams, sigma: float | None = None):
        """The container's blurred image in grey values above the air (as taken out before binarising, or through a
        PSF of `sigma` mm), or None."""
        if p.mask.kind is None or not math.isfinite(p.container_level) or not p.rod_level > p.air:
            return None
        c = self._cimg if sigma is None else None
        if c is None:
            c = container_image(p.mask, self.box, sigma=p.container_sigma if sigma is None else sigma,
                                wall=p.container_wall, floor=p.container_floor, wall_weight=p.container_wall_weight)
        self._cimg = None
        return np.float32(p.container_level - p.air) * c

    def _container_fit(self, p: SlabParams, model: np.ndarray, sigma: float, fwd: dict) -> np.ndarray:
        """The container's blurred image in grey values above the air, its faces' contrasts and shifts fitted to the
        grey values clear of the rods (`model`, through a PSF of `sigma` voxels); the fit into ``fwd['container']``."""
        given = p.container_level - p.air
        image, info = fit_container_image(self.raw, model, p.mask, self.box, sigma=sigma * min(p.spacing),
                                          wall=p.container_wall, floor=p.container_floor,
                                          levels=(given, given * p.container_wall_weight))
        fwd["container"] = info
        return image

    def _geometry(self, labels, n, seed_sums, dist, grey, model, p: SlabParams):
        """Geometry from the flooded labels; labels holding several rods split, fragments absorbed, junctions given back."""
        vs = p.spacing
        bar = self._bar("geometry", 3)  # geometry, fragments, geometry of the merged rods
        geo = rod_geometry(labels, n, spacing=vs, radius_hint=p.a_full, shape=p.shape,
                           init=moments_from_sums(seed_sums))
        again, n_again, n_split = split_overfull(labels, geo, dist, model, spacing=vs, grey=grey)
        if again is not None:
            # labels holding several rods: their cores split, everything flooded again
            seed_sums = label_sums(again, n_again, spacing=vs)
            labels, n = flood(again, self._binary, dist, out=again), n_again
            del again
            geo = rod_geometry(labels, n, spacing=vs, radius_hint=p.a_full, shape=p.shape,
                               init=moments_from_sums(seed_sums))
        if bar is not None:
            bar.update()
        labels, geo, n, seed_sums, absorbed = self._absorb(labels, geo, n, seed_sums, model, p)
        self.junction_voxels = 0
        for _ in range(JUNCTION_ROUNDS):
            # a junction's voxels back with the short rods they continue (emptied labels dropped); a junction
            # whose neighbour was one itself is seen in the next round
            labels, n_kept, moved, kept = return_junction_voxels(labels, geo, model, spacing=vs)
            if not moved:
                break
            self.junction_voxels += moved
            seed_sums, n = _mapped_sums(seed_sums, kept, n_kept), n_kept
            geo = rod_geometry(labels, n, spacing=vs, radius_hint=p.a_full, shape=p.shape,
                               init=moments_from_sums(seed_sums))
        if self.junction_voxels:
            # what is left of a junction is a fragment
            labels, geo, n, seed_sums, more = self._absorb(labels, geo, n, seed_sums, model, p)
            absorbed += more
        if bar is not None:
            bar.update(2)
            bar.close()
        return geo, labels, n, n_split, absorbed

    @staticmethod
    def _absorb(labels, geo, n, seed_sums, model, p: SlabParams):
        """:func:`.repair.absorb_fragments` and the merged rods' geometry: ``(labels, geo, n, seed_sums, absorbed)``."""
        labels, n_merged, absorbed, mapping = absorb_fragments(labels, geo, model, spacing=p.spacing)
        if absorbed:
            seed_sums, n = _mapped_sums(seed_sums, mapping, n_merged), n_merged
            geo = rod_geometry(labels, n, spacing=p.spacing, radius_hint=p.a_full, shape=p.shape,
                               init=moments_from_sums(seed_sums))
        return labels, geo, n, seed_sums, absorbed

    def _faces(self, labels, n, p: SlabParams) -> tuple[np.ndarray, np.ndarray]:
        """``(edge, cut)`` per label ``0..n``: on a face of the volume, and on an inner face of the slab.

        The slab's y and x faces are the volume's; its z faces only at the volume's ends.
        """
        real = [labels[:, 0], labels[:, -1], labels[:, :, 0], labels[:, :, -1]]
        inner = []
        (real if self.e0 == 0 else inner).append(labels[0])
        (real if self.e1 == p.nz else inner).append(labels[-1])
        edge, cut = np.zeros(n + 1, bool), np.zeros(n + 1, bool)
        for f in real:
            edge[np.unique(f)] = True
        for f in inner:
            cut[np.unique(f)] = True
        return edge, cut

    def _owned_rows(self, labels, geo, n, p: SlabParams, repair, n_split, absorbed) -> dict:
        """The owned rods (volume coordinates), their staged labels, and the slab's counts."""
        vs = p.spacing
        ids = np.flatnonzero(self.own(geo.center[:, 0], vs[0]))
        edge, cut = self._faces(labels, n, p)
        if ids.size >= 2**RANK_BITS and not self.whole:
            raise InputError(f"chunk_size: slab {self.index} holds {ids.size} rods; use a smaller chunk size")
        center = geo.center[ids].copy()
        center[:, 0] += self.e0 * vs[0]
        rows = {"center": center, "axis": geo.axis[ids], "length": geo.length[ids], "diameter": geo.diameter[ids],
                "n_voxels": geo.n_voxels[ids], "fill": geo.fill[ids], "residual": geo.residual[ids],
                "edge": edge[1:][ids], "material": geo.material[ids],
                "material_length": geo.material_length[ids], "bend": geo.bend[ids], "bend_dir": geo.bend_dir[ids]}
        out = {"rows": rows, "cut": int(cut[1:][ids].sum()), "repair": repair, "labels_split": n_split,
               "absorbed": absorbed, "junction_voxels": self.junction_voxels}
        if self.whole and self.clock is not None:
            out["labels"] = labels   # one slab in this process: the labels are the volume's
        elif p.labels_path is not None:
            self._stage_labels(labels, ids, n, p)
        return out

    def _stage_labels(self, labels, ids, n, p: SlabParams):
        """Write the owned labels as ``(slab, rank)`` into the staged label volume."""
        lut = np.zeros(n + 1, dtype=np.int32)
        lut[ids + 1] = (self.index << RANK_BITS) + np.arange(1, ids.size + 1, dtype=np.int32)
        staged = relabel(labels, lut)
        ny, nx = labels.shape[1:]
        m = np.memmap(p.labels_path, dtype=np.int32, mode="r+", shape=labels.shape,
                      offset=p.labels_offset + self.e0 * ny * nx * 4)
        sel = staged > 0
        m[sel] = staged[sel]
        m.flush()
        del m


def slab_task(source: MemmapSlab | np.ndarray, c0: int, c1: int, e0: int, p: SlabParams, what: tuple,
              index: int = 0) -> dict:
    """Run the passes `what` on a slab read from `source` (a :class:`.source.MemmapSlab` or an array).

    Parameters
    ----------
    source : MemmapSlab or (nz, ny, nx) array_like
        Grey values of the slab (core and halo).
    c0, c1, e0 : int
        Core slices ``c0..c1`` and the slab's first slice `e0`, in the volume.
    p : SlabParams
        The global measurements.
    what : tuple of str
        Passes: ``'sample'``, ``'stats'``, ``'radius'``, ``'cores'``, ``'pieces'``, ``'rods'``.
    index : int
        The slab's rank (for staged labels and errors).

    Returns
    -------
    dict
        The results of :meth:`Slab.run` (owned parts only).

    Raises
    ------
    InputError
        When the slab holds NaN or infinite values (and ``p.check_finite``),
        or too many rods for its staged labels.
    """
    raw = source.read() if isinstance(source, MemmapSlab) else np.asarray(source)
    return Slab(raw, c0, c1, e0, p.nz, index=index).run(p, what)


def concat_rows(parts: list[dict]) -> RodGeometry:
    """The rows of every slab as one :class:`RodGeometry` (slab order).

    Parameters
    ----------
    parts : list of dict
        The ``'rows'`` of each slab's :meth:`Slab.run`.

    Returns
    -------
    RodGeometry
        Volume coordinates, mm, image order; empty when `parts` is.
    """
    keys = ("center", "axis", "length", "diameter", "n_voxels", "fill", "residual", "edge", "material",
            "material_length", "bend", "bend_dir")
    return RodGeometry(**{k: np.concatenate([q[k] for q in parts]) if parts else np.zeros((0, 3) if k in
                          ("center", "axis", "bend_dir") else 0) for k in keys})
