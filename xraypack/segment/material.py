"""The material volume of every rod, from the calibrated grey values (independent of the PSF).

The scanner's blur moves material, it neither creates nor destroys it: the
integral of the calibrated grey value (air 0, rod 1) over a rod's label grown
by the blur width is the rod's material volume, whatever the blur. Voxels
within the width of several labels go to the nearest one (the labels grow
together, a voxel a step, so neighbours split what lies between them). The
levels are measured around each rod: the rod level over its label's voxels
deeper than the width, the air level over the air voxels of its neighbourhood that lie
farther than the width from any material (and inside the container), so that
cupping and drift cancel and the noise floor's clipping does too (means, not
medians).

The blur width comes from the rods' own edges: the calibrated grey value
against the distance to the binary surface, fitted with the edge of a
Gaussian PSF, ``g(s) = (1 + erf(s / (sqrt(2) sigma))) / 2``.
"""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING, NamedTuple

import numba
import numpy as np
from scipy import ndimage, optimize, special, stats

from .distance import distance_map
from .geometry import length_from_variance

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from numpy.typing import ArrayLike

__all__ = ["MIN_WIDTH", "MAX_WIDTH", "PAD", "grown_labels", "material_volumes", "material_voxels", "MaterialVoxels", "wall_voxels", "fit_blur", "growth_width",
           "diameter_from_volume", "core_deficits", "slab_basis", "contrast_field", "clip_stats", "clipped_mean"]

#: Least and largest growth (voxels) of the labels.
MIN_WIDTH, MAX_WIDTH = 2, 5
#: Voxels around a rod's box in which its air level is measured.
PAD = 8
#: Share of the rod's contrast above which a voxel outside the container is wall (or floor) material.
WALL_LEVEL = 0.25
#: Container image (in the rod's contrasts) below which a voxel's material is all the rods'.
SHARE_FLOOR = 1e-4
#: Voxels below a rod's distance ridge that count as its axis (where its level is measured).
AXIS_BAND = 1.5
#: Least model deficit taken as a rod's (below it the model has no rod there).
MIN_DEFICIT = 0.3
#: Least voxels behind a level (else the global level).
MIN_VOXELS = 30
#: Rods with their own contrast below which the contrast field is one level (and below MIN_LEVEL_RODS, each rod's own).
MIN_FIELD_RODS, MIN_LEVEL_RODS = 30, 5
#: Robust widths (MAD) beyond which a rod's own contrast is left out of the field; the least width (relative).
TRIM_WIDTHS, MIN_SPREAD = 3.0, 0.005
#: Grey values made float64 at a time for a slab-wide mean (:func:`_pairwise_sum`).
SUM_BLOCK = 2**20


def growth_width(sigma: float) -> int:
    """The growth (voxels) that holds a Gaussian PSF's tail: ``3 sigma``, rounded, within the limits.

    Parameters
    ----------
    sigma : float
        PSF width, voxels (NaN when unknown).

    Returns
    -------
    int
        ``round(3 sigma + 0.5)`` clipped to ``[MIN_WIDTH, MAX_WIDTH]``;
        ``MIN_WIDTH + 1`` for a non-finite `sigma`.
    """
    if not math.isfinite(sigma):
        return MIN_WIDTH + 1
    return int(min(max(round(3.0 * sigma + 0.5), MIN_WIDTH), MAX_WIDTH))


def grown_labels(labels: np.ndarray, width: int, mask: np.ndarray | None = None) -> np.ndarray:
    """Labels grown into the unlabelled voxels, one face-neighbour step at a time, `width` steps.

    A voxel reached by two labels in the same step takes the larger one. With
    `mask`, growth stays inside it. The steps run in place on the copy, with
    two slices of the step before kept (one slab-sized array).

    Parameters
    ----------
    labels : (nz, ny, nx) int ndarray
        0 is unlabelled, none negative; not modified.
    width : int
        Steps, voxels.
    mask : (nz, ny, nx) bool ndarray, optional
        Where labels may grow.

    Returns
    -------
    (nz, ny, nx) ndarray
        Of the dtype of `labels`.
    """
    out = np.ascontiguousarray(labels).copy()
    if out.size == 0 or width < 1:
        return out
    m = np.ones((1, 1, 1), dtype=bool) if mask is None else np.ascontiguousarray(mask, dtype=bool)
    _grow(out, int(width), m, mask is not None)
    return out


