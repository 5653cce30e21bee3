"""Make the markers follow the rod model before the watershed.

Plain peak finding on the distance map seeds several markers per rod. Here
each marker is a rod core (:mod:`.markers`), checked against the core of one
rod of radius ``a`` and length ``L`` (radius ``(1 - c) a``, length
``L - 2 c a``):

1. **discard debris**: cores far smaller than a rod's;
2. **split** cores too wide or too long, trying in turn: grey levels of the
   smoothed scan (the blurred wedge between touching rods stays darker than
   their axes), higher core levels ``c`` (rods side by side, crossing or
   touching end to side are joined through a neck where the distance is below
   ``a``), a lengthwise cut of a flat ribbon (two parallel rods), and a cut
   along the axis into ``round(length / L)`` pieces (rods end to end, flat
   faces flush); noise-broken pieces of one rod are merged first when
   collinear; the pieces are regrown over the whole original core, and
   regrown voxels far from their piece's axis line (a rod none of whose
   pieces survived) are split again into markers of their own;
3. **merge** collinear, adjacent fragments whose union is no longer than one
   rod's core, joined through rod material; with rods longer than the view
   (fibres, no rod length), pieces end to end on one axis, however long;

then the repaired markers are flooded (:func:`.flood.flood`),
:func:`split_overfull` splits the cores of labels still holding several rods
(for a second flood), and :func:`absorb_fragments` joins flooded fragments and
slivers to the rod they belong to.
Only the few cores that fail the check are looked at one by one (in their
bounding box); the checks themselves are vectorised over all cores.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from .binarise import gaussian_noise_factor
from .flood import flood
from .geometry import label_sums, moments_from_sums
from .markers import CORE_LEVEL, FACES
from .relabel import relabel

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .geometry import LabelMoments, RodGeometry

__all__ = ["RodModel", "shape_stats", "grey_crops", "split_grey_along", "repair_markers", "split_overfull",
           "absorb_fragments", "touching_labels"]

#: Core levels tried, in turn, when splitting a joined core.
SPLIT_LEVELS = (0.68, 0.76, 0.84)
#: Grey levels (fraction of the air-to-rod contrast) tried next.
GREY_LEVELS = (0.8, 0.85, 0.9, 0.94)
#: Widest union of two fragments merged, in units of a single core's ``max_width``
#: (noise widens single cores at a few voxels per diameter; two parallel rods
#: side by side are twice as wide and more).
MERGE_WIDTH = 1.3
#: Distance (rod radii) from a marker's axis beyond which its regrown voxels
#: are another rod's.
FAR = 1.75
#: Fill (label volume over pi a^2 L) below which a flooded label is a sliver
#: of a rod, not a rod: whole rods fill 0.92 or more at 8 voxels per D and a
#: blur up to 1.5 voxels; at a blur of 2 the slivers cut off lengthwise along a
#: neighbour fill 0.45-0.57 (0.4 left five of them as rods).
SLIVER_FILL = 0.6
#: ... and for a label cut by the volume's faces, whose cut may be oblique (the tip of a rod
#: reaching into the view: 138 voxels filling 0.4-0.6 of their cylinder in ``bench_fov.py``).
SLIVER_FILL_CUT = 0.4
#: Share of the labels' median diameter below which a label of a rod's length is a lengthwise half of one: at a
#: blur of 2 voxels (8 voxels per D) the core of one rod split lengthwise gives two labels of 0.56-0.79 of it, side
#: by side with their axes 1.4 mm apart (for D 3.2); whole rods' diameters scatter by 4 %.
THIN_DIAMETER = 0.85
#: Voxels per rod diameter below which the rod cores cannot keep touching rods apart (warned of):
#: a jammed packing gives recall 0.99 at 6 and 0.49 at 5 (benchmarks/results/segment_real_rods.csv).
MIN_VOXELS_PER_DIAMETER = 6.0
#: Share of its own cylinder above which a flooded label holds several rods (:func:`split_overfull`).
OVERFULL = 1.4
#: Smoothing (voxels) of the grey values used for splitting, unless :func:`split_grey_along`.
GREY_SMOOTH = 1.2
#: Contrast-to-noise ratio below which :data:`GREY_SMOOTH` leaves too much noise for the grey levels
#: (steps of 0.04 to 0.05 of the contrast): noise of a 25th of the contrast.
GREY_MIN_CNR = 25.0
#: Rods longer than the view (fibres): the farthest apart (core ridge radii, plus a voxel)
#: the facing ends of two pieces of one fibre's marker are joined, ...
END_GAP = 8.0
#: ... the largest angle (degrees) between their axes, ...
END_ANGLE = 15.0
#: ... and the farthest each end lies from the other piece's axis line, in core radii plus a
#: voxel (a neighbour side by side or staggered is a fibre's width off it).
END_OFFSET = 1.5


#: Core lengths (of one rod's) above which a core holds more than one rod, for rods of one length.
SPLIT_LONGER = 1.3
#: Robust standard deviations of the cores' length spread a core may exceed the median by and be one rod.
SPREAD_SIGMAS = 3.0
#: Most core lengths one rod's core may have however the lengths spread (two rods end to end have over 2).
MAX_LONGER = 1.7


@dataclass
class RodModel:
    """The rod a marker should be the core of (mm).

    Attributes
    ----------
    radius, length : float
        Rod radius ``a`` and end-to-end length ``L``.
    voxel : float
        Largest voxel edge (discretisation allowance).
    length_known : bool
        False while `length` is only a first guess: pieces need only be a few
        radii long, and long cores are not cut along their axis. An infinite
        `length` (rods longer than the view: no rod end seen) is never known:
        nothing is cut to a length, and fragments join whatever they continue.
    spread : float
        Relative spread (robust standard deviation over the median) of the
        scan's whole rod cores' lengths: with rods cut to lengths spread
        widely, a core is too long only beyond :attr:`longer` core lengths.
    """

    radius: float
    length: float
    voxel: float
    length_known: bool = True
    spread: float = 0.0

    @property
    def longer(self) -> float:
        """Core lengths (of :meth:`core_length`) above which a core holds more than one rod: :data:`SPLIT_LONGER`,
        widened to :data:`SPREAD_SIGMAS` of the cores' spread (at most :data:`MAX_LONGER`)."""
        s = self.spread if math.isfinite(self.spread) else 0.0
        return min(max(SPLIT_LONGER, 1.0 + SPREAD_SIGMAS * s), MAX_LONGER)

    def __post_init__(self):
        if not math.isfinite(self.length):
            self.length_known = False

    def min_piece(self, level):
        """Shortest core piece kept when a joined core is split."""
        if self.length_known:
            return 0.4 * self.core_length(level)
        return 4.0 * self.radius

    def core_radius(self, level):
        return (1 - level) * self.radius

    def core_length(self, level):
        return max(self.length - 2 * level * self.radius, self.radius)

    def max_width(self, level):
        """Largest ``sqrt(2 <r^2>)`` of a single rod's core at ``level``."""
        return 1.45 * self.core_radius(level) + 0.8 * self.voxel

    def core_voxels(self, level, voxel_volume):
        """Voxels of one rod's core (of a core piece :meth:`min_piece` long when the length is infinite)."""
        rc = max(self.core_radius(level), 0.5 * self.voxel)
        lc = self.core_length(level) if math.isfinite(self.length) else self.min_piece(level)
        return np.pi * rc * rc * lc / voxel_volume


