"""Rod geometry of the slabs -> the rod table, its quality flags and its summary."""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from ..rodtable import RodTable, canonical_axes
from .geometry import arc_length, max_sagitta
from .hintcheck import OUTSIDE_SHARE, percent
from .markers import relative_spread
from .material import diameter_from_volume
from .survey import FIELD_OF_VIEW

if TYPE_CHECKING:
    from .container import Container
    from .geometry import RodGeometry

__all__ = ["QUALITY_FLAGS", "to_table", "frame_meta", "apply_nominal", "summarise", "size_tolerances"]

#: Bits of the per-rod ``quality`` column (0 = a whole rod fitting the model).
QUALITY_FLAGS = {"edge": 1, "short": 2, "long": 4, "diameter": 8, "fill": 16, "merged": 32}
#: Length, over the rod model's, above which a label cut by a face of the volume holds more than one rod.
MERGED_LENGTH = 1.3
#: The ``short``/``long`` flags' bounds on a rod's length over the median, and the ``diameter`` flag's relative
#: difference, for rods of one size; a wider spread of the scan's rods widens them (:func:`size_tolerances`).
SHORT, LONG, DIAMETER_TOL = 0.8, 1.2, 0.15
#: Robust standard deviations of the rods' spread of sizes the flags' bounds keep clear of.
SPREAD_SIGMAS = 3.0
#: Fewest whole rods the spread is measured on (else the one-size bounds).
MIN_SPREAD_RODS = 20


def size_tolerances(length: np.ndarray, diameter: np.ndarray, whole: np.ndarray) -> dict:
    """The quality flags' bounds, learned from the spread of the rods' sizes.

    The spread is the robust relative standard deviation
    (:func:`.markers.relative_spread`) of the lengths and diameters
    of the rods not cut by the volume's faces: manufactured or hand-cut rods
    spread by a few to tens of per cent, and a rod within
    :data:`SPREAD_SIGMAS` of it is not flagged. Broken and joined rods (half
    and twice a length) lie beyond that unless the rods themselves spread as
    far; the one-size bounds :data:`SHORT`, :data:`LONG`,
    :data:`DIAMETER_TOL` are never narrowed.

    Parameters
    ----------
    length, diameter : (n,) ndarray
        The labels' sizes, mm.
    whole : (n,) bool ndarray
        Rods not cut by a face of the volume.

    Returns
    -------
    dict
        ``length_spread``, ``diameter_spread`` (NaN with fewer than
        :data:`MIN_SPREAD_RODS` whole rods), ``short_below``, ``long_above``
        (over the median length) and ``diameter_beyond`` (relative).
    """
    sl = relative_spread(np.asarray(length, float)[whole], least=MIN_SPREAD_RODS)
    sd = relative_spread(np.asarray(diameter, float)[whole], least=MIN_SPREAD_RODS)
    wl = SPREAD_SIGMAS * sl if math.isfinite(sl) else 0.0
    wd = SPREAD_SIGMAS * sd if math.isfinite(sd) else 0.0
    return {"length_spread": sl, "diameter_spread": sd, "short_below": min(SHORT, max(1.0 - wl, 0.0)),
            "long_above": max(LONG, 1.0 + wl), "diameter_beyond": max(DIAMETER_TOL, wd)}


log = logging.getLogger(__name__)


