"""The found rods imaged again: their registration, the PSF width and each rod's axis deficit.

A thin rod's axis voxels never reach the pure rod level once the blur
reaches them, and in a packing its neighbours' blur adds to them. Both are
in the image of the found rods themselves: their partial volumes
(:mod:`xraypack.synth.rasterise`, the renderer of the synthetic volumes)
through a Gaussian PSF. The model is fitted to the grey values over the
rods' middle sections (the ends are where the found lengths err), with
levels linear in the model and smooth across the slab (so cupping and drift
do not enter), leaving out the worst-fitting rods and, in a
scan clipped at its lowest grey value, the voxels the model puts within
two noise widths of it:

1. the PSF width at the labels' rods, with a common scale of their
   diameters (the two trade off), on the best-fitting 30 % of the rods (the
   others' errors dilute the fitted contrast and pull the width low);
2. each rod moved across its axis (Gauss-Newton on its own voxels, the
   model's gradient as the Jacobian), twice: the labels' centres err by a
   fifth of a voxel at a blur of 1.5 voxels, which the PSF width would
   otherwise absorb (a tilt fitted the same way, on the middle sections,
   made the axes of short rods at 6 voxels per diameter worse: the axes are
   fitted over the rods' whole length by :func:`.axisfit.fit_axes`);
3. the PSF width and the diameters' scale again, at the registered rods.

Each rod's deficit is then the model's mean over the voxels its rod level is
read from (:func:`.material.core_deficits`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import scipy.fft
from scipy import ndimage, optimize

from ..synth.grid import Grid
from .distance import available_threads, distance_map
from .material import grown_labels, slab_basis
from ..synth.rasterise import RodArrays, render_slab

if TYPE_CHECKING:
    from collections.abc import Sequence

__all__ = ["pooled_diameters", "MIN_POOLED", "OWN_SIZE", "mid_section", "rods_image", "rods_model", "fit_psf",
           "register_rods", "forward_fit",
           "MID_MARGIN", "KEEP_SHARE", "MIN_KEPT", "DROP_SHARE", "MAX_FIT_VOXELS", "SIGMA_BOUNDS", "WIDEN", "MAX_SHIFT", "CLIP_NOISE"]

#: Voxels kept clear of each rod's ends in the PSF fit (the found lengths err there).
MID_MARGIN = 3.0
#: Share of the rods, the best fitting, the PSF width is fitted on. The labels' errors (centres, axes, lengths,
#: diameters) dilute the fitted contrast, and the width follows it low: at a blur of 1.5 voxels all rods read
#: 1.38 where their true sizes read 1.50, the best-fitting 30 % 1.49.
KEEP_SHARE = 0.3
#: Least rods kept in the PSF fit; but the worst-fitting fifth (DROP_SHARE: joined, broken or bent rods) never.
MIN_KEPT = 20
DROP_SHARE = 0.2
#: Voxels fitted at most (a regular subsample beyond).
MAX_FIT_VOXELS = 200_000
#: Side (voxels) of the central box of a slab the PSF width is fitted on.
FIT_BOX = 128
#: Sub-voxels per edge of the model's partial volumes (the PSF smooths what finer ones would add).
SUPERSAMPLE = 2
#: Range of PSF widths searched, voxels; a second fit searches within a factor BRACKET of the first.
BRACKET = 1.3
SIGMA_BOUNDS = (0.3, 4.0)
#: Relative widening of the rods' image whose weight gives their diameter scale (linear over a few per cent).
WIDEN = 0.04
#: Diameter scales kept (outside, the labels' diameters stay).
SCALE_BOUNDS = (0.85, 1.15)
#: Largest move (voxels) of a rod's registration; a larger one is not made.
MAX_SHIFT = 0.75
#: Noise widths above a clipped scan's lowest grey value below which the model's voxels are not fitted.
CLIP_NOISE = 2.0
#: Voxels from the container's inner surface within which a rod's voxels keep it from being moved.
WALL_CLEARANCE = 2.0
#: Share of a rod's voxels outside the fitted region above which it is not moved.
MAX_UNSEEN = 0.05
#: Least voxels of a rod's middle section that move it.
MIN_ROD_VOXELS = 50
#: Least fitted rods whose diameters are pooled (:func:`pooled_diameters`), and the deviation from their median
#: (in their error and true spread) beyond which a rod is of another size and keeps its own.
MIN_POOLED = 10
OWN_SIZE = 3.0
#: Times a size's rods are chosen again with their own median and spread.
SIZE_ROUNDS = 3


def rods_image(center: np.ndarray, axis: np.ndarray, length: np.ndarray, diameter: np.ndarray, *,
               shape: Sequence[int], spacing: Sequence[float], capsule: bool) -> np.ndarray:
    """Partial volume of the rods in every voxel of a box (float32, overlaps clipped at 1).

    Parameters
    ----------
    center : (n, 3) ndarray
        Centres, mm, image order ``(z, y, x)``, voxel ``k`` centred at ``(k + 1/2) d``.
    axis : (n, 3) ndarray
        Unit axes, image order.
    length, diameter : (n,) ndarray
        End-to-end lengths and diameters, mm; rods with a non-finite or
        non-positive one are left out.
    shape : (nz, ny, nx)
        The box.
    spacing : (dz, dy, dx)
        Voxel size, mm.
    capsule : bool
        Spherocylinders (else flat-ended cylinders).

    Returns
    -------
    (nz, ny, nx) float32 ndarray
    """
    shape = tuple(int(s) for s in shape)
    out = np.zeros(shape, dtype=np.float32)
    ok = (np.isfinite(center).all(axis=1) & np.isfinite(axis).all(axis=1) & np.isfinite(length)
          & np.isfinite(diameter) & (length > 0) & (diameter > 0))
    if not ok.any():
        return out
    c, u = center[ok][:, ::-1].astype(np.float64), axis[ok][:, ::-1].astype(np.float64)
    a, L = 0.5 * diameter[ok].astype(np.float64), length[ok].astype(np.float64)
    half = np.maximum(0.5 * L - a, 0.0) if capsule else 0.5 * L
    reach = a + half * np.abs(u[:, 2])
    rods = RodArrays(centers=np.ascontiguousarray(c), axes=np.ascontiguousarray(u), half=half, radius=a,
                     capsule=bool(capsule), z_lo=c[:, 2] - reach, z_hi=c[:, 2] + reach,
                     index=np.arange(c.shape[0]))
    grid = Grid(shape=shape, voxel_size=tuple(float(s) for s in spacing), origin=(0.0, 0.0, 0.0))
    render_slab(rods, grid, 0, shape[0], out, supersample=SUPERSAMPLE)
    return out


def _one_size(d: np.ndarray, se2: np.ndarray, among: np.ndarray) -> tuple[np.ndarray, dict]:
    """The rods of `among` of the size most of them have: ``(group, info)``.

    The group starts as the densest window of ``OWN_SIZE`` errors either side (a median of a mixture can lie between
    its sizes), and is chosen again with its own median and spread :data:`SIZE_ROUNDS` times.
    """
    x = np.sort(d[among])
    reach = OWN_SIZE * float(np.sqrt(np.median(se2[among])))
    count = np.searchsorted(x, x + reach, side="right") - np.searchsorted(x, x - reach, side="left")
    centre = x[int(np.argmax(count))]
    group = among & (np.abs(d - centre) <= reach)
    for _ in range(SIZE_ROUNDS):
        med = float(np.median(d[group]))
        spread = 1.4826 * float(np.median(np.abs(d[group] - med)))
        error = float(np.sqrt(np.median(se2[group])))
        tau2 = max(spread * spread - error * error, 0.0)
        # a rod further from the median than OWN_SIZE of its error and the spread is of another size
        group = among & (np.abs(d - med) <= OWN_SIZE * np.sqrt(se2 + tau2))
        if np.count_nonzero(group) < MIN_POOLED:
            break
    return group, {"median": med, "spread": spread, "error": error, "tau": math.sqrt(tau2)}


def pooled_diameters(diameter: np.ndarray, se: np.ndarray) -> tuple[np.ndarray, dict]:
    """The rods' diameters drawn towards their common size by as much as their own errors ask (empirical Bayes).

    A rod's diameter fitted to its own blurred image errs by about a per cent
    at a blur of half its radius (it trades off with the rod's contrast), and
    a model of rods that scatter so images the PSF too narrow (the errors of
    both sides do not cancel). The rods of one size are those within
    :data:`OWN_SIZE` times ``sqrt(se^2 + tau^2)`` of their median (from the
    densest window of the diameters), where
    ``tau``, the spread of their diameters over their errors, is their true
    spread (found again on the rods so kept, :data:`SIZE_ROUNDS` times):
    each of them is moved towards the median by the share
    ``se^2 / (se^2 + tau^2)`` (all the way for rods of one size). The
    others are sorted the same way among themselves (a mixture of sizes),
    and a size held by fewer than :data:`MIN_POOLED` rods keeps its own.

    Parameters
    ----------
    diameter, se : (n,) ndarray
        The fitted diameters and their standard errors (NaN: not fitted; kept).

    Returns
    -------
    diameter : (n,) ndarray
    info : dict
        Of the size most rods have: ``median``, ``spread`` (robust),
        ``error`` (the median standard error) and ``tau`` (the true spread),
        mm, NaN with no size of :data:`MIN_POOLED` rods; ``sizes``, the
        sizes pooled.
    """
    d = np.asarray(diameter, dtype=np.float64)
    se = np.asarray(se, dtype=np.float64)
    ok = np.isfinite(d) & np.isfinite(se) & (se > 0)
    se2 = np.where(ok, se, 1.0) ** 2
    out = d.copy()
    info = {**dict.fromkeys(("median", "spread", "error", "tau"), math.nan), "sizes": 0}
    left, most = ok.copy(), 0
    while np.count_nonzero(left) >= MIN_POOLED:
        group, size = _one_size(d, se2, left)
        k = np.count_nonzero(group)
        if k < MIN_POOLED:
            break
        tau2 = size["tau"] ** 2
        out[group] = size["median"] + tau2 / (tau2 + se2[group]) * (d[group] - size["median"])
        left &= ~group
        info["sizes"] += 1
        if k > most:
            most = k
            info.update(size)
    return out, info


def mid_section(length: np.ndarray, diameter: np.ndarray, blur: float, voxel: float) -> np.ndarray:
    """Half the length (mm) of each rod's middle section: its half length less its radius and the PSF's reach.

    Parameters
    ----------
    length, diameter : (n,) ndarray
        mm.
    blur : float
        PSF width, voxels (NaN: one voxel).
    voxel : float
        Largest voxel edge, mm.

    Returns
    -------
    (n,) ndarray
        mm (zero or negative where the rod has no middle section).
    """
    reach = 3.0 * (blur if math.isfinite(blur) else 1.0) * voxel
    return 0.5 * np.asarray(length, dtype=np.float64) - 0.5 * np.asarray(diameter, dtype=np.float64) - reach


def rods_model(center: np.ndarray, axis: np.ndarray, length: np.ndarray, diameter: np.ndarray, *,
               shape: Sequence[int], spacing: Sequence[float], capsule: bool, sigma: float) -> np.ndarray:
    """:func:`rods_image` through a Gaussian PSF of width `sigma` (voxels).

    Parameters
    ----------
    center, axis, length, diameter, shape, spacing, capsule
        As :func:`rods_image`.
    sigma : float
        PSF width, voxels.

    Returns
    -------
    (nz, ny, nx) float32 ndarray
    """
    image = rods_image(center, axis, length, diameter, shape=shape, spacing=spacing, capsule=capsule)
    return ndimage.gaussian_filter(image, sigma)


def _basis(idx: np.ndarray, shape) -> np.ndarray:
    """Smooth level basis at flat indices `idx`: 1, z, y, x, y^2, x^2 (box coordinates in [-1, 1])."""
    k, j, i = np.unravel_index(idx, shape)
    return slab_basis(*((q / max(n - 1, 1)) * 2.0 - 1.0 for q, n in zip((k, j, i), shape)))


def _grey(raw: np.ndarray, idx: np.ndarray, background: np.ndarray | None) -> np.ndarray:
    """Grey values at flat indices `idx`, less a `background` image's."""
    g = raw.reshape(-1)[idx].astype(np.float64)
    if background is not None:
        g -= background.reshape(-1)[idx].astype(np.float64)
    return g


def _in_middle(t: np.ndarray, length, sp: np.ndarray) -> np.ndarray:
    """Voxels at axial coordinate `t` (mm) more than :data:`MID_MARGIN` voxels from their rod's ends."""
    return np.abs(t) < 0.5 * length - MID_MARGIN * float(sp.max())


def _clip_floor(raw: np.ndarray) -> float:
    """The scan's lowest grey value when a share of its voxels (1 in 1000) sits on it (clipped), else -inf."""
    sample = raw.reshape(-1)[:: max(raw.size // 1_000_000, 1)]
    lo = float(sample.min(initial=0.0))
    return lo if np.count_nonzero(sample == lo) > 1e-3 * sample.size else -math.inf


class _Voxels:
    """The voxels a fit uses: flat indices, their rod, grey value and level basis, and which are kept."""

    def __init__(self, raw, grown, center, axis, length, spacing, where, background=None):
        lab = grown.reshape(-1)
        # the width from a central box (FIT_BOX a side); its model is filtered with a margin of the widest kernel
        central = tuple(slice(max(0, (n - FIT_BOX) // 2), max(0, (n - FIT_BOX) // 2) + min(n, FIT_BOX))
                        for n in raw.shape)
        margin = int(math.ceil(4.0 * SIGMA_BOUNDS[1]))   # scipy's Gaussian reaches 4 sigma
        self.box = tuple(slice(max(0, c.start - margin), min(n, c.stop + margin)) for c, n in zip(central, raw.shape))
        # reflected planes where the box meets the slab's faces, so that every central voxel has the margin
        self.pad = tuple((margin - (c.start - b.start), margin - (b.stop - c.stop)) for c, b in zip(central, self.box))
        # the labelled voxels of the central box (raster order), as flat indices of the slab
        sub = grown[central] > 0
        if where is not None:
            sub &= where[central]
        idx = np.ravel_multi_index(tuple(q + b.start for q, b in zip(np.nonzero(sub), central)), raw.shape)
        if idx.size > MAX_FIT_VOXELS:
            idx = idx[:: idx.size // MAX_FIT_VOXELS + 1]
        rod = lab[idx].astype(np.int64) - 1
        sp = np.asarray(spacing, dtype=np.float64)
        pos = (np.stack(np.unravel_index(idx, raw.shape), axis=1) + 0.5) * sp
        t = np.einsum("ij,ij->i", pos - center[rod], axis[rod])
        mid = _in_middle(t, length[rod], sp)
        self.idx, self.rod, self.n_rods = idx[mid], rod[mid], len(length)
        k = np.unravel_index(self.idx, raw.shape)
        self.lidx = np.ravel_multi_index(tuple(q - b.start for q, b in zip(k, self.box)),
                                         tuple(b.stop - b.start for b in self.box))
        self.y = _grey(raw, self.idx, background)
        self.B = _basis(self.idx, raw.shape)
        self.keep = np.ones(self.idx.size, dtype=bool)
        self.floor = _clip_floor(raw)

    def solve(self, model: np.ndarray, *, local: bool = False,
              wider: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(prediction, coef)``: the levels fitted to the kept voxels for the blurred `model` (of `box` if `local`).

        With `wider` (of `box`: the blurred change of the model when its rods
        are :data:`WIDEN` wider), its weight is a 13th coefficient.
        """
        m = model.reshape(-1)[self.lidx if local else self.idx].astype(np.float64)
        cols = [self.B, self.B * m[:, None]]
        if wider is not None:
            cols.append(wider.reshape(-1)[self.lidx].astype(np.float64)[:, None])
        A = np.concatenate(cols, axis=1)
        Ak = A[self.keep]
        # normal equations (12 unknowns): a fraction of lstsq's time on these sizes
        coef = np.linalg.lstsq(Ak.T @ Ak, Ak.T @ self.y[self.keep], rcond=None)[0]
        return A @ coef, coef

    def select(self, model: np.ndarray, rods: np.ndarray | None = None) -> None:
        """Keep all but the worst-fitting rods (and those not in `rods`) and the voxels the model (of `box`) puts near a clipped floor."""
        self.keep[:] = True if rods is None else rods[self.rod]
        pred, _ = self.solve(model, local=True)
        res = pred - self.y
        noise = float(np.sqrt(np.mean(res * res)))
        cnt = np.bincount(self.rod, minlength=self.n_rods)
        msr = np.bincount(self.rod, res * res, minlength=self.n_rods) / np.maximum(cnt, 1)
        keep = (pred > self.floor + CLIP_NOISE * noise) & self.keep
        cnt = np.bincount(self.rod[keep], minlength=self.n_rods)
        if np.count_nonzero(cnt) >= 5:
            present = msr[cnt > 0]
            kept = min(max(KEEP_SHARE * present.size, MIN_KEPT), (1.0 - DROP_SHARE) * present.size)
            keep &= ~(msr > np.quantile(present, kept / present.size))[self.rod]
        self.keep = keep


class _Blurred:
    """A box's image through a Gaussian PSF of any width, from one Fourier transform of it.

    The transform is periodic: the box's margin (``_Voxels.box``) holds the wrap, and
    `pad` planes reflected at the slab's faces (scipy's ``reflect``) give it there.
    """

    def __init__(self, image: np.ndarray, pad: tuple):
        a = np.pad(np.asarray(image, dtype=np.float32), pad, mode="symmetric")
        self.shape, self.crop = a.shape, tuple(slice(lo, n - hi) for (lo, hi), n in zip(pad, a.shape))
        self.workers = available_threads()
        self.f = scipy.fft.rfftn(a, workers=self.workers)

    def __call__(self, sigma: float) -> np.ndarray:
        """The box's image through a PSF of `sigma` voxels (float32, the box's shape)."""
        f = ndimage.fourier_gaussian(self.f, sigma, n=self.shape[-1])
        return scipy.fft.irfftn(f, s=self.shape, workers=self.workers)[self.crop]


def fit_psf(image: np.ndarray, vox: _Voxels, *, start: float, narrow: bool = False,
            rods: np.ndarray | None = None, wide: np.ndarray | None = None) -> dict:
    """The Gaussian PSF width that images the found rods (`image`) into the grey values of `vox` best.

    Parameters
    ----------
    image : ndarray
        The rods' partial volumes over ``vox.box`` (:func:`box_image`).
    vox : _Voxels
        The voxels fitted (their grey values).
    start : float
        PSF width (voxels) at which the rods and voxels fitted are chosen.
    narrow : bool
        Search within a factor :data:`BRACKET` of `start` (else all of
        :data:`SIGMA_BOUNDS`).
    rods : (n,) bool ndarray, optional
        The rods fitted (all by default).
    wide : ndarray, optional
        The rods' partial volumes over ``vox.box`` with diameters
        :data:`WIDEN` larger: the diameter scale is then fitted with the
        width (the two trade off: rods 1 % too wide read the width 2 % low
        at 1.5 voxels).

    Returns
    -------
    dict
        ``sigma`` (voxels, NaN when too few voxels), ``scale`` (the
        diameters' factor the grey values ask for; 1 without `wide` or
        outside :data:`SCALE_BOUNDS`), ``n`` (voxels fitted), ``rods`` (rods
        fitted), ``rms`` (residual over the contrast).
    """
    img = _Blurred(image, vox.pad)
    vox.select(img(start if math.isfinite(start) else 1.0), rods)
    if np.count_nonzero(vox.keep) < 1000:
        return {"sigma": math.nan, "scale": 1.0, "n": int(np.count_nonzero(vox.keep)), "rods": 0, "rms": math.nan}
    change = None if wide is None else _Blurred(np.asarray(wide, dtype=np.float32) - np.asarray(image, np.float32),
                                                vox.pad)

    def levels(sigma):
        return vox.solve(img(sigma), local=True, wider=None if change is None else change(sigma))

    def mse(sigma):
        pred, _ = levels(sigma)
        return float(np.mean((pred - vox.y)[vox.keep] ** 2))

    lo, hi = SIGMA_BOUNDS
    if math.isfinite(start) and narrow:
        lo, hi = max(lo, start / BRACKET), min(hi, start * BRACKET)
    best = optimize.minimize_scalar(mse, bounds=(lo, hi), method="bounded", options={"xatol": 0.01})
    pred, coef = levels(best.x)
    contrast = float(np.mean(vox.B[vox.keep] @ coef[6:12]))
    rms = float(np.sqrt(np.mean((pred - vox.y)[vox.keep] ** 2))) / abs(contrast) if contrast else math.nan
    scale = 1.0 + WIDEN * float(coef[12]) / contrast if change is not None and contrast else 1.0
    if not (math.isfinite(scale) and SCALE_BOUNDS[0] <= scale <= SCALE_BOUNDS[1]):
        scale = 1.0
    return {"sigma": float(best.x), "scale": scale, "n": int(np.count_nonzero(vox.keep)),
            "rods": int(np.count_nonzero(np.bincount(vox.rod[vox.keep], minlength=vox.n_rods))), "rms": rms}


def box_image(vox: _Voxels, center: np.ndarray, axis: np.ndarray, length: np.ndarray, diameter: np.ndarray, *,
              spacing: Sequence[float], capsule: bool) -> np.ndarray:
    """:func:`rods_image` over the fitted box ``vox.box`` only."""
    sp = np.asarray(spacing, dtype=np.float64)
    origin = np.array([b.start for b in vox.box], dtype=np.float64) * sp
    return rods_image(center - origin, axis, length, diameter, shape=[b.stop - b.start for b in vox.box],
                      spacing=spacing, capsule=capsule)


def _across(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors across the unit axis `u`."""
    e1 = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


def register_rods(raw: np.ndarray, model: np.ndarray, grown: np.ndarray, coef: np.ndarray, center: np.ndarray,
                  axis: np.ndarray, length: np.ndarray, *, spacing: Sequence[float], where: np.ndarray,
                  clear: np.ndarray | None, floor: float, noise: float, fixed: np.ndarray | None = None,
                  background: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Each rod moved across its axis so that the blurred `model` fits its own voxels best.

    One Gauss-Newton step per rod: the residual of its middle section's
    voxels (its label `grown`, inside `where`) against ``lo + c * model``
    (levels `coef` on :func:`_basis`), with the model's gradient along the
    two directions across the axis as the Jacobian. Moves over
    :data:`MAX_SHIFT` voxels are not made, and rods with more than
    :data:`MAX_UNSEEN` of their voxels outside `clear` (at the wall or the
    floor) are not moved.

    Parameters
    ----------
    raw, model : (nz, ny, nx) ndarray
        Grey values and the found rods through the PSF.
    grown : (nz, ny, nx) int ndarray
        Each voxel's rod, ``1..n``.
    coef : (12,) ndarray
        The levels (:meth:`_Voxels.solve`).
    center, axis, length : ndarray
        The rods (mm, image order).
    spacing : (dz, dy, dx)
        Voxel size, mm.
    where : (nz, ny, nx) bool ndarray or None
        Voxels that may be fitted (None: all).
    clear : (nz, ny, nx) bool ndarray or None
        Voxels clear of the container: a rod with more than
        :data:`MAX_UNSEEN` of its voxels outside is not moved.
    floor, noise : float
        A clipped scan's lowest grey value (-inf if not clipped) and the
        noise width: voxels predicted within :data:`CLIP_NOISE` widths of it are left out.
    fixed : (n,) bool ndarray, optional
        Rods left where they are.
    background : (nz, ny, nx) ndarray, optional
        Taken from the grey values first (the container's blurred image in grey values above the air).

    Returns
    -------
    center : (n, 3) ndarray
        The registered centres.
    moved : (n,) bool ndarray
    """
    sp = np.asarray(spacing, dtype=np.float64)
    center = center.copy()
    moved = np.zeros(len(length), dtype=bool)
    for i, sl in enumerate(ndimage.find_objects(grown, max_label=len(length))):
        if sl is None or not np.isfinite(center[i]).all() or (fixed is not None and fixed[i]):
            continue
        own = grown[sl] == i + 1
        mine = own if where is None else own & where[sl]
        if clear is not None and np.count_nonzero(own & clear[sl]) < (1.0 - MAX_UNSEEN) * np.count_nonzero(own):
            continue   # at the wall or the floor: its centre stays the label's
        kk, jj, ii = np.nonzero(mine)
        pos = (np.stack([kk + sl[0].start, jj + sl[1].start, ii + sl[2].start], axis=1) + 0.5) * sp
        u = axis[i]
        t = (pos - center[i]) @ u
        mid = _in_middle(t, length[i], sp)
        if np.count_nonzero(mid) < MIN_ROD_VOXELS:
            continue
        flat = np.ravel_multi_index((kk[mid] + sl[0].start, jj[mid] + sl[1].start, ii[mid] + sl[2].start), raw.shape)
        B = _basis(flat, raw.shape)
        m_box = np.asarray(model[sl], dtype=np.float64)
        m = m_box[kk[mid], jj[mid], ii[mid]]
        c = B @ coef[6:]
        pred = B @ coef[:6] + c * m
        use = pred > floor + CLIP_NOISE * noise
        if np.count_nonzero(use) < MIN_ROD_VOXELS:
            continue
        grad = np.stack([g[kk[mid], jj[mid], ii[mid]] / d for g, d in zip(np.gradient(m_box), sp)], axis=1)
        grad *= c[:, None]
        e1, e2 = _across(u)
        # moving the rod by d moves its image: the model changes by -grad . d
        J = -np.stack([grad @ e1, grad @ e2], axis=1)[use]
        r = _grey(raw, flat[use], background) - pred[use]
        step, *_ = np.linalg.lstsq(J, r, rcond=None)
        shift = step[0] * e1 + step[1] * e2
        if not (np.all(np.isfinite(step)) and np.linalg.norm(shift / sp) <= MAX_SHIFT):
            continue
        center[i] = center[i] + shift
        moved[i] = True
    return center, moved


def forward_fit(raw: np.ndarray, labels: np.ndarray, center: np.ndarray, axis: np.ndarray, length: np.ndarray,
                diameter: np.ndarray, *, spacing: Sequence[float], mask: np.ndarray | None, capsule: bool,
                start: float, width: int, rounds: int = 1, fixed: np.ndarray | None = None,
                background: np.ndarray | None = None) -> dict:
    """Register the found rods' centres to the grey values and fit the PSF width to them (the module's steps 1-3).

    Parameters
    ----------
    raw : (nz, ny, nx) ndarray
        Grey values.
    labels : (nz, ny, nx) int ndarray
        The rods' labels ``1..n``.
    center, axis, length, diameter : ndarray
        The rods, rows ``label - 1`` (mm, image order; geometric diameters).
    spacing : (dz, dy, dx)
        Voxel size, mm.
    mask : (nz, ny, nx) bool ndarray or None
        Container interior.
    capsule : bool
        Spherocylinders.
    start : float
        PSF width of the edge fit, voxels.
    width : int
        Growth of the labels (the PSF's reach), voxels.
    rounds : int
        Registration rounds.
    fixed : (n,) bool ndarray, optional
        Rods not moved (bent ones: the model's rods are straight).
    background : (nz, ny, nx) ndarray, optional
        Grey values that are not the rods' (the container's blurred image
        in grey values above the air), taken out of `raw` where it is read.

    Returns
    -------
    dict
        ``center`` (registered), ``image`` (their partial volumes, None
        when the width could not be fitted), ``sigma`` (voxels; NaN when the
        fit had too few voxels, and then the rods are as given), ``n``,
        ``rods``, ``rms`` (:func:`fit_psf`), ``scale`` (the diameters'
        factor fitted with the width: `image` has the rods so scaled),
        ``moved`` (rods registered), ``shift_median_vox`` (the registered
        rods' median move), ``drawn`` (with `image`: the centres, axes,
        lengths and diameters :func:`rods_image` drew it from).
    """
    grown = grown_labels(labels, width)
    # the container's image out of `raw` (`background`, or there is none): its interior is fitted up to the wall, but rods
    # within WALL_CLEARANCE of it are not moved (the container image's own errors would move them)
    where = None if mask is None else np.asarray(mask, dtype=bool)
    clear = None if mask is None else distance_map(where, (1.0, 1.0, 1.0)) > WALL_CLEARANCE
    vox = _Voxels(raw, grown, center, axis, length, spacing, where, background)
    out = {"center": center, "moved": 0, "shift_median_vox": math.nan, "image": None}
    shape = raw.shape
    kw = dict(spacing=spacing, capsule=capsule)

    def wide(c, d):
        return box_image(vox, c, axis, length, d * (1.0 + WIDEN), **kw)

    def boxed(c, d):
        return box_image(vox, c, axis, length, d, **kw)

    fit = fit_psf(boxed(center, diameter), vox, start=start, wide=wide(center, diameter))
    if not math.isfinite(fit["sigma"]):
        return {**out, **fit}
    # the width and the diameters' scale fitted together: the labels' diameters (a threshold's cut into a blurred
    # edge) would otherwise set the width
    scale = fit["scale"]
    diameter = diameter * scale
    c = center
    moved = np.zeros(len(length), dtype=bool)
    for _ in range(rounds):
        image = rods_image(c, axis, length, diameter, shape=shape, **kw)
        model = ndimage.gaussian_filter(image, fit["sigma"], output=image)   # in place: one slab-sized array
        image = None
        pred, coef = vox.solve(model)
        noise = float(np.sqrt(np.mean((pred - vox.y)[vox.keep] ** 2)))
        c, m = register_rods(raw, model, grown, coef, c, axis, length, spacing=spacing, where=where,
                             clear=clear, floor=vox.floor, noise=noise, fixed=fixed, background=background)
        moved |= m
        del model
    # the width again on the registered rods only (the others keep their labels' errors), when they are enough
    fit = fit_psf(boxed(c, diameter), vox, start=fit["sigma"], narrow=True,
                  rods=moved if moved.sum() >= 20 else None, wide=wide(c, diameter))
    if not math.isfinite(fit["sigma"]):
        return {**out, **fit}
    diameter = diameter * fit["scale"]
    image = rods_image(c, axis, length, diameter, shape=shape, **kw)
    fit["scale"] *= scale
    sp = np.asarray(spacing, dtype=np.float64)
    d = (c - center) / sp
    d -= np.einsum("ij,ij->i", d, axis)[:, None] * axis
    shift = np.linalg.norm(d, axis=1)
    drawn = tuple(np.array(q, copy=True) for q in (c, axis, length, diameter))
    return {**fit, "center": c, "image": image, "drawn": drawn, "moved": int(moved.sum()),
            "shift_median_vox": float(np.median(shift[moved])) if moved.any() else 0.0}