def grey_crops(data: ArrayLike | Callable[[], ArrayLike], air: float, mask: ArrayLike | None = None, *,
               smoothing: float = GREY_SMOOTH) -> Callable[[tuple[slice, ...]], np.ndarray]:
    """``crop(slices)``: grey values of a crop smoothed (`smoothing`), air 0 and rod 1.

    `air` is the air level of the volume (its lower class peak). The rod level
    is the 99th percentile of the smoothed crop: at a few voxels per diameter
    the blurred rods never reach a plateau that the histogram peak would show.
    Outside `mask` (the container) the grey value is 0.

    Parameters
    ----------
    data : (nz, ny, nx) array_like, or a callable returning one
        Grey values; a callable is called once, at the first crop (values
        costly to make are made only when a core is split).
    air : float
        Grey level of air.
    mask : (nz, ny, nx) bool array_like, optional
        Container interior.
    smoothing : float
        Gaussian sigma (voxels) of each crop; 0 for none.

    Returns
    -------
    callable
        ``crop(slices) -> float32 ndarray`` of the crop's shape (smoothed over
        a margin of ``ceil(3 smoothing)`` voxels around it; left unscaled when
        its 99th percentile is not above `air`).
    """
    pad = int(math.ceil(3 * smoothing))
    source = [data]

    def crop(sl):
        if callable(source[0]):
            source[0] = source[0]()
        vals = source[0]
        big = tuple(slice(max(q.start - pad, 0), min(q.stop + pad, n)) for q, n in zip(sl, vals.shape))
        g = np.asarray(vals[big], dtype=np.float32)
        if smoothing > 0:
            g = ndimage.gaussian_filter(g, smoothing)
        inner = tuple(slice(q.start - b.start, q.stop - b.start) for q, b in zip(sl, big))
        g = g[inner]
        rod = float(np.percentile(g, 99))
        g = (g - np.float32(air)) * np.float32(1.0 / (rod - air) if rod > air else 1.0)
        if mask is not None:
            g = np.where(np.asarray(mask[sl]), g, 0.0)
        return g

    return crop


def split_grey_along(cnr: float, sigma: float) -> bool:
    """Whether the split's grey values are the denoised ones averaged along the rods' local axes.

    The crops' Gaussian of :data:`GREY_SMOOTH` divides white noise by
    ``(4 pi)^(3/4) GREY_SMOOTH^(3/2)`` (9.3); when that leaves a CNR below
    :data:`GREY_MIN_CNR` (a scan's measured CNR below 2.7) and the scan was
    denoised (Gaussian `sigma`), the denoised values averaged along the rods
    (:func:`.orient.smooth_along`) are used instead (:meth:`.slabs.Slab.grey`).

    Parameters
    ----------
    cnr : float
        The scan's measured CNR (before denoising).
    sigma : float
        The denoising's Gaussian, voxels (0 for none).

    Returns
    -------
    bool
    """
    left = cnr * gaussian_noise_factor(GREY_SMOOTH)
    return sigma > 0 and math.isfinite(cnr) and left < GREY_MIN_CNR


def _grow(sl):
    """A bounding box one voxel larger on every side (clipped below at 0; slicing clips above)."""
    return tuple(slice(max(q.start - 1, 0), q.stop + 1) for q in sl)