@numba.njit(cache=True)
def _grow(out, width, mask, masked):
    """`width` steps of :func:`grown_labels` on `out`, in place (each step reads the labels of the one before)."""
    nz, ny, nx = out.shape
    below = np.empty((ny, nx), dtype=out.dtype)   # slice k - 1 before this step
    here = np.empty((ny, nx), dtype=out.dtype)    # slice k before this step
    for _ in range(width):
        changed = False
        for k in range(nz):
            here[:, :] = out[k]
            for j in range(ny):
                for i in range(nx):
                    if here[j, i] != 0 or (masked and not mask[k, j, i]):
                        continue
                    v = 0
                    if k > 0 and below[j, i] > v:
                        v = below[j, i]
                    if k < nz - 1 and out[k + 1, j, i] > v:
                        v = out[k + 1, j, i]
                    if j > 0 and here[j - 1, i] > v:
                        v = here[j - 1, i]
                    if j < ny - 1 and here[j + 1, i] > v:
                        v = here[j + 1, i]
                    if i > 0 and here[j, i - 1] > v:
                        v = here[j, i - 1]
                    if i < nx - 1 and here[j, i + 1] > v:
                        v = here[j, i + 1]
                    if v != 0:
                        out[k, j, i] = v
                        changed = True
            below, here = here, below
        if not changed:
            break


def cylinder_profile(rho: ArrayLike, a: float, sigma: float) -> np.ndarray:
    """Share of a cylinder of radius `a` seen at distance `rho` from its axis through a Gaussian PSF of width `sigma`.

    The chance that a 2-D normal of width `sigma` about a point at `rho`
    lands in the disk of radius `a`: ``ncx2.cdf((a/sigma)^2, 2, (rho/sigma)^2)``.

    Parameters
    ----------
    rho : array_like
        Distance from the axis (one unit throughout, e.g. voxels).
    a : float
        Cylinder radius.
    sigma : float
        PSF width (at least 1e-3).

    Returns
    -------
    float64 ndarray
        In [0, 1], of the shape of `rho`.
    """
    sigma = max(float(sigma), 1e-3)
    return stats.ncx2.cdf((a / sigma) ** 2, 2, (np.asarray(rho, dtype=np.float64) / sigma) ** 2)


def _nan_blur(n):
    return {"sigma": float("nan"), "radius": float("nan"), "deficit": 1.0, "residual": float("nan"), "n": int(n)}


def fit_blur(raw: np.ndarray, binary: np.ndarray, *, air: float, rod: float, mask: np.ndarray | None = None,
             max_voxels: int = 2_000_000) -> dict:
    """The PSF width from the rods' cross-section: ``{'sigma', 'radius', 'deficit', 'residual', 'n'}`` (voxels).

    The grey value of the voxels near the rods against their signed distance
    ``s`` to the binary's surface (voxels, positive inside) is fitted with the
    profile of a blurred cylinder (:func:`cylinder_profile`) at ``rho = a_b - s``,
    ``a_b`` the binary's radius (its distance ridge): the air and rod levels,
    the true radius and the PSF width are free. Only voxels more than 6 voxels
    inside `mask` (the container: its wall is no rod). ``deficit`` is the
    share of the rod's contrast its voxels within :data:`AXIS_BAND` of the
    distance ridge (the rod's axis) hold, below 1 when the blur reaches the
    axis of a thin rod. NaN (deficit 1) when there are too few voxels or the fit fails.
    Rods lying along the grid's axes are its hard case (their digital distances
    are quantised): there `sigma` and `deficit` come out up to 15 % low.

    Parameters
    ----------
    raw : (nz, ny, nx) ndarray
        Grey values (not smoothed).
    binary : (nz, ny, nx) bool ndarray
        Rod material.
    air, rod : float
        Grey levels, the fit's start.
    mask : (nz, ny, nx) bool ndarray, optional
        Container interior.
    max_voxels : int
        Voxels fitted at most (a regular subsample beyond).

    Returns
    -------
    dict
        ``sigma`` (PSF width, voxels), ``radius`` (true rod radius, voxels),
        ``deficit`` (in (0, 1]), ``residual`` (RMS over the contrast) and
        ``n`` (voxels used).
    """
    inside = distance_map(binary, (1.0, 1.0, 1.0))
    outside = distance_map(~binary, (1.0, 1.0, 1.0))
    s = np.where(binary, inside - 0.5, 0.5 - outside)
    ridge = binary & (inside >= ndimage.maximum_filter(inside, size=3)) & (inside > 1.0)
    if np.count_nonzero(ridge) < 20 or not rod > air:
        return _nan_blur(0)
    a_b = float(np.median(s[ridge]))
    near = (s > -3.0) & (s < a_b + 0.5)
    if mask is not None:
        near &= distance_map(mask, (1.0, 1.0, 1.0)) > 6.0
    idx = np.flatnonzero(near)
    if idx.size < 200:
        return _nan_blur(idx.size)
    if idx.size > max_voxels:
        idx = idx[:: idx.size // max_voxels + 1]
    far = outside > 4.0 if mask is None else (outside > 4.0) & mask
    sv = s.reshape(-1)[idx]
    g = unclip(raw, raw[far]).reshape(-1)[idx]
    edges = np.arange(-3.0, a_b + 0.51, 0.25)
    k = np.digitize(sv, edges) - 1
    ok = (k >= 0) & (k < edges.size - 1)
    cnt = np.bincount(k[ok], minlength=edges.size - 1)
    mean = np.bincount(k[ok], weights=g[ok], minlength=edges.size - 1) / np.maximum(cnt, 1)
    xc = 0.5 * (edges[1:] + edges[:-1])
    use = cnt > 10

    def model(x, lo, hi, a, sigma, c):
        return lo + (hi - lo) * cylinder_profile(np.abs(c - x), a, sigma)

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optimize.OptimizeWarning)
            # c: the axis' distance from the binary's surface, a little above the digital ridge's
            (lo, hi, a, sigma, c), _ = optimize.curve_fit(
                model, xc[use], mean[use], p0=(air, rod, a_b + 0.7, 1.0, a_b + 0.7),
                bounds=([-np.inf, -np.inf, 0.5, 0.05, a_b], [np.inf, np.inf, 4.0 * a_b + 2.0, 10.0, a_b + 1.5]))
    except (RuntimeError, ValueError):
        return _nan_blur(idx.size)
    resid = float(np.sqrt(np.mean((model(xc[use], lo, hi, a, sigma, c) - mean[use]) ** 2)) / abs(hi - lo))
    # as material_volumes picks a rod's axis voxels: within AXIS_BAND of its deepest
    deep = sv[sv > float(np.percentile(s[ridge], 95)) - AXIS_BAND]
    deficit = float(np.mean(cylinder_profile(np.abs(c - deep), a, sigma))) if deep.size else 1.0
    return {"sigma": float(sigma), "radius": float(a), "deficit": deficit, "residual": resid, "n": int(idx.size)}