def to_table(geo: RodGeometry, cont: Container, vs: tuple[float, float, float], shape: str, height: float,
             report: dict, *, rod_length: float | None = None,
             keep_outside: bool = False) -> RodTable:
    """Rod geometry (image order, volume corner) -> rod table (container frame, x y z).

    Rows without a finite, positive length and diameter (and, for
    spherocylinders, shorter than their diameter) are dropped and counted in
    ``report['dropped_degenerate']``; ``report['quality_counts']`` counts the flags.

    A container about a given axis with no wall seen is the field of view's
    cylinder about it (:data:`.survey.FIELD_OF_VIEW`): the rods whose centres
    lie outside it are dropped too (unless `keep_outside`), counted in
    ``report['dropped_outside_container']`` (their voxels in
    ``report['dropped_outside_voxels']``), and warned of with that count and
    the share of the material outside (``cont.fits['material_outside']``).

    A bent rod (``geo.bend`` > 0) gets its sagitta in ``bend`` and the
    direction from its chord to its arc in ``bend_ux``, ``bend_uy``,
    ``bend_uz`` (0 for a straight rod), as :func:`xraypack.synth.rasterise.bend_geometry`
    reads them, and its length along its centre line.

    A rod cut by a face of the volume (``edge``) is measured from its part
    seen: its length is at most its label's own (``length_geometric``, the
    voxels' axial variance), so the material's length never reaches past the
    data. Such a label longer than :data:`MERGED_LENGTH` times `rod_length`
    (mm, the rod model's; None when unknown) holds more than one rod, since a
    cut rod is never longer than a whole one: it gets the ``merged`` bit.

    Parameters
    ----------
    geo : RodGeometry
        ``center``, ``axis``, ``length``, ``diameter``, ``n_voxels``, ``fill``,
        ``residual``, ``edge``, ``material``, ``material_length`` (volume mm,
        image order).
    cont : Container
        The container frame.
    vs : (dz, dy, dx)
        Voxel size, mm.
    shape : {'cylinder', 'spherocylinder'}
        Rod model.
    height : float
        ``container_height``, mm.
    report : dict
        Filled with ``dropped_degenerate`` and ``quality_counts`` (and, about a
        given axis, ``dropped_outside_container`` and ``dropped_outside_voxels``).
    rod_length : float, optional
        The rod model's length, mm.
    keep_outside : bool
        Keep the rods centred outside a field of view's cylinder (a region of
        interest gives the container).

    Returns
    -------
    RodTable
        Container frame, mm, x y z; column ``label`` is the row's label in the geometry.
    """
    ok = np.isfinite(geo.length) & np.isfinite(geo.diameter) & (geo.n_voxels > 0)
    ok &= np.isfinite(geo.center).all(axis=1) & (geo.length > 0) & (geo.diameter > 0)
    if shape == "spherocylinder":
        ok &= geo.length >= geo.diameter
    outside = _outside_view(geo, cont, ok, report) if not keep_outside else np.zeros_like(ok)
    degenerate = int((~ok).sum())
    ok &= ~outside
    idx = np.flatnonzero(ok)
    # the container frame: origin on the axis at the floor, z along the axis
    centers = cont.to_frame(geo.center[idx]).reshape(-1, 3)
    ax = cont.directions_to_frame(geo.axis[idx]).reshape(-1, 3)
    L_geo, D_geo = geo.length[idx], geo.diameter[idx]
    sag = geo.bend[idx] if geo.bend is not None else np.zeros(idx.size)
    # The length: from the material's axial variance (PSF-free; along the centre
    # line of a bent rod, :func:`.geometry.arc_length`), else the label's.
    L = L_geo
    if geo.material_length is not None:
        L_mat = arc_length(geo.material_length[idx], 0.5 * D_geo, sag, shape)
        L = np.where(np.isfinite(L_mat) & (L_mat > 0), L_mat, L_geo)
    # The diameter phi uses: the one that holds the rod's material volume (PSF-free);
    # the geometric one (the label's shape) where the material is not known.
    V = geo.material[idx] if geo.material is not None else np.full(idx.size, np.nan)
    # A rod cut by the volume's faces: no longer than the part of it in the data.
    cut = geo.edge[idx].astype(bool)
    L = np.where(cut, np.minimum(L, L_geo), L)
    D = diameter_from_volume(V, L, shape)
    D = np.where(np.isfinite(D) & (D > 0), D, D_geo)
    if shape == "spherocylinder":
        L = np.maximum(L, D)   # a sphere's material read longer than its axial variance
    # The bend: sagitta (at most a quarter circle of the centre line) and its direction across the axis.
    sag = np.minimum(sag, max_sagitta(L, 0.5 * D, shape))
    bdir = np.zeros((idx.size, 3))
    if geo.bend_dir is not None and np.any(sag > 0):
        bdir = cont.directions_to_frame(geo.bend_dir[idx]).reshape(-1, 3)
        bdir -= np.sum(bdir * ax, axis=1, keepdims=True) * ax
        norm = np.linalg.norm(bdir, axis=1, keepdims=True)
        sag = np.where(norm[:, 0] > 1e-9, sag, 0.0)
        bdir = np.where((sag > 0)[:, None], bdir / np.where(norm > 1e-9, norm, 1.0), 0.0)
    # Quality flags against the median rod of the scan, as far as its rods' sizes spread.
    Lm = float(np.median(L_geo)) if idx.size else 0.0
    Dm = float(np.median(D_geo)) if idx.size else 0.0
    tol = size_tolerances(L_geo, D_geo, ~cut)
    report["size_tolerances"] = tol
    q = np.zeros(idx.size, dtype=np.int64)
    q |= np.where(geo.edge[idx], QUALITY_FLAGS["edge"], 0)
    q |= np.where(L_geo < tol["short_below"] * Lm, QUALITY_FLAGS["short"], 0)
    q |= np.where(L_geo > tol["long_above"] * Lm, QUALITY_FLAGS["long"], 0)
    q |= np.where(np.abs(D_geo - Dm) > tol["diameter_beyond"] * Dm, QUALITY_FLAGS["diameter"], 0)
    q |= np.where(np.abs(geo.fill[idx] - 1.0) > 0.25, QUALITY_FLAGS["fill"], 0)
    if rod_length is not None and np.isfinite(rod_length):
        q |= np.where(cut & (L_geo > MERGED_LENGTH * rod_length), QUALITY_FLAGS["merged"], 0)
    report["dropped_degenerate"] = degenerate
    report["quality_counts"] = {k: int(((q & v) > 0).sum()) for k, v in QUALITY_FLAGS.items()}
    return RodTable(
        centers=centers, axes=ax, lengths=L, diameters=D, shape=shape,
        container_radius=cont.radius, container_height=height, source="scan",
        columns={"label": (idx + 1).astype(np.int64), "n_voxels": geo.n_voxels[idx].astype(np.int64),
                 "volume_ratio": geo.fill[idx], "fit_residual": geo.residual[idx],
                 "edge": geo.edge[idx].astype(np.int64), "quality": q,
                 "length_geometric": L_geo, "diameter_geometric": D_geo, "material_volume": V,
                 "bend": sag, "bend_ux": bdir[:, 0], "bend_uy": bdir[:, 1], "bend_uz": bdir[:, 2]},
    )