def touching_labels(labels: np.ndarray, box: tuple, label: int) -> tuple:
    """The labels sharing a face with `label`, from its bounding box `box` (``find_objects``).

    Parameters
    ----------
    labels : (nz, ny, nx) int ndarray
        Labels ``1..n``.
    box : tuple of slice
        The bounding box of `label` in `labels`.
    label : int
        The label whose neighbours are wanted.

    Returns
    -------
    sl : tuple of slice
        `box` grown by a voxel.
    crop : ndarray
        ``labels[sl]`` (a view: writing to it relabels `labels`).
    me : bool ndarray
        ``crop == label``.
    others : (k,) ndarray
        The touching labels (``1..n``, not `label`).
    contact : (k,) ndarray
        Faces each shares with `label`.
    """
    sl = _grow(box)
    crop = labels[sl]
    me = crop == label
    shell = ndimage.binary_dilation(me, structure=FACES) & ~me
    others, contact = np.unique(crop[shell], return_counts=True)
    keep = (others > 0) & (others != label)
    return sl, crop, me, others[keep], contact[keep]


def shape_stats(sums: np.ndarray) -> tuple[LabelMoments, np.ndarray, np.ndarray, np.ndarray]:
    """Core length ``sqrt(12 l1)`` and width ``sqrt(2 (l2 + l3))`` and axis per row.

    Parameters
    ----------
    sums : (n, 10) float ndarray
        Moment sums (:func:`.geometry.label_sums`).

    Returns
    -------
    moments : LabelMoments
        :func:`.geometry.moments_from_sums` of `sums`.
    length, width : (n,) float ndarray
        mm, from the covariance's eigenvalues ``l1 >= l2 >= l3``.
    axis : (n, 3) float ndarray
        Principal axis per row, image order (z, y, x).
    """
    mom = moments_from_sums(sums)
    w, v = np.linalg.eigh(mom.cov)
    length = np.sqrt(12.0 * np.maximum(w[:, 2], 0.0))
    width = np.sqrt(2.0 * np.maximum(w[:, 0] + w[:, 1], 0.0))
    return mom, length, width, v[:, :, 2]


def _crop_sums(mask, origin, spacing):
    """Moment sums (one row) of a boolean crop placed at voxel ``origin``."""
    kk, jj, ii = np.nonzero(mask)
    z = (kk + origin[0] + 0.5) * spacing[0]
    y = (jj + origin[1] + 0.5) * spacing[1]
    x = (ii + origin[2] + 0.5) * spacing[2]
    return np.array([kk.size, z.sum(), y.sum(), x.sum(), (z * z).sum(), (y * y).sum(), (x * x).sum(),
                     (z * y).sum(), (z * x).sum(), (y * x).sum()]), (z, y, x)


def _pieces(lab, k, dist, model, spacing, level):
    """Groups of piece labels (1-based) that make a rod's core at least ``min_piece`` long.

    Noise breaks a rod's core at a high level into short pieces: pieces a few
    core radii long are first merged when collinear (:func:`_merge_fragments`
    on the crop), so that a broken rod still counts as one.
    """
    sums = label_sums(lab, k, spacing=spacing)
    _, plen, _, _ = shape_stats(sums)
    sums[plen < 3.0 * model.radius] = 0
    lut = _merge_fragments(k, sums, dist, model, spacing, level, RepairReport())
    groups = [np.flatnonzero(lut[1:] == g) + 1 for g in range(1, int(lut.max()) + 1)]
    if not groups:
        return []
    gsums = np.array([sums[g - 1].sum(axis=0) for g in groups])
    _, glen, _, _ = shape_stats(gsums)
    return [g for g, ln in zip(groups, glen) if ln >= model.min_piece(level)]


def _recurse(lab, big, dist, grey, origin, lv, model, spacing, vv, grey_level, cuts):
    out = []
    objects = ndimage.find_objects(lab)
    for g in big:
        sl = _grow(tuple(slice(min(objects[b - 1][d].start for b in g), max(objects[b - 1][d].stop for b in g))
                         for d in range(3)))
        off = [q.start for q in sl]
        sub_origin = tuple(o + q for o, q in zip(origin, off))
        sub = grey if grey is None else grey[sl]
        comp = np.isin(lab[sl], g)
        for idx in _split(comp, dist[sl], sub, sub_origin, lv, model, spacing, vv, grey_level, cuts):
            out.append(tuple(i + q for i, q in zip(idx, off)))
    return out


