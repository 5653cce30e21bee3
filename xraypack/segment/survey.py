"""Global measurements of a scan, made once before the slabs: container, thresholds, rod size.

The noise, the container and the binarisation thresholds come from the
whole stack (read slice by slice, or through a regular subsample); the rod
radius from the exact distance map of a central box; the rod length from the
rod cores of every slab. Every slab then works with the same numbers, so a
run over many slabs decides as a run over one.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from .binarise import CORE_GREY, BinariseReport, choose_thresholds, measure_noise, midpoint_threshold, sample_voxels
from .container import find_container
from .surfaces import refine_container
from .markers import CORE_LEVEL, core_markers, estimate_length, estimate_radius
from .material import fit_blur
from .geometry import label_sums
from .hintcheck import material_outside
from .options import Hints, check_hints
from .repair import RodModel, shape_stats
from .container import ContainerMask
from .slabs import Slab, SlabParams

if TYPE_CHECKING:
    from collections.abc import Callable

    from .container import Container
    from .source import PagedVolume

__all__ = ["RADIUS_CROP", "PROBE", "JOINED_SHARE", "LENGTH_RECHECK", "FIELD_OF_VIEW", "measure_container",
           "refine_frame", "field_of_view_radius", "global_thresholds", "probe_blur", "probe_radius", "first_length",
           "default_overlap", "length_from_cores", "FACE_MARGIN", "CUT_LONGER",
           "ends_seen", "length_seen"]

#: Side (voxels) of the central crop the rod radius is measured on.
RADIUS_CROP = 160
#: Side (voxels) of the central probe the first rod-length guess (for the halo) comes from.
PROBE = 192
#: Share of the core volume in joined cores above which the length comes from split cores.
JOINED_SHARE = 0.05
#: ``source['radius']`` of a container whose wall is not in view.
FIELD_OF_VIEW = "field of view (no wall seen)"
#: Voxels from a face of the volume within which a rod core is cut by it.
FACE_MARGIN = 1.5
#: Share of the cut single-rod cores longer than 1.3 L above which the rods are longer than the view.
CUT_LONGER = 0.1
#: Relative difference of the rods' median length from the length used that makes the repair run again.
LENGTH_RECHECK = 0.03


def default_overlap(length: float, diameter: float, voxel_z: float) -> int:
    """Halo (slices) above and below each slab core: one rod length plus a diameter plus 4 voxels.

    Parameters
    ----------
    length, diameter : float
        Rod length and diameter, mm.
    voxel_z : float
        Slice spacing, mm.

    Returns
    -------
    int
        ``ceil((length + diameter) / voxel_z) + 4`` slices.
    """
    return int(math.ceil((length + diameter) / voxel_z)) + 4


def measure_container(src: np.ndarray | PagedVolume, vs: tuple[float, float, float], hints: Hints,
                      where: str) -> tuple[Container, ContainerMask | None, float]:
    """``(container, mask, height)``: the container from the whole stack, its interior, the height above the floor.

    The wall's surface is where the grey value is half way from air to
    material (:func:`refine_frame` then fits it). The mask is None when
    neither wall nor floor is seen and no radius is given; above the floor
    only when no wall is seen: the container radius is then the field of
    view's (the cylinder inscribed in the scanned region about its middle),
    said in ``source['radius']``, and cuts nothing. About a given axis
    (``hints.center_yx``) that cylinder may hold little of the material: the
    share above the first threshold outside it is ``cont.fits['material_outside']``
    (:func:`.hintcheck.material_outside`; :func:`.table.to_table` warns of it).

    Parameters
    ----------
    src : (nz, ny, nx) ndarray or PagedVolume
        Grey values.
    vs : (dz, dy, dx)
        Voxel size, mm.
    hints : Hints
        The user's hints, mm.
    where : str
        Names the volume in errors.

    Returns
    -------
    container : Container
        Volume frame, mm.
    mask : ContainerMask or None
        The interior.
    height : float
        Height of the volume's top above the floor, mm.

    Raises
    ------
    InputError
        When the noise cannot be measured (:func:`.binarise.measure_noise`),
        a given centre leaves no room for a field of view's cylinder, `top_cut`
        is above the volume's top, or a rod hint does not fit in the
        container (:func:`.options.check_hints`).
    """
    noise0 = measure_noise(src, where=where)
    thr0 = midpoint_threshold(sample_voxels(src), noise0.threshold, noise0.sigma)
    cont = find_container(src, vs, thr0, radius=hints.container_radius, center=hints.center_yx)
    mask, height = _frame_mask(src, vs, cont, hints)
    if cont.source.get("radius") == FIELD_OF_VIEW and hints.center_yx is not None:
        cont.fits["material_outside"] = material_outside(src, cont.interior(src.shape, vs, "full"),
                                                         cont.interior(src.shape, vs, "floor"), thr0)
    return cont, mask, height


def _frame_mask(src, vs, cont, hints: Hints):
    """The interior mask and the height of `cont` (the radius of a field of view set when no wall is seen)."""
    known_radius = math.isfinite(cont.radius)
    kind = None
    if cont.wall_found or cont.floor_found or hints.container_radius is not None:
        kind = "full" if known_radius else "floor"
    mask = cont.interior(src.shape, vs, kind)
    if not known_radius:
        cont.radius = field_of_view_radius(src.shape, vs, cont.center)
        cont.source["radius"] = FIELD_OF_VIEW
        if cont.radius < max(vs[1:]):
            cy, cx = cont.center
            ny, nx = src.shape[1] * vs[1], src.shape[2] * vs[2]
            raise InputError(f"container_center: ({cx:g}, {cy:g}) mm (x, y) is {max(cont.radius, 0.0):.3g} mm from "
                             f"the edge of the volume (x 0 to {nx:.4g} mm, y 0 to {ny:.4g} mm): with no wall seen "
                             "the container is the upright cylinder about it inside the volume, and that leaves no "
                             "room (less than a voxel); give a container radius too")
    height = cont.height_below(src.shape[0] * vs[0])
    if hints.top_cut is not None and hints.top_cut > height:
        raise InputError(f"top_cut: {hints.top_cut:g} mm is above the top of the volume ({height:g} mm above the floor)")
    if known_radius:  # rods may be longer than a field of view
        check_hints(hints, cont.radius, height)
    return mask, height


def refine_frame(src: np.ndarray | PagedVolume, vs: tuple[float, float, float], cont: Container, hints: Hints, *,
                 threshold: float, sigma_vox: float) -> tuple[Container, ContainerMask | None, float]:
    """``(container, mask, height)`` with the wall, axis and floor fitted to a fraction of a voxel.

    :func:`.surfaces.refine_container` with the PSF width `sigma_vox`
    (voxels) and the binarisation `threshold`; the mask and height of the
    refined container.

    Parameters
    ----------
    src : (nz, ny, nx) ndarray or PagedVolume
        Grey values.
    vs : (dz, dy, dx)
        Voxel size, mm.
    cont : Container
        The container of :func:`measure_container`; refined in place.
    hints : Hints
        The user's hints, mm.
    threshold : float
        Grey value between air and material.
    sigma_vox : float
        PSF standard deviation, voxels.

    Returns
    -------
    container : Container
        `cont`, refined.
    mask : ContainerMask or None
        The interior.
    height : float
        Height of the volume's top above the floor, mm.

    Raises
    ------
    InputError
        As :func:`measure_container` for the refined container.
    """
    if cont.source.get("radius") == FIELD_OF_VIEW:
        cont.radius = float("nan")
    refine_container(src, vs, cont, threshold=threshold, sigma_vox=sigma_vox)
    mask, height = _frame_mask(src, vs, cont, hints)
    return cont, mask, height


def field_of_view_radius(shape: tuple[int, int, int], vs: tuple[float, float, float],
                         center: tuple[float, float]) -> float:
    """Radius (mm) of the largest upright cylinder about `center` (y, x) inside the scanned region.

    Parameters
    ----------
    shape : (nz, ny, nx)
        Shape of the volume, voxels.
    vs : (dz, dy, dx)
        Voxel size, mm.
    center : (y, x)
        Cylinder axis, mm (volume corner at 0).

    Returns
    -------
    float
        Distance from `center` to the nearest side of the footprint, mm
        (negative when `center` lies outside it).
    """
    ny, nx = shape[1:]
    cy, cx = center
    return float(min(cy, ny * vs[1] - cy, cx, nx * vs[2] - cx))


def global_thresholds(src: np.ndarray | PagedVolume, mask: ContainerMask, method: str,
                      denoise: str | bool | float | None, where: str,
                      run_sample: Callable[[float], np.ndarray]) -> BinariseReport:
    """The thresholds of :func:`.binarise.binarise` for the whole volume.

    With denoising, the subsample of the smoothed volume comes from
    ``run_sample(sigma)`` (slab by slab).

    Parameters
    ----------
    src : (nz, ny, nx) ndarray or PagedVolume
        Grey values.
    mask : ContainerMask
        The container interior (``kind`` None: the whole volume).
    method, denoise, where
        As in :func:`.binarise.binarise`.
    run_sample : callable
        ``run_sample(sigma)``: the regular subsample of the volume smoothed with `sigma` (voxels).

    Returns
    -------
    BinariseReport
        With the reason in ``decision`` when the noise could not be measured (CNR inf).

    Raises
    ------
    InputError
        As :func:`.binarise.choose_thresholds`.
    """
    brep = choose_thresholds(src, None if mask.kind is None else mask, method=method, denoise=denoise, where=where,
                             core_level=CORE_GREY, smoothed_sample=run_sample)
    if not math.isfinite(brep.cnr):
        # measure_noise found too few voxels away from edges: the noise is not known, not 0
        why = ("the noise could not be measured: fewer than 100 voxels away from the material's edges"
               + ("" if mask.kind is None else " inside the container") + " in the slices it is measured on")
        brep.decision = (brep.decision.replace("measured CNR inf is enough", why)
                         .replace("(measured CNR inf)", f"({why})"))
    return brep


def _probe(src, p: SlabParams, side, halo):
    """Distance map of a central box (``side`` a side, plus ``halo``) and its inner slices.

    The box goes through the slabs' chain; where it holds no voxel at the core
    level, its cores are its binary.
    """
    box, inner = [], []
    for n in src.shape:
        s0 = max(0, (n - side) // 2)
        s1 = s0 + min(n, side)
        b0, b1 = max(s0 - halo, 0), min(s1 + halo, n)
        box.append(slice(b0, b1))
        inner.append(slice(s0 - b0, s1 - b0))
    box = tuple(box)
    slab = Slab(src[box], 0, 0, box[0].start, p.nz, box=box)
    _, core = slab.binaries(p)
    return slab.distance(p if core.any() else replace(p, core_is_binary=True)), tuple(inner), box


def probe_blur(src: np.ndarray | PagedVolume, p: SlabParams) -> dict:
    """The PSF width (voxels) from the material edges of the central :data:`PROBE` box (:func:`.material.fit_blur`).

    When it cannot be measured (NaN), ``'why'`` says why.

    Parameters
    ----------
    src : (nz, ny, nx) ndarray or PagedVolume
        Grey values.
    p : SlabParams
        The global measurements (thresholds, air and rod grey levels, mask).

    Returns
    -------
    dict
        As :func:`.material.fit_blur` (``sigma`` in voxels), plus ``why`` when ``sigma`` is NaN.
    """
    box = tuple(slice(max(0, (n - PROBE) // 2), max(0, (n - PROBE) // 2) + min(n, PROBE)) for n in src.shape)
    slab = Slab(src[box], 0, 0, box[0].start, p.nz, box=box)
    binary, _ = slab.binaries(p)
    mask = None if p.mask.kind is None else p.mask[box]
    out = fit_blur(slab.raw, binary, air=p.air, rod=p.rod_level, mask=mask)
    if not math.isfinite(out["sigma"]):
        out["why"] = _blur_why(mask, out["n"])
    return out


def _blur_why(mask, n: int) -> str:
    """Why :func:`.material.fit_blur` gave no PSF width on the probe (`n` the voxels it had)."""
    from scipy import ndimage

    inside = "" if mask is None else " more than 6 voxels inside the container"
    if mask is not None and not (ndimage.distance_transform_edt(mask) > 6.0).any():
        return f"no voxel of the central box (at most {PROBE} voxels a side) lies more than 6 voxels inside the container"
    if n < 200:
        return (f"{n} voxels near the rods' surfaces{inside} in the central box (at most {PROBE} voxels a side), "
                "fewer than 200")
    return f"the edge profile of the {n} voxels near the rods' surfaces could not be fitted"


def probe_radius(src: np.ndarray | PagedVolume, p: SlabParams) -> float:
    """Core ridge radius (mm) from the exact distance map of the central :data:`RADIUS_CROP` box.

    The box's halo doubles until the deepest distance inside is less than half
    of it, so that the box's faces do not change the distances inside.

    Parameters
    ----------
    src : (nz, ny, nx) ndarray or PagedVolume
        Grey values.
    p : SlabParams
        The global measurements.

    Returns
    -------
    float
        :func:`.markers.estimate_radius` of the box's inner distances, mm.

    Raises
    ------
    InputError
        When the box holds no rod material (or as :meth:`.slabs.Slab.binaries`).
    """
    halo = 16
    while True:
        dist, inner, _ = _probe(src, p, RADIUS_CROP, halo)
        if float(dist[inner].max(initial=0.0)) < 0.5 * halo * min(p.spacing) or halo >= max(src.shape):
            break
        halo *= 2
    return estimate_radius(dist[inner], crop=RADIUS_CROP)


def first_length(src: np.ndarray | PagedVolume, p: SlabParams, a: float, vs: tuple[float, float, float]) -> float:
    """A first rod length (mm) for the halo: cores of a central probe not cut by its faces.

    Parameters
    ----------
    src : (nz, ny, nx) ndarray or PagedVolume
        Grey values.
    p : SlabParams
        The global measurements.
    a : float
        Core ridge radius, mm.
    vs : (dz, dy, dx)
        Voxel size, mm.

    Returns
    -------
    float
        :func:`.markers.estimate_length` of the uncut cores, mm; ``PROBE``
        voxels (the largest spacing) when every core is cut.

    Raises
    ------
    InputError
        When the probe holds no rod core.
    """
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
    _, clen, cwid, _ = shape_stats(sums)
    whole = ~cut[1:]
    if not whole.any():
        # every core crosses the probe: rods are longer than it
        return float(PROBE * max(vs))
    return estimate_length(clen[whole], cwid[whole], a, CORE_LEVEL, voxel=0.5 * max(vs))


def length_from_cores(sums: np.ndarray, a: float, vmax: float) -> tuple[float, bool]:
    """``(L, joined)``: the rod length (mm) from the cores' moment sums, and whether joined cores matter.

    `joined` is True when more than :data:`JOINED_SHARE` of the core volume
    lies in cores wider than one rod's (a few big ones matter, crumbs do not):
    the length should then come from the cores split on the radius alone.

    Parameters
    ----------
    sums : (n, 10) float ndarray
        Core moment sums (:func:`.geometry.label_sums`).
    a : float
        Core ridge radius, mm.
    vmax : float
        Largest voxel spacing, mm.

    Returns
    -------
    L : float
        Rod length, mm.
    joined : bool
        Whether joined cores hold more than :data:`JOINED_SHARE` of the core volume.

    Raises
    ------
    InputError
        When no core has a positive length.
    """
    _, clen, cwid, _ = shape_stats(sums)
    L = estimate_length(clen, cwid, a, CORE_LEVEL, voxel=0.5 * vmax)
    if not len(sums):
        return L, False
    rough = RodModel(radius=a, length=L, voxel=vmax, length_known=False)
    share = float(sums[cwid > rough.max_width(CORE_LEVEL), 0].sum() / max(sums[:, 0].sum(), 1.0))
    return L, share > JOINED_SHARE


def ends_seen(sums: np.ndarray, a: float, vs: tuple[float, float, float], extent: tuple[float, float, float],
              z0: float | np.ndarray = 0.0) -> np.ndarray:
    """Rows of core moment sums whose core lies whole inside the volume: both rod ends seen.

    A core's extent along each axis is its centre plus or minus half its length
    (``sqrt(12 l1)``) along its axis and its radius ``(1 - c) a`` across it;
    a core reaching within :data:`FACE_MARGIN` voxels of a face of the volume
    is cut by it. `extent` is the volume's ``(z, y, x)`` size (mm); `z0` the
    z (mm) of the slab the sums were taken in (a number, or one per row).

    Parameters
    ----------
    sums : (n, 10) float ndarray
        Core moment sums (:func:`.geometry.label_sums`).
    a : float
        Core ridge radius, mm.
    vs : (dz, dy, dx)
        Voxel size, mm.
    extent : (z, y, x)
        Size of the volume, mm.
    z0 : float or (n,) float ndarray
        z of the slab the sums were taken in, mm.

    Returns
    -------
    (n,) bool ndarray
        True for non-empty cores whole inside the volume.
    """
    if not len(sums):
        return np.zeros(0, dtype=bool)
    mom, clen, _, axis = shape_stats(sums)
    c = mom.centroid.copy()
    c[:, 0] += z0
    half = 0.5 * clen[:, None] * np.abs(axis) + (1 - CORE_LEVEL) * a * np.sqrt(np.clip(1 - axis**2, 0.0, 1.0))
    margin = FACE_MARGIN * np.asarray(vs, dtype=np.float64)
    inside = (c - half > margin) & (c + half < np.asarray(extent, dtype=np.float64) - margin)
    return inside.all(axis=1) & (sums[:, 0] > 0)


def length_seen(sums: np.ndarray, seen: np.ndarray, a: float, vmax: float, *,
                pieces: bool = False) -> tuple[float, str | None]:
    """``(L, None)``, or ``(inf, why)`` when no rod end is seen: the rod length from the whole cores.

    `L` is :func:`length_from_cores` (or, with `pieces`, :func:`length_from_pieces`)
    of the rows `seen` (:func:`ends_seen`) only. The rods are longer than the
    view (``L`` infinite, with the reason) when no core is whole, or when more
    than :data:`CUT_LONGER` of the single-rod cores cut by the faces (at least 3)
    are longer than ``1.3 L`` although a cut core is never longer than its rod:
    the whole ones are then pieces (fibres broken by noise), not rods.

    Parameters
    ----------
    sums : (n, 10) float ndarray
        Core moment sums (:func:`.geometry.label_sums`).
    seen : (n,) bool ndarray
        Cores whole inside the volume (:func:`ends_seen`).
    a : float
        Core ridge radius, mm.
    vmax : float
        Largest voxel spacing, mm.
    pieces : bool
        The sums are of cores split on the radius alone.

    Returns
    -------
    L : float
        Rod length, mm; inf when no rod end is seen.
    why : str or None
        Why `L` is inf; None otherwise.
    """
    if not seen.any():
        return math.inf, f"no rod end seen: each of the {len(sums)} rod cores is cut by a face of the volume"
    try:
        L = length_from_pieces(sums[seen], a, vmax) if pieces else length_from_cores(sums[seen], a, vmax)[0]
    except InputError:
        # the whole cores are crumbs (none has one rod's shape): no rod end is seen either
        return math.inf, (f"no rod end seen: none of the {int(seen.sum())} rod cores inside the volume has a rod's "
                          f"shape, the other {len(sums) - int(seen.sum())} are cut by its faces")
    _, clen, cwid, _ = shape_stats(sums)
    rc = (1 - CORE_LEVEL) * a + 0.5 * vmax
    cut = ~seen & (sums[:, 0] > 0) & (cwid <= 1.5 * rc) & (clen > 2 * rc)   # single-rod cores, as estimate_length
    longer = cut & (clen + 2 * CORE_LEVEL * a > 1.3 * L)
    n_long, n_cut = int(longer.sum()), int(cut.sum())
    if n_long >= 3 and n_long > CUT_LONGER * n_cut:
        return math.inf, (f"no rod end seen: {n_long} of the {n_cut} rod cores cut by the faces of the volume are "
                          f"longer than 1.3 times the {L:.4g} mm that the {int(seen.sum())} whole ones give")
    return L, None


def length_from_pieces(sums: np.ndarray, a: float, vmax: float) -> float:
    """The rod length (mm) from the pieces of split cores: their 85th percentile (whole rods).

    Parameters
    ----------
    sums : (n, 10) float ndarray
        Moment sums of the pieces (:func:`.geometry.label_sums`).
    a : float
        Core ridge radius, mm.
    vmax : float
        Largest voxel spacing, mm.

    Returns
    -------
    float
        Rod length, mm.

    Raises
    ------
    InputError
        When no piece has a positive length.
    """
    _, plen, pwid, _ = shape_stats(sums)
    return estimate_length(plen, pwid, a, CORE_LEVEL, voxel=0.5 * vmax, quantile=85.0)