def _outside_view(geo, cont, ok, report) -> np.ndarray:
    """Rows of `ok` centred outside the field of view's cylinder about a given axis (all False otherwise)."""
    out = np.zeros_like(ok)
    if cont.source.get("radius") != FIELD_OF_VIEW or cont.source.get("center") != "option":
        return out
    c = cont.to_frame(np.where(ok[:, None], geo.center, 0.0)).reshape(-1, 3)
    out = ok & (np.hypot(c[:, 0], c[:, 1]) > cont.radius)
    n_out, n = int(out.sum()), int(ok.sum())
    share = float(cont.fits.get("material_outside", 0.0))
    if report.get("dropped_outside_container") != n_out and (n_out or share > OUTSIDE_SHARE):
        # once: the table is made again when the height changes
        cy, cx = cont.center
        log.warning("segment: container_center (%g, %g) mm with no wall seen: the container is the field of view's "
                    "cylinder about it (radius %.4g mm), %s of the material above the threshold lies outside it, "
                    "and the %d of %d rods centred outside it are left out of the table (give container_radius "
                    "to keep them)", cx, cy, cont.radius, percent(share), n_out, n)
    report["dropped_outside_container"] = n_out
    report["dropped_outside_voxels"] = int(geo.n_voxels[out].sum())
    return out