def _split(comp, dist, grey, origin, level, model, spacing, vv, grey_level=0.0, cuts=True):
    """Pieces of one core that fit the rod model.

    ``comp`` is a boolean crop (one voxel of margin) of the core, ``dist`` the
    distance map and ``grey`` the smoothed grey values (0 air, 1 rod; or None)
    on the same crop, ``origin`` the crop's corner (voxels). Grey levels are
    tried first (the blurred wedge between touching rods stays darker than
    their axes, even where blur has filled it above the binarisation
    threshold), then distance levels. Returns index tuples into the crop.
    """
    sums, (z, y, x) = _crop_sums(comp, origin, spacing)
    if sums[0] == 0:
        return []
    _, length, width, axis = shape_stats(sums[None])
    length, width, axis = float(length[0]), float(width[0]), axis[0]
    too_long = model.length_known and length > model.longer * model.core_length(level)
    if width <= model.max_width(level) and not too_long:
        return [np.nonzero(comp)]
    if grey is not None:
        for gl in GREY_LEVELS:
            if gl <= grey_level:
                continue
            lab, k = ndimage.label(comp & (grey > gl), structure=FACES)
            if k < 2:
                continue
            big = _pieces(lab, k, dist, model, spacing, level)
            if len(big) >= 2:
                return _recurse(lab, big, dist, grey, origin, level, model, spacing, vv, gl, cuts)
    if True:
        for lv in SPLIT_LEVELS:
            if lv <= level:
                continue
            lab, k = ndimage.label(comp & (dist > lv * model.radius), structure=FACES)
            if k < 2:
                continue
            # Pieces long enough to be a rod's core at this level; crumbs are left to the flood.
            big = _pieces(lab, k, dist, model, spacing, lv)
            if len(big) >= 2:
                return _recurse(lab, big, dist, grey, origin, lv, model, spacing, vv, grey_level, cuts)
    idx = np.nonzero(comp)
    if not cuts:
        return [idx]
    # Still one piece, a flat ribbon (two parallel rods side by side whose
    # contact the blur filled): cut it lengthwise, across its second axis.
    if width > model.max_width(level):
        pts = np.column_stack([z, y, x])
        pts = pts - pts.mean(axis=0)
        w, v = np.linalg.eigh(pts.T @ pts / len(pts))
        # two rods side by side are about 2 a apart (a thin core at a high level is not)
        if w[1] < 0.2 * w[2] and w[1] > 2.5 * max(w[0], 1e-30) and w[1] > (0.7 * model.radius) ** 2:
            side = pts @ v[:, 1] > 0
            halves = [side, ~side]
            if all(h.sum() >= 0.25 * len(pts) for h in halves):
                out = []
                for h in halves:
                    sub = np.zeros_like(comp)
                    sub[idx[0][h], idx[1][h], idx[2][h]] = True
                    out.extend(_split(sub, dist, grey, origin, level, model, spacing, vv, 1.0))
                return out
    # Still one piece: rods end to end (or a bent joint): cut along the axis.
    k = int(round((length + 2 * level * model.radius) / model.length))
    if model.length_known and k >= 2 and width <= 1.5 * model.max_width(level):
        c = np.array([z.mean(), y.mean(), x.mean()])
        s = (np.column_stack([z, y, x]) - c) @ axis
        edges = np.linspace(s.min(), s.max() + 1e-9, k + 1)
        part = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, k - 1)
        return [tuple(i[part == p] for i in idx) for p in range(k)]
    return [idx]


def _split_core(comp, dist, grey, origin, level, model, spacing, vv, rounds=2):
    """Split one joined core into rod markers regrown over the whole core.

    The pieces of :func:`_split` (cores at higher levels) are regrown over
    `comp` (so that each marker spans its rod's full length). A rod none of
    whose pieces survived would be swallowed by a neighbour's marker: the
    regrown voxels farther than ``FAR`` rod radii from their piece's axis line
    (or beyond a core length along it) are split again and become markers of
    their own, for up to `rounds` rounds.

    Returns
    -------
    grown : int32 ndarray on the crop, labels ``1..k``
    k : int
    """
    pieces = _split(comp, dist, grey, origin, level, model, spacing, vv)
    k = len(pieces)
    seeds = np.zeros(comp.shape, dtype=np.int32)
    if k <= 1:
        for piece in pieces:
            seeds[piece] = 1
        return seeds, k
    tol = model.core_radius(level) + model.voxel
    # A piece no level could split (still several rods wide) is left out: its
    # voxels, regrown from its neighbours, are far from their axes and are
    # split again below, away from the neighbours' cores.
    pieces = [p for p in pieces if _idx_shape(p, spacing)[1] <= MERGE_WIDTH * model.max_width(level)]
    k = len(pieces)
    for p, piece in enumerate(pieces):
        seeds[piece] = p + 1
    grown = flood(seeds, comp, dist)
    lc = model.core_length(level)
    for _ in range(rounds if model.length_known else 0):
        # The seam between two parallel rods side by side lies 1.35 a from
        # both axes; a swallowed rod's core at least 2.3 a from the swallower's.
        far = _unexplained(seeds, grown, k, spacing, FAR * model.radius, lc)
        if not far.any():
            break
        lab, n_far = ndimage.label(far, structure=FACES)
        extra = []
        for c in _long_pieces(lab, n_far, spacing, model.min_piece(level)):
            for e in _split(lab == c, dist, grey, origin, level, model, spacing, vv, cuts=False):
                e = _line_inliers(e, spacing, tol)
                # a rod's core, not the thin seam between two rods' shells
                if e[0].size >= 0.4 * model.core_voxels(level, vv) and \
                        _idx_shape(e, spacing)[0] >= model.min_piece(level):
                    extra.append(e)
        if not extra:
            break
        for e in extra:
            k += 1
            seeds[e] = k
        grown = flood(seeds, comp, dist)
    return grown, k


def _long_pieces(lab, k, spacing, min_length):
    """Labels (1-based) of the pieces at least `min_length` long (core length ``sqrt(12 l1)``)."""
    _, plen, _, _ = shape_stats(label_sums(lab, k, spacing=spacing))
    return np.flatnonzero(plen >= min_length) + 1


def _line_inliers(idx, spacing, tol, iterations=3):
    """The voxels of `idx` (index tuple) within `tol` of their robustly fitted axis line."""
    pts = np.column_stack([np.asarray(i, dtype=np.float64) * s for i, s in zip(idx, spacing)])
    keep = np.ones(len(pts), dtype=bool)
    for _ in range(iterations):
        if keep.sum() < 3:
            break
        c = pts[keep].mean(axis=0)
        _, v = np.linalg.eigh(np.cov(pts[keep].T, bias=True))
        rel = pts - c
        perp = np.linalg.norm(rel - np.outer(rel @ v[:, 2], v[:, 2]), axis=1)
        keep = perp <= tol
    return tuple(i[keep] for i in idx)


def _idx_shape(idx, spacing):
    """Core length ``sqrt(12 l1)`` and width ``sqrt(2 (l2 + l3))`` of crop voxels (index tuple)."""
    pts = np.column_stack([np.asarray(i, dtype=np.float64) * s for i, s in zip(idx, spacing)])
    if len(pts) < 2:
        return 0.0, 0.0
    w = np.maximum(np.linalg.eigvalsh(np.cov(pts.T, bias=True)), 0.0)
    return float(np.sqrt(12.0 * w[2])), float(np.sqrt(2.0 * (w[0] + w[1])))