def unclip(raw: np.ndarray, sample: np.ndarray) -> np.ndarray:
    """`raw` as float64 with the voxels clipped at the dtype's ends given their expected true value.

    An integer scan clips its noise at the dtype's ends (0 for the air of
    most uint8 scans): the mean of clipped air is above the air level, and
    more so than that of a partly filled voxel, so subtracting it loses
    material at every rod's rim. A voxel at the lower end counts as the
    mean of the air distribution below it, ``mu - sigma pdf(b) / cdf(b)``
    with ``b = (lo + 0.5 - mu) / sigma`` (a normal of mean `mu` and width
    `sigma`, from the median and the upper half of `sample`, the grey
    values of air far from any material); the upper end likewise for a
    rod level clipped at the top. Float scans are returned as they are.

    Parameters
    ----------
    raw : ndarray
        Grey values.
    sample : (m,) ndarray
        Grey values of air far from any material (fewer than
        :data:`MIN_VOXELS`: nothing is changed).

    Returns
    -------
    float64 ndarray
        Of the shape of `raw` (a copy).
    """
    out = raw.astype(np.float64)
    clip = clip_stats(raw, sample)
    if clip is not None:
        lo, p50, sigma = clip
        out[raw == lo] = clipped_mean(np.float64(p50), lo, sigma)
    return out


def clip_stats(raw: np.ndarray, sample: np.ndarray) -> tuple[float, float, float] | None:
    """``(lo, air, sigma)`` of an integer scan that clips its air noise at its lowest value `lo`, else None.

    `air` and `sigma` are the median and the 84th-50th percentile spread of
    `sample` (air far from any material), as :func:`unclip` uses them.

    Parameters
    ----------
    raw : ndarray
        Grey values.
    sample : (m,) ndarray
        Grey values of air far from any material.

    Returns
    -------
    tuple of float or None
    """
    if raw.dtype.kind not in "ui" or sample.size < MIN_VOXELS:
        return None
    lo = float(np.iinfo(raw.dtype).min)
    if not np.count_nonzero(sample == lo) > 1e-3 * sample.size:
        return None
    p50, p84 = np.percentile(sample, [50.0, 84.13])
    sigma = float(p84 - p50)
    if not (sigma > 0 and p50 > lo):
        return None
    return lo, float(p50), sigma