def frame_meta(cont: Container) -> dict:
    """The rod-table metadata of the container frame: what was seen, where it came from, the fits' residuals.

    Parameters
    ----------
    cont : Container
        The container frame.

    Returns
    -------
    dict
        ``container`` ('not seen', 'wall' or 'given'), the ``*_from`` sources,
        the fits' residuals (mm) and the axis tilt and its error (degrees);
        ``container_axis_from`` only when the axis has a source.
    """
    f = cont.fits
    meta = {"container": "not seen" if cont.status == "not seen" else "wall" if cont.wall_found else "given",
            "container_radius_from": cont.source.get("radius"), "container_center_from": cont.source.get("center"),
            "floor_from": cont.source.get("floor"), "wall_fit_residual": cont.residual,
            "floor_fit_residual": f.get("floor_fit_residual", float("nan")),
            "axis_tilt_deg": cont.tilt, "axis_tilt_err_deg": f.get("axis_tilt_err_deg", float("nan")),
            "axis_fit_residual": f.get("axis_fit_residual", float("nan"))}
    if cont.source.get("axis"):
        meta["container_axis_from"] = cont.source["axis"]
    return meta


def apply_nominal(table: RodTable, *, diameter: float | None, length: float | None) -> RodTable:
    """The table with the manufactured sizes in place of the measured ones.

    Every rod takes the nominal `diameter`; every rod not cut by a face of the
    volume (``edge`` 0) the nominal `length`. The measured values stay in the
    columns ``diameter_measured`` and ``length_measured``; the metadata key
    ``sizes`` says which sizes the table holds.

    Parameters
    ----------
    table : RodTable
        The measured table.
    diameter, length : float or None
        Nominal sizes, mm; None keeps the measured one.

    Returns
    -------
    RodTable
        A new table; `table` is not changed.
    """
    cols = dict(table.columns)
    D, L = table.diameters, table.lengths
    if diameter is not None:
        cols["diameter_measured"] = D
        D = np.full(table.n, float(diameter))
    if length is not None:
        cols["length_measured"] = L
        whole = np.asarray(cols.get("edge", np.zeros(table.n)), dtype=np.int64) == 0
        L = np.where(whole, float(length), L)
    said = [k for k, v in (("diameter", diameter), ("length", length)) if v is not None]
    meta = {**table.meta, "sizes": "nominal " + " and ".join(said) + " (measured ones in *_measured)"}
    if diameter is not None:
        meta["diameter_from"] = "nominal"
    return replace(table, lengths=L, diameters=D, columns=cols, meta=meta)


def summarise(table: RodTable, report: dict) -> None:
    """Median rod size and the dominant orientation into `report`.

    The dominant axis is the principal axis of the length-weighted order
    tensor; ``S_vertical`` is the mean of ``P2(uz)``.

    Parameters
    ----------
    table : RodTable
        The rod table (nothing is written when it has no rows).
    report : dict
        Gains ``rod_length_found``, ``rod_diameter_found`` (medians, mm),
        ``dominant_axis`` (unit vector, x y z), ``dominant_order`` (largest
        eigenvalue ``l`` as ``1.5 l - 0.5``) and ``S_vertical``.
    """
    if not table.n:
        return
    report["rod_length_found"] = float(np.median(table.lengths))
    report["rod_diameter_found"] = float(np.median(table.diameters))
    q = np.einsum("n,ni,nj->ij", table.lengths, table.axes, table.axes) / table.lengths.sum()
    w, v = np.linalg.eigh(q)
    report["dominant_axis"] = [float(c) for c in canonical_axes(v[:, -1])[0]]
    report["dominant_order"] = float(1.5 * w[-1] - 0.5)
    report["S_vertical"] = float(np.mean(1.5 * table.axes[:, 2] ** 2 - 0.5))