def _unexplained(seeds, grown, k, spacing, radius, core_length):
    """Voxels of `grown` farther than `radius` from the axis line of their seed
    (from the seeds' moments), or beyond `core_length` along it from the seed's ends."""
    sp = np.asarray(spacing, dtype=np.float64)
    mom, _, _, axis = shape_stats(label_sums(seeds, k, spacing=spacing))
    kk, jj, ii = np.nonzero(grown)
    lab = grown[kk, jj, ii] - 1
    pts = (np.column_stack([kk, jj, ii]) + 0.5) * sp
    rel = pts - mom.centroid[lab]
    s = np.einsum("ij,ij->i", rel, axis[lab])
    perp = np.linalg.norm(rel - s[:, None] * axis[lab], axis=1)
    sk, sj, si = np.nonzero(seeds)
    slab = seeds[sk, sj, si] - 1
    ss = np.einsum("ij,ij->i", (np.column_stack([sk, sj, si]) + 0.5) * sp - mom.centroid[slab], axis[slab])
    lo = np.full(k, np.inf)
    hi = np.full(k, -np.inf)
    np.minimum.at(lo, slab, ss)
    np.maximum.at(hi, slab, ss)
    spare = np.maximum(core_length - (hi - lo), 0.0)
    beyond = (s < lo[lab] - spare[lab]) | (s > hi[lab] + spare[lab])
    far = np.zeros(grown.shape, dtype=bool)
    bad = (perp > radius) | beyond
    far[kk[bad], jj[bad], ii[bad]] = True
    return far


class _UnionFind:
    def __init__(self, n):
        self.parent = np.arange(n)

    def find(self, i):
        root = i
        while self.parent[root] != root:
            root = self.parent[root]
        while self.parent[i] != root:
            self.parent[i], i = root, self.parent[i]
        return root

    def roots(self):
        """The root of every element (pointer jumping, vectorised)."""
        r = self.parent.copy()
        while True:
            up = r[r]
            if np.array_equal(up, r):
                return r
            r = up


@dataclass
class RepairReport:
    """Counts of :func:`repair_markers`: cores in, debris removed, cores split (into pieces), merges, markers out."""

    cores: int = 0
    debris: int = 0
    split: int = 0
    pieces: int = 0
    merged: int = 0
    markers: int = 0
    notes: list = field(default_factory=list)

    def as_dict(self) -> dict:
        """The counts (every field but ``notes``)."""
        return {k: v for k, v in self.__dict__.items() if k != "notes"}


def repair_markers(markers: np.ndarray, n: int, distance: np.ndarray, model: RodModel, *,
                   spacing: tuple[float, float, float], level: float = CORE_LEVEL,
                   grey: Callable[[tuple[slice, ...]], np.ndarray] | None = None,
                   progress: Callable[[int, int], object] | None = None,
                   material: np.ndarray | None = None) -> tuple[np.ndarray, int, RepairReport]:
    """Debris out, joined cores split, collinear fragments merged.

    Parameters
    ----------
    markers : (nz, ny, nx) int32 ndarray
        Core labels ``1..n`` (modified in place and returned).
    n : int
        Number of cores.
    distance : (nz, ny, nx) float ndarray
        Distance to the background, mm.
    model : RodModel
        The rod's radius and length, mm.
    spacing : (dz, dy, dx)
        Voxel size, mm.
    level : float
        Core level the markers were made at.
    grey : callable, optional
        ``grey(slices) -> float32 crop``: grey values smoothed and scaled to
        0 (air) .. 1 (rod) on a crop, for splitting where distance levels fail.
    progress : callable, optional
        Called as ``progress(done, total)``: one step per joined core split,
        and one for the merging of fragments (``done == total`` at the end).
    material : (nz, ny, nx) bool ndarray, optional
        Rod material (the binary the markers are flooded over): the gap
        between two pieces of a fibre joined end to end must lie in it (else
        in the cores, ``distance > 0.4 radius``).

    Returns
    -------
    markers : (nz, ny, nx) int32 ndarray
        Labels ``1..m`` (`markers` itself when it is C-contiguous int32).
    m : int
        Number of markers.
    report : RepairReport
        The counts.
    """
    rep = RepairReport(cores=n)
    vv = float(np.prod(spacing))
    sums = label_sums(markers, n, spacing=spacing)
    _, length, width, _ = shape_stats(sums)
    count = sums[:, 0]
    debris = count < 0.08 * model.core_voxels(level, vv)
    rep.debris = int(debris.sum())
    too_long = (length > model.longer * model.core_length(level)) if model.length_known else np.zeros(n, bool)
    joined = ~debris & ((width > model.max_width(level)) | too_long)
    lut = np.arange(n + 1, dtype=np.int32)
    lut[1:][debris] = 0
    next_label = n + 1
    steps = int(joined.sum()) + 1
    if joined.any():
        objects = ndimage.find_objects(markers, max_label=n)
        for step, i in enumerate(np.flatnonzero(joined)):
            if progress is not None:
                progress(step, steps)
            sl = objects[i]
            if sl is None:
                continue
            # one voxel of margin so that the crop's distance is the full one
            sl = _grow(sl)
            crop = markers[sl]
            comp = crop == i + 1
            origin = tuple(s.start for s in sl)
            g = None if grey is None else grey(sl)
            grown, k = _split_core(comp, np.asarray(distance[sl]), g, origin, level, model, spacing, vv)
            if k <= 1:
                continue
            rep.split += 1
            rep.pieces += k
            crop[comp] = 0
            crop[grown > 0] = grown[grown > 0] + (next_label - 1)
            next_label += k
        if next_label > n + 1:
            lut = np.concatenate([lut, np.arange(n + 1, next_label, dtype=np.int32)])
            sums = label_sums(markers, next_label - 1, spacing=spacing)
    total = next_label - 1
    sums[np.flatnonzero(debris)] = 0
    if progress is not None:
        progress(steps - 1, steps)
    merged_lut = _merge_fragments(total, sums, distance, model, spacing, level, rep, material)
    # one pass over the volume for both lookups (debris out, merges)
    in_place = markers.dtype == np.int32 and markers.flags.c_contiguous
    markers = relabel(markers, merged_lut[lut], out=markers if in_place else None)
    rep.markers = int(merged_lut.max())
    if progress is not None:
        progress(steps, steps)
    return markers, rep.markers, rep