def clipped_mean(mu: np.ndarray, lo: float, sigma: float) -> np.ndarray:
    """The mean of a normal of mean `mu` and width `sigma` below ``lo + 1/2``: a voxel clipped at `lo`.

    Parameters
    ----------
    mu : array_like
        Expected grey values.
    lo : float
        The grey value the scan clips at.
    sigma : float
        Noise width.

    Returns
    -------
    ndarray
        ``mu - sigma pdf(b) / cdf(b)``, ``b = (lo + 1/2 - mu) / sigma``.
    """
    b = (lo + 0.5 - np.asarray(mu, dtype=np.float64)) / sigma
    cdf = np.maximum(special.ndtr(b), 1e-300)
    return mu - sigma * np.exp(-0.5 * b * b) / math.sqrt(2.0 * math.pi) / cdf


class MaterialVoxels(NamedTuple):
    """The voxels :func:`material_volumes` reads, from the labels alone (the same for any model of the rods)."""

    #: Air farther than the growth from any material and inside the container (bool, the slab's shape).
    far: np.ndarray
    #: Indices of the slab's deepest labelled voxels (within :data:`AXIS_BAND` of the deepest).
    deep: tuple
    #: The labels grown by the width (the container's wall and floor, label ``n + 1``, grown with them if seeded).
    grown: np.ndarray
    #: Each rod's grown label's box, :data:`PAD` voxels wider (None for a label without voxels).
    boxes: list
    #: Each rod's axis voxels, ``(box, indices in the box)`` (None for a label without voxels).
    cores: list


def wall_voxels(raw: np.ndarray, mask: np.ndarray, *, air: float, rod: float) -> np.ndarray:
    """The container's wall and floor material: outside the interior, above :data:`WALL_LEVEL` of the contrast.

    Parameters
    ----------
    raw : (nz, ny, nx) ndarray
        Grey values.
    mask : (nz, ny, nx) bool ndarray
        Container interior.
    air, rod : float
        Grey levels of air and rod material.

    Returns
    -------
    (nz, ny, nx) bool ndarray
    """
    return ~mask & (raw > air + WALL_LEVEL * (rod - air))


def material_voxels(labels: np.ndarray, n: int, *, binary: np.ndarray, mask: np.ndarray | None, width: int,
                    spacing: Sequence[float], walls: np.ndarray | None = None, center: np.ndarray | None = None,
                    axis: np.ndarray | None = None, mid_half: np.ndarray | None = None) -> MaterialVoxels:
    """The voxels each rod's material and levels are read from (:func:`material_volumes`).

    Parameters
    ----------
    labels, n, binary, mask, width, spacing
        As :func:`material_volumes`.
    walls : bool ndarray, optional
        Voxels of the container's wall and floor, which then compete with
        the rods for the voxels between them (grown as label ``n + 1``).
    center, axis, mid_half : ndarray, optional
        With all three, each rod's axis voxels are those of its middle section.

    Returns
    -------
    MaterialVoxels
    """
    # far, then the axis voxels, then the grown labels: fewer slab-sized arrays at a time
    solid = binary if mask is None else binary | ~mask
    far = distance_map(~solid, (1.0, 1.0, 1.0)) > width + 1.0
    del solid
    depth = distance_map(labels > 0, (1.0, 1.0, 1.0))
    deep = np.nonzero(depth >= max(float(depth.max(initial=0.0)) - AXIS_BAND, 1.0))
    # each rod's axis voxels as indices in the slab (masks of the boxes of long rods add up to bytes per voxel)
    axes = [None if sl is None else tuple(q + b.start for q, b in zip(_core(labels[sl] == i + 1, depth[sl]), sl))
            for i, sl in enumerate(ndimage.find_objects(labels, max_label=n))]
    del depth
    seeds = labels
    if walls is not None:
        seeds = labels.copy()
        seeds[walls] = n + 1
    grown = grown_labels(seeds, width)
    del seeds
    boxes = [None if sl is None else tuple(slice(max(q.start - PAD, 0), q.stop + PAD) for q in sl)
             for sl in ndimage.find_objects(grown, max_label=n)]
    # a rod's label lies in its grown label: its axis voxels as indices in the box of that
    cores = [None if box is None else (box, tuple(q - b.start for q, b in zip(axes[i], box)))
             for i, box in enumerate(boxes)]
    if center is not None and axis is not None and mid_half is not None:
        # the model's rods end where the found lengths do: the axis voxels of the middle sections only
        sp = np.asarray(spacing, dtype=np.float64)
        cores = [c if c is None else (c[0], _middle(c[1], c[0], center[i], axis[i], mid_half[i], sp))
                 for i, c in enumerate(cores)]
    return MaterialVoxels(far, deep, grown, boxes, cores)


