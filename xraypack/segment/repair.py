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
   faces flush); the pieces are regrown over the whole original core;
3. **merge** collinear, adjacent fragments whose union is no longer than one
   rod's core, joined through rod material;

then the repaired markers are flooded (:func:`.flood.flood`) and
:func:`absorb_fragments` joins flooded fragments to the rod they continue.
Only the few cores that fail the check are looked at one by one (in their
bounding box); the checks themselves are vectorised over all cores.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from .flood import flood
from .geometry import label_sums, moments_from_sums
from .markers import CORE_LEVEL, _FACES
from .relabel import relabel

__all__ = ["RodModel", "repair_markers"]

#: Core levels tried, in turn, when splitting a joined core.
SPLIT_LEVELS = (0.68, 0.76, 0.84)
#: Grey levels (fraction of the air-to-rod contrast) tried next.
GREY_LEVELS = (0.8, 0.85, 0.9, 0.94)
#: Smoothing (voxels) of the grey values used for splitting.
GREY_SMOOTH = 1.2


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
        radii long, and long cores are not cut along their axis.
    """

    radius: float
    length: float
    voxel: float
    length_known: bool = True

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
        rc = max(self.core_radius(level), 0.5 * self.voxel)
        return np.pi * rc * rc * self.core_length(level) / voxel_volume


def _grow(sl):
    """A bounding box one voxel larger on every side (clipped below at 0; slicing clips above)."""
    return tuple(slice(max(q.start - 1, 0), q.stop + 1) for q in sl)


def _shape_stats(sums):
    """Core length ``sqrt(12 l1)`` and width ``sqrt(2 (l2 + l3))`` and axis per row."""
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


def _pieces(lab, k, spacing, min_length):
    """Labels of the pieces at least `min_length` long (core length ``sqrt(12 l1)``)."""
    _, plen, _, _ = _shape_stats(label_sums(lab, k, spacing=spacing))
    return np.flatnonzero(plen >= min_length)


def _recurse(lab, big, dist, grey, origin, lv, model, spacing, vv, grey_level):
    out = []
    objects = ndimage.find_objects(lab)
    for b in big:
        sl = _grow(objects[b])
        off = [q.start for q in sl]
        sub_origin = tuple(o + q for o, q in zip(origin, off))
        g = None if grey is None else grey[sl]
        for idx in _split(lab[sl] == b + 1, dist[sl], g, sub_origin, lv, model, spacing, vv, grey_level):
            out.append(tuple(i + q for i, q in zip(idx, off)))
    return out


def _split(comp, dist, grey, origin, level, model, spacing, vv, grey_level=0.0):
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
    _, length, width, axis = _shape_stats(sums[None])
    length, width, axis = float(length[0]), float(width[0]), axis[0]
    too_long = model.length_known and length > 1.3 * model.core_length(level)
    if width <= model.max_width(level) and not too_long:
        return [np.nonzero(comp)]
    if grey is not None:
        for gl in GREY_LEVELS:
            if gl <= grey_level:
                continue
            lab, k = ndimage.label(comp & (grey > gl), structure=_FACES)
            if k < 2:
                continue
            big = _pieces(lab, k, spacing, model.min_piece(level))
            if big.size >= 2:
                return _recurse(lab, big, dist, grey, origin, level, model, spacing, vv, gl)
    if True:
        for lv in SPLIT_LEVELS:
            if lv <= level:
                continue
            lab, k = ndimage.label(comp & (dist > lv * model.radius), structure=_FACES)
            if k < 2:
                continue
            # Pieces long enough to be a rod's core at this level; crumbs are left to the flood.
            big = _pieces(lab, k, spacing, model.min_piece(lv))
            if big.size >= 2:
                return _recurse(lab, big, dist, grey, origin, lv, model, spacing, vv, grey_level)
    idx = np.nonzero(comp)
    # Still one piece, a flat ribbon (two parallel rods side by side whose
    # contact the blur filled): cut it lengthwise, across its second axis.
    if width > model.max_width(level):
        pts = np.column_stack([z, y, x])
        pts = pts - pts.mean(axis=0)
        w, v = np.linalg.eigh(pts.T @ pts / len(pts))
        if w[1] < 0.2 * w[2] and w[1] > 2.5 * max(w[0], 1e-30):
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


@dataclass
class RepairReport:
    cores: int = 0
    debris: int = 0
    split: int = 0
    pieces: int = 0
    merged: int = 0
    markers: int = 0
    notes: list = field(default_factory=list)

    def as_dict(self):
        return {k: v for k, v in self.__dict__.items() if k != "notes"}


def repair_markers(markers, n, distance, model: RodModel, *, spacing, level: float = CORE_LEVEL,
                   grey=None):
    """Debris out, joined cores split, collinear fragments merged.

    Parameters
    ----------
    markers : (nz, ny, nx) int32 ndarray
        Core labels ``1..n`` (modified in place and returned).
    n : int
    distance : (nz, ny, nx) float ndarray
        Distance to the background, mm.
    model : RodModel
    spacing : (dz, dy, dx) mm
    level : float
        Core level the markers were made at.
    grey : callable, optional
        ``grey(slices) -> float32 crop``: grey values smoothed and scaled to
        0 (air) .. 1 (rod) on a crop, for splitting where distance levels fail.

    Returns
    -------
    markers : int32 ndarray, labels ``1..m``
    m : int
    report : RepairReport
    """
    rep = RepairReport(cores=n)
    vv = float(np.prod(spacing))
    sums = label_sums(markers, n, spacing=spacing)
    _, length, width, _ = _shape_stats(sums)
    count = sums[:, 0]
    debris = count < 0.08 * model.core_voxels(level, vv)
    rep.debris = int(debris.sum())
    too_long = (length > 1.3 * model.core_length(level)) if model.length_known else np.zeros(n, bool)
    joined = ~debris & ((width > model.max_width(level)) | too_long)
    lut = np.arange(n + 1, dtype=np.int32)
    lut[1:][debris] = 0
    next_label = n + 1
    if joined.any():
        objects = ndimage.find_objects(markers, max_label=n)
        for i in np.flatnonzero(joined):
            sl = objects[i]
            if sl is None:
                continue
            # one voxel of margin so that the crop's distance is the full one
            sl = _grow(sl)
            crop = markers[sl]
            comp = crop == i + 1
            origin = tuple(s.start for s in sl)
            g = None if grey is None else grey(sl)
            pieces = _split(comp, np.asarray(distance[sl]), g, origin, level, model, spacing, vv)
            if len(pieces) <= 1:
                continue
            rep.split += 1
            rep.pieces += len(pieces)
            # The pieces (cores at a higher level) are regrown over the whole
            # original core, so that each marker spans its rod's full length.
            seeds = np.zeros(comp.shape, dtype=np.int32)
            for p, piece in enumerate(pieces):
                seeds[piece] = p + 1
            grown = flood(seeds, comp, np.asarray(distance[sl]))
            crop[comp] = 0
            crop[grown > 0] = grown[grown > 0] + (next_label - 1)
            next_label += len(pieces)
        if next_label > n + 1:
            lut = np.concatenate([lut, np.arange(n + 1, next_label, dtype=np.int32)])
            sums = label_sums(markers, next_label - 1, spacing=spacing)
    total = next_label - 1
    sums[np.flatnonzero(debris)] = 0
    merged_lut = _merge_fragments(total, sums, distance, model, spacing, level, rep)
    # one pass over the volume for both lookups (debris out, merges)
    in_place = markers.dtype == np.int32 and markers.flags.c_contiguous
    markers = relabel(markers, merged_lut[lut], out=markers if in_place else None)
    rep.markers = int(merged_lut.max())
    return markers, rep.markers, rep


def _merge_fragments(total, sums, distance, model, spacing, level, rep):
    """Lookup table old label -> new consecutive label, after merging fragments."""
    sums = np.array(sums[:total], dtype=np.float64)
    alive = sums[:, 0] > 0
    lut = np.zeros(total + 1, dtype=np.int32)
    if not alive.any():
        return lut
    mom, length, width, axis = _shape_stats(np.where(alive[:, None], sums, 1.0))
    lc = model.core_length(level)
    short = alive & (length < 0.8 * lc) & model.length_known
    uf = _UnionFind(total)
    if short.any() and alive.sum() > 1:
        ids = np.flatnonzero(alive)
        tree = cKDTree(mom.centroid[ids])
        pairs = tree.query_pairs(r=0.75 * model.length, output_type="ndarray")
        pairs = ids[pairs] if len(pairs) else np.zeros((0, 2), dtype=int)
        pairs = pairs[short[pairs[:, 0]] | short[pairs[:, 1]]]
        cand = []
        for i, j in pairs:
            s = sums[i] + sums[j]
            _, ln, wd, _ = _shape_stats(s[None])
            if ln[0] <= 1.15 * lc and wd[0] <= model.max_width(level):
                cand.append((wd[0], i, j))
        cand.sort()
        group = {i: sums[i].copy() for i in ids}
        for _, i, j in cand:
            ri, rj = uf.find(i), uf.find(j)
            if ri == rj:
                continue
            s = group[ri] + group[rj]
            _, ln, wd, _ = _shape_stats(s[None])
            if ln[0] > 1.15 * lc or wd[0] > model.max_width(level):
                continue
            if not _joined_through_material(mom.centroid[i], mom.centroid[j], distance, spacing, model):
                continue
            uf.parent[rj] = ri
            group[ri] = s
            rep.merged += 1
    roots = np.array([uf.find(i) for i in range(total)])
    keep_roots = np.unique(roots[alive])
    new_id = np.zeros(total, dtype=np.int32)
    new_id[keep_roots] = np.arange(1, keep_roots.size + 1, dtype=np.int32)
    lut[1:] = np.where(alive, new_id[roots], 0)
    return lut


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


def absorb_fragments(labels, geo, model: RodModel, *, spacing):
    """Merge each flooded label much shorter than a rod into the touching rod it continues.

    A fragment (length below half a rod) joins the
    neighbour it touches whose axis line passes within one radius of the
    fragment's centre and whose length with the fragment stays within 1.15 L.
    ``geo`` is the :class:`~.geometry.RodGeometry` of `labels` (image order, mm).

    Returns
    -------
    labels : int32 ndarray (relabelled ``1..m``), m : int, merged : int
    mapping : int32 ndarray, old label -> new label (0 -> 0)
    """
    n = len(geo.length)
    identity = np.arange(n + 1, dtype=np.int32)
    short = np.flatnonzero((geo.length < 0.5 * model.length) & (geo.n_voxels > 0))
    if short.size == 0:
        return labels, n, 0, identity
    objects = ndimage.find_objects(labels, max_label=n)
    target = np.arange(n + 1, dtype=np.int32)
    merged = 0
    sp = np.asarray(spacing)
    for i in short:
        sl = objects[i]
        if sl is None:
            continue
        sl = _grow(sl)
        crop = labels[sl]
        me = crop == i + 1
        shell = ndimage.binary_dilation(me, structure=_FACES) & ~me
        cand = np.unique(crop[shell])
        cand = cand[(cand > 0) & (cand != i + 1)] - 1
        best, best_d = -1, np.inf
        for j in cand:
            if j in short:
                continue
            d = geo.center[i] - geo.center[j]
            s = float(d @ geo.axis[j])
            perp = float(np.linalg.norm(d - s * geo.axis[j]))
            reach = abs(s) + 0.5 * geo.length[i] + 0.5 * geo.length[j]
            if perp < model.radius and reach <= 1.15 * model.length and perp < best_d:
                best, best_d = j, perp
        if best >= 0:
            target[i + 1] = best + 1
            merged += 1
    if not merged:
        return labels, n, 0, identity
    # follow chains, then renumber consecutively
    for _ in range(3):
        target = target[target]
    keep = np.unique(target[1:])
    new = np.zeros(n + 1, dtype=np.int32)
    new[keep] = np.arange(1, keep.size + 1, dtype=np.int32)
    mapping = new[target]
    return relabel(labels, mapping), int(keep.size), merged, mapping