def _merge_fragments(total, sums, distance, model, spacing, level, rep, material=None):
    """Lookup table old label -> new consecutive label, after merging fragments.

    The candidate pairs (a short core and any core within ``0.75 L``) come from
    a k-d tree and are tested all at once (:func:`_fragment_pairs`); only the
    few that pass are merged one by one, narrowest union first. With rods
    longer than the view (an infinite length) no core is short of a rod:
    pieces of one fibre end to end are joined instead (:func:`_join_ends`).
    """
    sums = np.array(sums[:total], dtype=np.float64)
    alive = sums[:, 0] > 0
    lut = np.zeros(total + 1, dtype=np.int32)
    if not alive.any():
        return lut
    mom, length, width, axis = shape_stats(np.where(alive[:, None], sums, 1.0))
    lc = model.core_length(level)
    short = alive & (length < 0.8 * lc) & model.length_known
    uf = _UnionFind(total)
    if short.any() and alive.sum() > 1:
        max_len, max_wid = 1.15 * lc, MERGE_WIDTH * model.max_width(level)
        group = sums.copy()
        for i, j in _fragment_pairs(sums, mom.centroid, alive, short, 0.75 * model.length, max_len, max_wid):
            ri, rj = uf.find(i), uf.find(j)
            if ri == rj:
                continue
            s = group[ri] + group[rj]
            _, ln, wd, _ = shape_stats(s[None])
            if ln[0] > max_len or wd[0] > max_wid:
                continue
            if not _joined_through_material(mom.centroid[i], mom.centroid[j], distance, spacing, model):
                continue
            uf.parent[rj] = ri
            group[ri] = s
            rep.merged += 1
    if not math.isfinite(model.length) and alive.sum() > 1:
        _join_ends(sums, mom.centroid, length, axis, alive, distance, spacing, model, level, uf, rep, material)
    roots = uf.roots()
    keep_roots = np.unique(roots[alive])
    new_id = np.zeros(total, dtype=np.int32)
    new_id[keep_roots] = np.arange(1, keep_roots.size + 1, dtype=np.int32)
    lut[1:] = np.where(alive, new_id[roots], 0)
    return lut


def _join_ends(sums, centroid, length, axis, alive, distance, spacing, model, level, uf, rep, material=None):
    """Join (in `uf`) the pieces of one fibre's marker that lie end to end on one axis.

    With rods longer than the view no length bounds a union: two pieces are
    one fibre's when an end of each (centroid +- half the core length along
    its axis) lies within ``END_GAP`` core radii plus a voxel of the other's,
    their axes agree within ``END_ANGLE`` degrees, each end lies on the other
    piece's axis line (within ``END_OFFSET`` core radii plus a voxel: a
    neighbour side by side or staggered is a fibre's width off it), their union is no wider
    than ``MERGE_WIDTH`` single cores, and the straight gap between the two
    ends is rod material (`material`, else the cores). Narrowest union first.
    """
    ids = np.flatnonzero(alive)
    half = 0.5 * length[ids, None] * axis[ids]
    ends = np.concatenate([centroid[ids] + half, centroid[ids] - half])
    owner = np.concatenate([ids, ids])
    pairs = cKDTree(ends).query_pairs(END_GAP * model.radius + model.voxel, output_type="ndarray")
    pairs = pairs[owner[pairs[:, 0]] != owner[pairs[:, 1]]]
    if not len(pairs):
        return
    a, b = owner[pairs[:, 0]], owner[pairs[:, 1]]
    ea, eb = ends[pairs[:, 0]], ends[pairs[:, 1]]
    tol = END_OFFSET * (model.core_radius(level) + model.voxel)
    on_axis = np.ones(len(pairs), dtype=bool)
    for i, e in ((a, eb), (b, ea)):
        rel = e - centroid[i]
        s = np.einsum("ij,ij->i", rel, axis[i])
        on_axis &= np.linalg.norm(rel - s[:, None] * axis[i], axis=1) <= tol
    max_wid = MERGE_WIDTH * model.max_width(level)
    _, _, wd, _ = shape_stats(sums[a] + sums[b])
    cos = np.abs(np.einsum("ij,ij->i", axis[a], axis[b]))
    ok = np.flatnonzero(on_axis & (cos >= math.cos(math.radians(END_ANGLE))) & (wd <= max_wid))
    group = sums.copy()
    for k in ok[np.argsort(wd[ok], kind="stable")]:
        ri, rj = uf.find(a[k]), uf.find(b[k])
        if ri == rj:
            continue
        s = group[ri] + group[rj]
        if shape_stats(s[None])[2][0] > max_wid:
            continue
        if material is not None:
            if not _line_in(material, ea[k], eb[k], spacing):
                continue
        elif not _joined_through_material(ea[k], eb[k], distance, spacing, model):
            continue
        uf.parent[rj] = ri
        group[ri] = s
        rep.merged += 1