def material_volumes(raw: np.ndarray, labels: np.ndarray, n: int, *, binary: np.ndarray, mask: np.ndarray | None,
                     width: int, air: float, rod: float, spacing: Sequence[float], deficit: float = 1.0,
                     center: np.ndarray | None = None, axis: np.ndarray | None = None,
                     model: np.ndarray | None = None, container: np.ndarray | None = None,
                     mid_half: np.ndarray | None = None,
                     voxels: MaterialVoxels | None = None) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Material volume (mm^3) of labels ``1..n``: calibrated grey summed over each grown label.

    Parameters
    ----------
    raw : (nz, ny, nx) ndarray
        Grey values (not smoothed).
    labels : (nz, ny, nx) int ndarray
        The rods' labels.
    n : int
        Highest label.
    binary : bool ndarray
        Rod material inside the container (air lies away from it).
    mask : bool ndarray or None
        Container interior; outside it is neither air nor rod.
    width : int
        Growth of the labels (voxels), the PSF's reach.
    air, rod : float
        Grey levels for a slab with too few axis or far voxels to measure its own
        (a rod with too few of its own takes the slab's).
    deficit : float
        Share of the rod's contrast on its axis (``fit_blur``'s ``deficit``):
        the rod level is the axis voxels' mean over it.
    spacing : (dz, dy, dx)
        Voxel size in mm.
    center, axis : (n, 3) ndarray, optional
        Each rod's centre (mm, voxel ``k`` centred at ``(k + 1/2) d``) and unit
        axis, image order: with them, the axial variance of the material too.
    model : (nz, ny, nx) ndarray, optional
        The found rods imaged through the fitted PSF
        (:func:`.forward.rods_model`): each rod's deficit is its mean over
        the rod's axis voxels (:func:`core_deficits`), in place of
        `deficit`.
    container : (nz, ny, nx) ndarray, optional
        With `model`: the container's blurred image in grey values above the
        air (its contrast times its blurred share of each voxel). The
        deficits and expected grey values then hold it, and each voxel's
        material is split between the rods and the container in proportion
        to their grey values (a rod's image times its contrast): a rod's
        blur carried into the floor or wall stays its own, the container's
        carried to the rod does not. The rods' contrast is solved for with
        the container's part of their deepest voxels taken out (the levels
        read off the histogram sit below the rod material once the blur
        reaches the rods' axes: 0.73 of it at 2 voxels and 8 voxels per
        diameter, which made the container's share a third too large).
    mid_half : (n,) ndarray, optional
        With `model`, `center` and `axis`: half the length (mm) of each rod's
        middle section, where its level and deficit are read (the model's
        ends lie where the found lengths put them).
    voxels : MaterialVoxels, optional
        The voxels read (:func:`material_voxels` of the same labels and
        options): for a second pass over the same labels with another model.

    Returns
    -------
    volume : (n,) ndarray
        NaN for labels with no voxels.
    var_axial : (n,) ndarray
        Only with `center` and `axis`: the variance (mm^2) of the material along
        the rod's axis. The PSF adds its own variance to it (a convolution adds
        the variances), and the label's threshold does not enter.
    """
    split = model is not None and container is not None
    if voxels is None:
        voxels = material_voxels(labels, n, binary=binary, mask=mask, width=width, spacing=spacing,
                                 walls=None if mask is None or split else wall_voxels(raw, mask, air=air, rod=rod),
                                 center=center if model is not None else None, axis=axis, mid_half=mid_half)
    far, deep, grown, boxes, cores = voxels
    vvox = float(np.prod(spacing))
    # as unclip, box by box (a float64 copy of the slab would be 8 bytes a voxel): the clipped voxels first
    # count as the mean of clipped air, then as the mean below the clip of the model's expected grey value
    clip = clip_stats(raw, raw[far])
    floor = None if clip is None else clipped_mean(np.float64(clip[1]), clip[0], clip[2])

    def unclipped(sel, levels=None, *, source=raw):
        """``source[sel]`` as float64, its clipped voxels given their mean (from the model with `levels`)."""
        r = source[sel]
        g = r.astype(np.float64)
        if clip is not None:
            low = r == clip[0]
            if levels is None:
                g[low] = floor
            else:
                expected = levels[0] + (levels[1] - levels[0]) * np.asarray(model[sel][low], dtype=np.float64)
                if split:
                    expected += container[sel][low]
                g[low] = clipped_mean(expected, clip[0], clip[2])
        return g

    def mean_unclipped(sel):
        """``unclipped(sel).mean()``, a block of it at a time."""
        r = raw[sel]
        return _pairwise_sum(lambda lo, hi: unclipped(slice(lo, hi), source=r), r.size) / r.size

    # the slab's air level from its far air, then its rod level from its deepest voxels above that air (above
    # the given air, a histogram's peak that sits above the far air's in a clipped scan, the rod level came out
    # low by the difference times 1 / deficit - 1)
    if np.count_nonzero(far) >= MIN_VOXELS:
        air = mean_unclipped(far)
    if deep[0].size >= MIN_VOXELS:
        excess_deep = mean_unclipped(deep) - air - (float(container[deep].mean()) if split else 0.0)
        d_deep = deficit if model is None else float(model[deep].mean())
        # a model that misses the deepest voxels (no rod imaged there) leaves the probe's deficit
        rod = air + excess_deep / (d_deep if d_deep > MIN_DEFICIT else deficit)
    # with the rods' image, each clipped voxel is given the mean below the clip of its own expected
    # grey value (a rim voxel's is above the air's, which unclip gave it)
    levels = (air, rod) if model is not None and clip is not None and rod > air else None
    var = np.full(n, np.nan)
    sp = np.asarray(spacing, dtype=np.float64)
    deficits = np.full(n, deficit) if model is None else core_deficits(
        model, cores, container if split else None, contrast=rod - air)
    air_i = np.full(n, np.nan)
    contrast = np.full(n, np.nan)   # each rod's own, NaN where it has too few axis voxels to read one
    weight = np.zeros(n)
    excess = np.full(n, np.nan)     # the calibrated grey summed over the grown label, less its air
    for i, box in enumerate(boxes):
        if box is None:
            continue
        g = unclipped(box, levels)
        mine = grown[box] == i + 1
        core = cores[i][1]
        a = far[box]
        air_i[i] = float(g[a].mean()) if np.count_nonzero(a) >= MIN_VOXELS else air
        rod_i = air_i[i] + (float(g[core].mean()) - air_i[i]) / deficits[i] if core[0].size >= MIN_VOXELS else rod
        if not rod_i > air_i[i]:
            rod_i, air_i[i] = rod, air
        elif core[0].size >= MIN_VOXELS:
            contrast[i], weight[i] = rod_i - air_i[i], core[0].size
        if split:
            # the rod's share of each voxel's material, by its grey value (image times contrast) and the container's
            rods = (rod_i - air_i[i]) * model[box][mine]
            wall = container[box][mine]
            share = np.ones(rods.shape)
            np.divide(rods, rods + wall, out=share, where=wall > SHARE_FLOOR * (rod_i - air_i[i]))
            g[mine] = air_i[i] + (g[mine] - air_i[i]) * share
        excess[i] = float(g[mine].sum(dtype=np.float64)) - air_i[i] * np.count_nonzero(mine)
        if center is not None:
            var[i] = _axial_variance(g, mine, box, (air_i[i], rod_i), center[i], axis[i], sp)   # free of the contrast
    if center is not None:
        contrast = contrast_field(contrast, weight, center, extent=np.asarray(raw.shape) * sp, fallback=rod - air_i)
    else:
        contrast = np.where(np.isfinite(contrast), contrast, rod - air_i)
    out = excess / contrast * vvox
    return out if center is None else (out, var)


def slab_basis(z: ArrayLike, y: ArrayLike, x: ArrayLike) -> np.ndarray:
    """The smooth level terms over a slab, ``1, z, y, x, y^2, x^2`` (coordinates in [-1, 1]).

    Cupping about any axis parallel to z, and a linear drift, are in them.

    Parameters
    ----------
    z, y, x : (m,) array_like
        Positions in the slab scaled to [-1, 1].

    Returns
    -------
    (m, 6) float64 ndarray
    """
    z, y, x = (np.asarray(q, dtype=np.float64) for q in (z, y, x))
    return np.stack([np.ones(z.shape), z, y, x, y * y, x * x], axis=1)


def contrast_field(contrast: np.ndarray, weight: np.ndarray, center: np.ndarray, *, extent: Sequence[float],
                   fallback: np.ndarray) -> np.ndarray:
    """Each rod's contrast (rod level less air) from a smooth field fitted to all the rods' own.

    A rod's own contrast, read from its few hundred axis voxels through its
    model deficit, scatters by several per cent at a blur of 2 voxels (the
    noise, and its deficit's error), and a rod's material goes as its
    inverse. The contrast is the material's and the scanner's: smooth across
    the slab (cupping, drift). The field is :func:`slab_basis` (the forward
    fit's levels), fitted by least squares weighted by the axis voxels, rods beyond
    :data:`TRIM_WIDTHS` robust widths left out (three rounds): cupping about
    any axis parallel to z and a linear drift are in it. With fewer than
    :data:`MIN_FIELD_RODS` rods it is one level, their trimmed weighted mean; with
    fewer than :data:`MIN_LEVEL_RODS`, each rod keeps its own.

    Parameters
    ----------
    contrast : (n,) ndarray
        Each rod's own contrast, NaN where it has none.
    weight : (n,) ndarray
        Its axis voxels (the inverse of its variance, up to a factor).
    center : (n, 3) ndarray
        Rod centres, mm, image order, in the slab.
    extent : (3,) sequence of float
        The slab's size, mm (image order).
    fallback : (n,) ndarray
        The contrast of a rod without its own when there is no field.

    Returns
    -------
    (n,) ndarray
        The contrast of each rod (NaN only where `fallback` is NaN and no
        field was fitted).
    """
    contrast = np.asarray(contrast, dtype=np.float64)
    own = np.isfinite(contrast) & (np.asarray(weight) > 0) & np.isfinite(center).all(axis=1)
    if np.count_nonzero(own) < MIN_LEVEL_RODS:
        return np.where(np.isfinite(contrast), contrast, fallback)
    q = np.nan_to_num(center / np.asarray(extent, dtype=np.float64)) * 2.0 - 1.0
    basis = slab_basis(*q.T)
    if np.count_nonzero(own) < MIN_FIELD_RODS:
        basis = basis[:, :1]
    keep = own.copy()
    for _ in range(3):
        w = np.sqrt(weight[keep])
        coef = np.linalg.lstsq(basis[keep] * w[:, None], contrast[keep] * w, rcond=None)[0]
        field = basis @ coef
        rel = contrast / field - 1.0
        spread = max(1.4826 * float(np.median(np.abs(rel[keep]))), MIN_SPREAD)
        nxt = own & (np.abs(rel) <= TRIM_WIDTHS * spread)
        if np.count_nonzero(nxt) < MIN_LEVEL_RODS or np.array_equal(nxt, keep):
            break
        keep = nxt
    ok = np.isfinite(field) & (field > 0)
    return np.where(ok, field, np.where(np.isfinite(contrast), contrast, fallback))


def _pairwise_sum(values: Callable[[int, int], np.ndarray], n: int) -> float:
    """The sum of ``values(0, n)`` as numpy sums a float64 array (pairwise), :data:`SUM_BLOCK` values at a time.

    numpy halves a sum of more than 128 values (the first half a multiple
    of 8) and adds the halves' sums; so does this down to blocks of at most
    :data:`SUM_BLOCK`, each summed by numpy: the same additions in the same
    order, without the whole array.
    """
    if n <= SUM_BLOCK:
        return float(np.add.reduce(values(0, n)))
    half = n // 2
    half -= half % 8
    return _pairwise_sum(values, half) + _pairwise_sum(lambda lo, hi: values(half + lo, half + hi), n - half)


def _middle(core: tuple, box: tuple, c: np.ndarray, u: np.ndarray, half: float, sp: np.ndarray) -> tuple:
    """The voxels of `core` (indices in `box`) within `half` (mm) of the centre `c` along `u`; all if fewer than
    MIN_VOXELS."""
    kk, jj, ii = core
    t = (((kk + box[0].start + 0.5) * sp[0] - c[0]) * u[0] + ((jj + box[1].start + 0.5) * sp[1] - c[1]) * u[1]
         + ((ii + box[2].start + 0.5) * sp[2] - c[2]) * u[2])
    inner = np.abs(t) < half
    if np.count_nonzero(inner) < MIN_VOXELS:
        return core
    return kk[inner], jj[inner], ii[inner]


def _core(own: np.ndarray, depth: np.ndarray) -> tuple:
    """A rod's axis voxels as indices (raster order): those of its label `own` within :data:`AXIS_BAND` of its deepest
    (`depth`)."""
    return np.nonzero(own & (depth >= max(float(depth[own].max(initial=0.0)) - AXIS_BAND, 1.0)))


def _axial_variance(g, mine, box, levels, c, u, sp):
    """Variance (mm^2) along `u` of the calibrated material of the voxels `mine` of a box."""
    kk, jj, ii = np.nonzero(mine)
    f = (g[kk, jj, ii] - levels[0]) / (levels[1] - levels[0])
    t = (((kk + box[0].start + 0.5) * sp[0] - c[0]) * u[0] + ((jj + box[1].start + 0.5) * sp[1] - c[1]) * u[1]
         + ((ii + box[2].start + 0.5) * sp[2] - c[2]) * u[2])
    w = float(f.sum())
    if not w > 0:
        return float("nan")
    m1 = float(f @ t) / w
    return float(f @ (t * t)) / w - m1 * m1


def material_length(var_axial: ArrayLike, axis: ArrayLike, diameter: ArrayLike, *, blur: float,
                    spacing: Sequence[float], shape: str) -> np.ndarray:
    """Rod lengths (mm) from the material's axial variance, the PSF's own variance taken off.

    A Gaussian PSF of width `blur` voxels adds ``sum_k (blur d_k u_k)^2`` to
    the variance along the unit axis ``u`` (``d`` the voxel size);
    the rest is the rod's, ``L^2 / 12`` for a cylinder
    (:func:`~.geometry.length_from_variance`, with the caps of a
    spherocylinder of the given `diameter`). NaN where the variance or the
    blur is not known.

    Parameters
    ----------
    var_axial : (n,) array_like
        Material variance along each axis, mm^2 (:func:`material_volumes`).
    axis : (n, 3) array_like
        Unit axes, image order.
    diameter : (n,) array_like
        mm.
    blur : float
        PSF width, voxels.
    spacing : (dz, dy, dx) sequence of float
        Voxel size, mm.
    shape : {'cylinder', 'spherocylinder'}

    Returns
    -------
    (n,) float64 ndarray
        mm.
    """
    var = np.asarray(var_axial, dtype=np.float64)
    if not math.isfinite(blur):
        return np.full(var.shape, np.nan)
    sp = np.asarray(spacing, dtype=np.float64)
    psf = (blur ** 2) * ((np.asarray(axis, dtype=np.float64) * sp) ** 2).sum(axis=-1)
    with np.errstate(invalid="ignore"):
        return length_from_variance(var - psf, 0.5 * np.asarray(diameter, dtype=np.float64), shape)


def diameter_from_volume(volume: ArrayLike, length: ArrayLike, shape: str) -> np.ndarray:
    """The diameter of a rod of `length` and material `volume` (cylinder, or spherocylinder with caps).

    A spherocylinder of radius ``a`` and end-to-end length ``L`` holds
    ``pi a^2 L - 2/3 pi a^3``; solved by Newton's method from the cylinder's ``a``.
    It is at least as long as it is wide: more material than the sphere of
    diameter ``L`` makes it a sphere, of the diameter that holds the material
    (its length is then short, as a sphere's axial variance in noise reads
    about half the time; the caller takes ``max(L, D)``).

    Parameters
    ----------
    volume : array_like
        mm^3 (negative counts as 0).
    length : array_like
        End-to-end length, mm.
    shape : {'cylinder', 'spherocylinder'}

    Returns
    -------
    float64 ndarray
        mm; a spherocylinder's at most `length` unless the material is more than its sphere's.
    """
    volume = np.asarray(volume, dtype=np.float64)
    length = np.asarray(length, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.sqrt(np.maximum(volume, 0.0) / (np.pi * length))
        if shape == "spherocylinder":
            for _ in range(30):
                f = np.pi * a * a * length - 2.0 / 3.0 * np.pi * a ** 3 - volume
                df = 2.0 * np.pi * a * length - 2.0 * np.pi * a * a
                a = np.where(df > 0, a - f / df, a)
            sphere = np.cbrt(0.75 * np.maximum(volume, 0.0) / np.pi)
            a = np.where(sphere > 0.5 * length, sphere, np.minimum(a, 0.5 * length))
    return 2.0 * a


def core_deficits(model: np.ndarray, cores: list, container: np.ndarray | None = None, *,
                  contrast: float = 1.0) -> np.ndarray:
    """Each rod's deficit: the blurred model's mean over its core voxels, outliers set to the median.

    Parameters
    ----------
    model : (nz, ny, nx) ndarray
        The found rods through the fitted PSF (:func:`.forward.rods_model`).
    cores : list of (box, indices) or None
        Each rod's core voxels: a box of slices and the tuple of their
        indices there; None for a rod without.
    container : (nz, ny, nx) ndarray, optional
        The container's blurred image in grey values above the air: over
        `contrast` (the rods'), added to `model`.
    contrast : float
        The rods' contrast (rod level less air).

    Returns
    -------
    (n,) ndarray
        In (0, 1]; NaN for a rod without core voxels. A rod whose model
        misses its own core (joined, broken or bent rods) by more than three
        robust widths of the rest takes the median.
    """
    out = np.full(len(cores), np.nan)
    for i, c in enumerate(cores):
        v = None if c is None else model[c[0]][c[1]]
        if v is not None and v.size:
            out[i] = float(np.mean(v))
            if container is not None:
                out[i] += float(np.mean(container[c[0]][c[1]])) / contrast
    ok = np.isfinite(out)
    if ok.sum() >= 5:
        med = float(np.median(out[ok]))
        mad = 1.4826 * float(np.median(np.abs(out[ok] - med)))
        out[ok & (np.abs(out - med) > 3.0 * max(mad, 0.005))] = med
    return np.clip(out, 0.05, 1.0)

