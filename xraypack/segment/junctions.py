"""Labels flooded across a junction: a piece of one rod's end and of another's side in one label.

Where the end of one rod meets the side of another, the flood can give the
voxels on both sides of the contact to one label. That label is shaped like
no rod (its voxels lie far off its own cylinder's surface: a large
:attr:`.geometry.RodGeometry.residual`), and the two rods it took from come
out short and light, their material listed with it (at 8 voxels per D and
CNR 3: rods 6 mm short of 25.6 and 30 % light, one rod listed twice).

Each voxel of such a label goes back to a touching short label whose rod it
continues: it lies within that label's radius of its axis line and within
one rod length of either of its ends. What no short neighbour
claims stays; a remnant then joins as a fragment
(:func:`.repair.absorb_fragments`). Below
:data:`~.repair.MIN_VOXELS_PER_DIAMETER` nothing is given back: whole rods'
labels lie as far off their cylinders there.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from .geometry import RodGeometry
from .relabel import relabel
from .repair import MIN_VOXELS_PER_DIAMETER, OVERFULL, RodModel, touching_labels

__all__ = ["return_junction_voxels", "JUNCTION_RESIDUAL", "JUNCTION_ROUNDS", "SHORT"]

#: Residual (RMS distance from the label's cylinder surface over its radius) above which a label is shaped like no
#: rod. Whole rods: 0.005-0.02 (medians at blur 0.8-2 voxels), the 99th percentile 0.18-0.38 (rods cut by a face,
#: bent or joined).
JUNCTION_RESIDUAL = 0.3
#: A neighbour shorter than this share of the rod length may continue into a junction label.
SHORT = 0.9
#: Rounds of the return (a junction whose neighbour was a junction itself is seen in the next).
JUNCTION_ROUNDS = 2
#: Voxels beyond a neighbour's radius (in voxels) that still count as on its axis line.
RADIUS_TOL = 0.5


def return_junction_voxels(labels: np.ndarray, geo: RodGeometry, model: RodModel, *,
                           spacing: tuple[float, float, float]) -> tuple[np.ndarray, int, int, np.ndarray]:
    """Give the voxels of labels flooded across a junction back to the short rods they continue.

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
        Relabelled ``1..m`` (`labels` itself, unchanged, when nothing moved).
    m : int
        Number of labels (labels emptied are dropped).
    moved : int
        Voxels given back.
    mapping : (n + 1,) int32 ndarray
        Old label -> new label (0 for labels emptied).
    """
    n = len(geo.length)
    identity = np.arange(n + 1, dtype=np.int32)
    L = float(model.length)
    if not (model.length_known and math.isfinite(L) and L > 0) or n < 2:
        return labels, n, 0, identity
    present = geo.n_voxels > 0
    if not present.any() or float(np.median(geo.diameter[present])) < MIN_VOXELS_PER_DIAMETER * float(np.max(spacing)):
        # coarser, whole rods' labels lie off their cylinders as far as a junction's (residuals 0.4-0.7 at 5 voxels
        # per D) and a neighbour's axis line takes the end of a rod lying across it
        return labels, n, 0, identity
    spread = model.spread if math.isfinite(model.spread) else 0.0
    short_len = min(SHORT, 1.0 - 3.0 * spread) * L
    straight = np.ones(n, bool) if geo.bend is None else ~(geo.bend > 0)
    # several whole rods in one label are split_overfull's (or, where it failed, no junction's)
    bad = present & ~geo.edge & (geo.residual > JUNCTION_RESIDUAL) & (geo.fill <= OVERFULL)
    short = present & straight & ~geo.edge & (geo.residual <= JUNCTION_RESIDUAL) & (geo.length < short_len)
    if not bad.any() or not short.any():
        return labels, n, 0, identity
    sp = np.asarray(spacing, dtype=np.float64)
    tol = RADIUS_TOL * float(sp.max())
    objects = ndimage.find_objects(labels, max_label=n)
    count = geo.n_voxels.astype(np.int64)   # kept up to date: the emptied labels without a pass over the slab
    moved = 0
    for i in np.flatnonzero(bad):
        sl = objects[i]
        if sl is None:
            continue
        sl, crop, me, cand, _ = touching_labels(labels, sl, i + 1)
        cand = [int(j) - 1 for j in cand if short[int(j) - 1]]
        if not cand:
            continue
        idx = np.nonzero(me)
        pos = (np.stack(idx, axis=1) + np.array([s.start for s in sl]) + 0.5) * sp
        best = np.full(len(pos), np.inf)
        owner = np.full(len(pos), -1)
        for j in cand:
            u, c = geo.axis[j], geo.center[j]
            half, a = 0.5 * float(geo.length[j]), 0.5 * float(geo.diameter[j])
            d = pos - c
            s = d @ u
            rho = np.linalg.norm(d - s[:, None] * u, axis=1)
            # on its axis line, within one rod length of either end
            ok = (np.abs(s) <= L - half) & (rho <= a + tol) & (rho / a < best)
            best[ok], owner[ok] = rho[ok] / a, j
        took = owner >= 0
        if not took.any():
            continue
        crop[tuple(q[took] for q in idx)] = owner[took] + 1
        moved += int(took.sum())
        count[i] -= int(took.sum())
        np.add.at(count, owner[took], 1)
    if not moved:
        return labels, n, 0, identity
    kept = np.concatenate([[False], count > 0])
    mapping = np.zeros(n + 1, dtype=np.int32)
    mapping[kept] = np.arange(1, int(kept.sum()) + 1, dtype=np.int32)
    if kept[1:].all():
        return labels, n, moved, identity
    return relabel(labels, mapping), int(kept.sum()), moved, mapping