def _line_in(mask, c0, c1, spacing):
    """True if every voxel on the straight line between two points (mm) is in `mask`."""
    sp = np.asarray(spacing)
    n = int(np.ceil(np.linalg.norm((c1 - c0) / sp))) + 2
    pts = c0[None] + np.linspace(0.0, 1.0, n)[:, None] * (c1 - c0)[None]
    idx = np.clip(np.floor(pts / sp).astype(int), 0, np.array(mask.shape) - 1)
    return bool(mask[idx[:, 0], idx[:, 1], idx[:, 2]].all())


#: Candidate pairs of fragments tested at once (bounds the memory of the test).
PAIR_BATCH = 200_000


def _fragment_pairs(sums, centroid, alive, short, reach, max_len, max_wid):
    """Pairs ``(i, j)``, ``i < j``, of a short core and a core within `reach` whose union is one rod's core.

    The union of the two cores' moment sums must be no longer than `max_len`
    and no wider than `max_wid`; the pairs come sorted by that width (then by
    ``i``, ``j``), the order in which they are merged. Near-linear: the pairs
    are the k-d tree neighbours of the short cores, tested in batches.
    """
    ids = np.flatnonzero(alive)
    sid = np.flatnonzero(short)
    near = cKDTree(centroid[sid]).sparse_distance_matrix(cKDTree(centroid[ids]), reach, output_type="ndarray")
    a, b = sid[near["i"]], ids[near["j"]]
    pairs = np.unique(np.column_stack([np.minimum(a, b), np.maximum(a, b)])[a != b], axis=0)
    keep, widths = [], []
    for k in range(0, len(pairs), PAIR_BATCH):
        p = pairs[k:k + PAIR_BATCH]
        _, ln, wd, _ = shape_stats(sums[p[:, 0]] + sums[p[:, 1]])
        ok = (ln <= max_len) & (wd <= max_wid)
        keep.append(p[ok])
        widths.append(wd[ok])
    if not keep:
        return np.zeros((0, 2), dtype=np.int64)
    p, w = np.concatenate(keep), np.concatenate(widths)
    return p[np.lexsort((p[:, 1], p[:, 0], w))]


def _joined_through_material(c0, c1, distance, spacing, model):
    """True if the straight line between two centroids stays deep inside rod material."""
    sp = np.asarray(spacing)
    n = int(np.ceil(np.linalg.norm((c1 - c0) / sp))) + 2
    t = np.linspace(0.0, 1.0, n)
    pts = c0[None] + t[:, None] * (c1 - c0)[None]
    idx = np.floor(pts / sp).astype(int)
    idx = np.clip(idx, 0, np.array(distance.shape) - 1)
    d = distance[idx[:, 0], idx[:, 1], idx[:, 2]]
    return bool(d.min() > 0.4 * model.radius)


def absorb_fragments(labels: np.ndarray, geo: RodGeometry, model: RodModel, *,
                     spacing: tuple[float, float, float]) -> tuple[np.ndarray, int, int, np.ndarray]:
    """Merge flooded fragments of one rod: labels much shorter than a rod,
    filling less than half of one (a sliver split off lengthwise), or thinner
    than :data:`THIN_DIAMETER` of the labels' median (a lengthwise half) join
    the touching label they continue.

    A fragment joins the touching neighbour (itself a fragment or not) whose
    axis line (of the longer of the two) passes within one radius of the other's
    centre and with which it spans at most 1.15 L along that axis; the closest
    such neighbour wins, the smallest fragments go first. A sliver filling less
    than ``SLIVER_FILL`` of its cylinder (``SLIVER_FILL_CUT`` when cut by the
    volume's faces) joins the label it shares most faces with, unless the two
    hold more than ``OVERFULL`` times a typical label's voxels. ``geo`` is the
    :class:`~.geometry.RodGeometry` of `labels` (image order, mm).

    Parameters
    ----------
    labels : (nz, ny, nx) int32 ndarray
        Flooded labels ``1..n``.
    geo : RodGeometry
        Their geometry (image order, mm).
    model : RodModel
        The rod's radius and length, mm.
    spacing : (dz, dy, dx)
        Voxel size, mm.

    Returns
    -------
    labels : (nz, ny, nx) int32 ndarray
        Relabelled ``1..m`` (`labels` itself when nothing merged).
    m : int
        Number of labels.
    merged : int
        Fragments merged.
    mapping : (n + 1,) int32 ndarray
        Old label -> new label (0 -> 0).
    """
    n = len(geo.length)
    identity = np.arange(n + 1, dtype=np.int32)
    present = geo.n_voxels > 0
    thin = np.zeros(n, dtype=bool)
    if present.any():
        thin = present & ~geo.edge & (geo.diameter < THIN_DIAMETER * float(np.median(geo.diameter[present])))
    frag = present & ((geo.length < 0.7 * model.length) | (geo.fill < 0.5) | thin)
    short = np.flatnonzero(frag)
    if short.size == 0:
        return labels, n, 0, identity
    short = short[np.argsort(geo.n_voxels[short], kind="stable")]
    objects = ndimage.find_objects(labels, max_label=n)
    # moment sums: a union as long and as thin as a typical label is one rod
    sums = label_sums(labels, n, spacing=spacing)
    _, slen, swid, _ = shape_stats(np.where(present[:, None], sums, 1.0))
    typ_len, typ_wid = float(np.median(slen[present])), float(np.median(swid[present]))
    typ_count = float(np.median(sums[present & ~frag, 0])) if (present & ~frag).any() else math.inf
    group = sums.copy()
    uf = _UnionFind(n)
    # span of each group along its root's axis, from centres +- half lengths
    lo = -0.5 * np.nan_to_num(geo.length)
    hi = -lo
    merged = 0
    for i in short:
        sl = objects[i]
        if sl is None:
            continue
        cand, contact = touching_labels(labels, sl, i + 1)[3:]
        cand = cand - 1
        ri = uf.find(i)
        best, best_d, best_span = -1, np.inf, None
        for j in cand:
            rj = uf.find(j)
            if rj == ri or not present[j]:
                continue
            # measure along the root of the longer group
            root, other = (rj, ri) if hi[rj] - lo[rj] >= hi[ri] - lo[ri] else (ri, rj)
            ax = geo.axis[root]
            d = geo.center[other] - geo.center[root]
            s = float(d @ ax)
            perp = float(np.linalg.norm(d - s * ax))
            cos = abs(float(geo.axis[other] @ ax))
            half = 0.5 * (hi[other] - lo[other])
            mid = s + 0.5 * (hi[other] + lo[other])
            span = (min(lo[root], mid - half * cos), max(hi[root], mid + half * cos))
            fits = perp < model.radius and span[1] - span[0] <= 1.15 * model.length
            if not fits and cos > 0.97 and not (geo.edge[root] or geo.edge[other]):
                # a sliver split off lengthwise: the union has one rod's shape
                # (two parallel rods side by side are 1.7 times as wide)
                _, ul, uw, _ = shape_stats((group[root] + group[other])[None])
                fits = ul[0] <= 1.1 * typ_len and uw[0] <= 1.3 * typ_wid
                perp = perp + model.radius
            if fits and perp < best_d:
                best, best_d, best_span = (root, other), perp, span
        if best_span is None and geo.fill[i] < (SLIVER_FILL_CUT if geo.edge[i] else SLIVER_FILL) and cand.size:
            # a thin sliver of a rod (no rod fills so little of its own cylinder)
            # joins the label it shares the most faces with
            j = int(cand[np.argmax(contact)])
            rj = uf.find(j)
            # ... unless the two hold more than a rod's material: half a rod flooded lengthwise along its
            # neighbour (at a blur of 2 voxels: 0.45 of its cylinder, the union 1.9 rods' volume)
            if rj != ri and group[ri, 0] + group[rj, 0] <= OVERFULL * typ_count:
                best, best_span = (rj, ri), (lo[rj], hi[rj])
        if best_span is not None:
            root, other = best
            uf.parent[other] = root
            lo[root], hi[root] = best_span
            group[root] += group[other]
            merged += 1
    if not merged:
        return labels, n, 0, identity
    roots = uf.roots()
    keep = np.unique(roots)
    new = np.zeros(n, dtype=np.int32)
    new[keep] = np.arange(1, keep.size + 1, dtype=np.int32)
    mapping = np.concatenate([[0], new[roots]]).astype(np.int32)
    return relabel(labels, mapping), int(keep.size), merged, mapping


def split_overfull(labels: np.ndarray, geo: RodGeometry, distance: np.ndarray, model: RodModel, *,
                   spacing: tuple[float, float, float], level: float = CORE_LEVEL,
                   grey: Callable[[tuple[slice, ...]], np.ndarray] | None = None
                   ) -> tuple[np.ndarray | None, int, int]:
    """Markers for a second flood, with the cores of labels holding several rods split.

    A flooded label filling more than :data:`OVERFULL` rods' volume (``geo.fill``) or longer
    than 1.3 L holds rods whose pieces did not survive the split of their
    joined core; alone in its bounding box, its core splits cleanly
    (:func:`_split_core`). Every other label keeps its core as its marker.

    Parameters
    ----------
    labels : (nz, ny, nx) int32 ndarray
        Flooded labels ``1..n``.
    geo : RodGeometry
        Their geometry (image order, mm).
    distance, model, spacing, level, grey
        As for :func:`repair_markers`.

    Returns
    -------
    markers : int32 ndarray or None
        Labels ``1..m`` of the rod cores; None when no label is split.
    m : int
        Number of markers (`n` when None).
    split : int
        Labels split.
    """
    n = len(geo.length)
    bad = (geo.n_voxels > 0) & ((geo.fill > OVERFULL) | (model.length_known & (geo.length > model.longer * model.length)))
    if not bad.any():
        return None, n, 0
    vv = float(np.prod(spacing))
    markers = np.where(distance > level * model.radius, labels, 0).astype(np.int32)
    objects = ndimage.find_objects(labels, max_label=n)
    next_label, split = n + 1, 0
    for i in np.flatnonzero(bad):
        if objects[i] is None:
            continue
        sl = _grow(objects[i])
        crop = markers[sl]
        comp = crop == i + 1
        grown, k = _split_core(comp, np.asarray(distance[sl]), None if grey is None else grey(sl),
                               tuple(s.start for s in sl), level, model, spacing, vv)
        if k <= 1:
            continue
        crop[comp] = 0
        crop[grown > 0] = grown[grown > 0] + (next_label - 1)
        next_label += k
        split += 1
    if not split:
        return None, n, 0
    # renumber consecutively
    present = np.zeros(next_label, dtype=bool)
    present[np.unique(markers)] = True
    present[0] = False
    lut = np.zeros(next_label, dtype=np.int32)
    lut[present] = np.arange(1, int(present.sum()) + 1, dtype=np.int32)
    return lut[markers], int(present.sum()), split
