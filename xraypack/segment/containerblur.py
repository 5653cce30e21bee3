"""The container's own blurred image, taken out of the grey values before binarising.

The PSF spreads the floor and the wall into the interior: next to them the
grey value is the rods' blurred material plus the container's. A rod lying on
the floor is then binarised down to the floor surface along its whole contact,
its label takes the wedge below it, and its centre comes out low (a third of a
voxel at 8 voxels per diameter, which moves a few per cent of the material
between the first two bins of phi(z)). Blur is linear, so subtracting the
container's blurred image (its fitted surfaces, the fitted PSF width, its
measured grey level) leaves the rods' own blurred material, as it is away
from the container.

The floor is the half-space below the fitted floor plane (normal: the axis),
the wall the outside of the fitted inner cylinder; each is blurred as a
half-space (``0.5 erfc(d / (sqrt(2) sigma))`` of the signed distance ``d``
into the interior), which holds where the radius is many PSF widths. Their
contrasts are the ones the surface fits give the steps at the inner faces
(:func:`.surfaces.refine_container`); :func:`container_level`, the median
deep inside the material, is for a container whose faces were not fitted:
a wall or floor of a few PSF widths has no voxel that deep but near its
outer face, and the level read there fell from 151 at a blur of 0.8 voxel to
127 at 1.5 and 106 at 2 (the wall's inner face: 160).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba
import numpy as np
from numba import prange

from .container import ContainerMask, block

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

__all__ = ["container_image", "container_level", "fit_container_image", "MIN_LEVEL_VOXELS", "MIN_FIT_VOXELS",
           "ROD_FREE", "AIR_FREE", "FIT_FROM", "MAX_SHIFT", "MAX_CHANGE"]

#: Fewest voxels deep inside the container material its grey level is measured on.
MIN_LEVEL_VOXELS = 200
#: Share of container material (of the blurred image) above which a voxel is inside it for the level.
DEEP = 0.999
#: Fewest voxels a face's contrast and shift are fitted on (:func:`fit_container_image`).
MIN_FIT_VOXELS = 2000
#: Rods' image (rod contrasts) below which a voxel is the container's and the air's only.
ROD_FREE = 0.01
#: Rods' and container's images below which an interior voxel is air (the level the faces' steps rise from).
AIR_FREE = 1e-3
#: Container image (a share of its material) from which voxels are fitted: clear of a clipped air level.
FIT_FROM = 0.3
#: Reach of the fitted voxels beyond a face into its material, PSF widths (the outer faces stay out of it).
FIT_REACH = 1.0
#: Largest shift (voxels) of a face the fit may make, and largest change of its contrast (relative).
MAX_SHIFT, MAX_CHANGE = 1.0, 0.3
#: Voxels a fit uses at most (evenly spaced among those that qualify).
MAX_VOXELS = 1_000_000
#: Gauss-Newton steps of the faces' shifts.
GAUSS_NEWTON = 3


def container_image(mask: ContainerMask, box: tuple, *, sigma: float, wall: bool, floor: bool,
                    wall_weight: float = 1.0) -> np.ndarray:
    """Fraction of container material the PSF puts at each voxel centre of a block.

    Parameters
    ----------
    mask : ContainerMask
        The container's interior (floor, centre, radius, axis; mm, volume corner at 0).
    box : tuple of slice
        The block, ``(slice(k0, k1),)`` or a slice per axis.
    sigma : float
        PSF standard deviation, mm (of the grey values the image is taken from).
    wall, floor : bool
        Which surfaces were seen (the others are left out).
    wall_weight : float
        The wall's contrast over the floor's (cupping makes a wall brighter
        than the floor's middle): the wall's share is weighted by it.

    Returns
    -------
    (nz, ny, nx) float32 ndarray
        Between 0 (interior, far from both) and 1 (inside the floor), and
        `wall_weight` inside the wall.
    """
    return _faces_image(mask, box, 1.0 / (math.sqrt(2.0) * sigma), (0.0, 0.0), (1.0, wall_weight), wall, floor)


def container_level(src: ArrayLike, mask: ContainerMask, *, sigma: float, wall: bool, floor: bool, threshold: float,
                    slices: int = 24) -> float:
    """The container material's grey value: the median deep inside its floor and wall.

    Parameters
    ----------
    src : (nz, ny, nx) array_like
        Grey values (or a paged view).
    mask : ContainerMask
        The fitted container.
    sigma : float
        PSF standard deviation, mm.
    wall, floor : bool
        Which surfaces were seen.
    threshold : float
        Grey value between air and material: voxels below it (air outside the
        container) are left out.
    slices : int
        z-slices sampled, evenly spread.

    Returns
    -------
    float
        NaN when fewer than :data:`MIN_LEVEL_VOXELS` voxels lie deep inside
        (a container thinner than the PSF's reach, or none seen).
    """
    if not (wall or floor):
        return math.nan
    nz = mask.shape[0]
    values = []
    for k in np.unique(np.linspace(0, nz - 1, min(slices, nz)).astype(int)):
        c = container_image(mask, (slice(k, k + 1),), sigma=sigma, wall=wall, floor=floor)[0]
        g = np.asarray(src[k], dtype=np.float64)
        deep = (c > DEEP) & (g > threshold)
        values.append(g[deep])
    v = np.concatenate(values) if values else np.zeros(0)
    return float(np.median(v)) if v.size >= MIN_LEVEL_VOXELS else math.nan


def _faces(t: np.ndarray, d: np.ndarray, radius: float, s: float, shift: tuple[float, float],
           wall: bool, floor: bool, derivatives: bool = False) -> tuple[np.ndarray, ...]:
    """The floor's and the wall's images (the wall's without the floor's part) at points of height `t` and distance
    `d` (mm), and with `derivatives` their changes per mm of shift (the floor up, the wall out)."""
    out = np.empty((4, np.size(t)))
    _faces_at_points(out, np.ravel(t).astype(np.float64), np.ravel(d).astype(np.float64), float(radius), float(s),
                     float(shift[0]), float(shift[1]), bool(floor), bool(wall and math.isfinite(radius)))
    return tuple(out[:4 if derivatives else 2])


def _faces_image(mask: ContainerMask, box: tuple, s: float, shift: tuple[float, float],
                 contrast: tuple[float, float], wall: bool, floor: bool, beyond: float = math.inf) -> np.ndarray:
    """The floor's and the wall's images (as :func:`_faces`) over a block, weighted by their `contrast` and added
    (float32; one pass over the voxels, no slab-sized float64 arrays); -1 at the voxels more than `beyond` (mm)
    below the floor plane or outside the wall."""
    starts, shape = block(mask.shape, box)
    out = np.empty(shape, dtype=np.float32)
    _faces_kernel(out, np.asarray(starts, dtype=np.float64), np.asarray(mask.spacing, dtype=np.float64),
                  float(mask.floor), float(mask.center[0]), float(mask.center[1]),
                  np.asarray(mask.axis, dtype=np.float64), float(mask.radius), float(s), float(shift[0]),
                  float(shift[1]), float(contrast[0]), float(contrast[1]), bool(floor),
                  bool(wall and math.isfinite(mask.radius)), float(beyond))
    return out


#: Argument of erfc beyond which a face's image is 0 or 1 (erfc(8) / 2 = 6e-30).
ERFC_REACH = 8.0


@numba.njit(cache=True)
def _step(v):
    """``0.5 erfc(v)``, with 0 and 1 beyond :data:`ERFC_REACH`."""
    if v >= ERFC_REACH:
        return 0.0
    if v <= -ERFC_REACH:
        return 1.0
    return 0.5 * math.erfc(v)


@numba.njit(cache=True)
def _face_pair(t, d, radius, s, shift_floor, shift_wall, floor, wall):
    """The floor's and the wall's images (the wall's less the floor's part) at height `t` and distance `d` (mm)."""
    f = _step((t - shift_floor) * s) if floor else 0.0
    w = _step((radius + shift_wall - d) * s) * (1.0 - f) if wall else 0.0
    return f, w


@numba.njit(parallel=True, cache=True)
def _faces_at_points(out, t, d, radius, s, shift_floor, shift_wall, floor, wall):
    """:func:`_faces` into the rows of `out`: the two images and their changes per mm of shift."""
    c = s / math.sqrt(math.pi)
    for m in prange(t.size):
        f, w = _face_pair(t[m], d[m], radius, s, shift_floor, shift_wall, floor, wall)
        u, v = (t[m] - shift_floor) * s, (radius + shift_wall - d[m]) * s
        out[0, m], out[1, m] = f, w
        out[2, m] = c * math.exp(-u * u) if floor else 0.0
        out[3, m] = -c * math.exp(-v * v) * (1.0 - f) if wall else 0.0


@numba.njit(parallel=True, cache=True)
def _faces_kernel(out, starts, spacing, floor_z, cy, cx, u, radius, s, shift_floor, shift_wall, c_floor, c_wall,
                  floor, wall, beyond):
    """:func:`_faces_image` into `out` (the block's voxel ``(0, 0, 0)`` is the volume's ``starts``)."""
    nz, ny, nx = out.shape
    for k in prange(nz):
        wz = (starts[0] + k + 0.5) * spacing[0] - floor_z
        for j in range(ny):
            wy = (starts[1] + j + 0.5) * spacing[1] - cy
            for i in range(nx):
                wx = (starts[2] + i + 0.5) * spacing[2] - cx
                t = wz * u[0] + wy * u[1] + wx * u[2]
                a, b, c = wz - t * u[0], wy - t * u[1], wx - t * u[2]
                d = math.sqrt(max(a * a + b * b + c * c, 0.0))
                if not (t > -beyond and (d < radius + beyond or not wall)):
                    out[k, j, i] = -1.0
                    continue
                f, w = _face_pair(t, d, radius, s, shift_floor, shift_wall, floor, wall)
                out[k, j, i] = c_floor * f + c_wall * w


def _fit_faces(y: np.ndarray, cols: list, faces: list, air: float) -> dict:
    """Least squares of `y` less `air` (with a constant when `air` is NaN) on each face's image and derivative, the
    worst residuals left out: ``{face: (contrast, shift mm)}``."""
    free = not math.isfinite(air)
    y = y if free else y - air
    A = np.stack(([np.ones(y.size)] if free else []) + cols, axis=1)
    keep = np.ones(y.size, dtype=bool)
    for _ in range(3):   # a rod the model missed, an artefact
        coef = np.linalg.lstsq(A[keep], y[keep], rcond=None)[0]
        res = y - A @ coef
        spread = 1.4826 * float(np.median(np.abs(res[keep])))
        keep = np.abs(res) <= 3.0 * max(spread, 1e-12)
    out = {}
    for k, name in enumerate(faces):
        contrast, moved = float(coef[free + 2 * k]), float(coef[free + 1 + 2 * k])
        out[name] = (contrast, moved / contrast if contrast > 0 else math.inf)
    return out


def fit_container_image(raw: np.ndarray, rods: np.ndarray, mask: ContainerMask, box: tuple, *, sigma: float,
                        wall: bool, floor: bool, levels: tuple[float, float]) -> tuple[np.ndarray, dict]:
    """The container's blurred image in grey values above the air, its faces' contrasts and shifts fitted to the scan.

    The surface fits (:func:`.surfaces.refine_container`) fit the faces'
    steps at the edge fit's PSF width, which is low at a wide blur (1.56 for 2
    voxels): there they read the contrasts 5-9 % low and the wall 0.1 voxel
    out, and the rods next to the container took its material. Here, at the
    width fitted to the rods, the grey values of the voxels clear of the
    rods (their image below :data:`ROD_FREE`), within :data:`FIT_REACH`
    widths of a face and at least :data:`FIT_FROM` of the container's
    material, are fitted by least squares with each face's contrast and its
    shift along its normal (linear in the face's image and its derivative,
    :data:`GAUSS_NEWTON` steps), above the air level: the median of the
    interior voxels clear of both images (:data:`AIR_FREE`; with too few, a
    level fitted with them, which trades off with the contrasts and shifts:
    the shifts came out 0.1 voxel short of 0.2-0.3).

    Parameters
    ----------
    raw : (nz, ny, nx) ndarray
        Grey values of the block.
    rods : (nz, ny, nx) ndarray
        The rods' blurred image (rod contrasts) over the block.
    mask : ContainerMask
        The fitted container.
    box : tuple of slice
        The block in the volume.
    sigma : float
        PSF width, mm.
    wall, floor : bool
        The faces seen.
    levels : (floor, wall) float
        The faces' contrasts from the surface fits, kept for a face the fit
        cannot make (fewer than :data:`MIN_FIT_VOXELS` voxels, a contrast
        changed by more than :data:`MAX_CHANGE`, or a shift beyond
        :data:`MAX_SHIFT` voxels).

    Returns
    -------
    image : (nz, ny, nx) float32 ndarray
    info : dict
        ``floor_contrast``, ``wall_contrast``, ``floor_shift_vox``,
        ``wall_shift_vox``, ``floor_fitted``, ``wall_fitted``, ``voxels``,
        ``air`` (NaN when fitted with the faces).
    """
    s = 1.0 / (math.sqrt(2.0) * sigma)
    pix = min(mask.spacing)
    reach = FIT_REACH * sigma
    # -1 beyond the reach into the faces' material (the outer faces stay out of the fit): neither air nor fitted
    both = _faces_image(mask, box, s, (0.0, 0.0), (1.0, 1.0), wall, floor, beyond=reach)
    rods = np.asarray(rods)
    # the air level: the median (robust to a clipped noise floor) of the interior voxels clear of rods and container
    sample = np.asarray(raw)[(both < AIR_FREE) & (rods < AIR_FREE) & mask[box]]
    air = float(np.median(sample)) if sample.size >= MIN_FIT_VOXELS else math.nan
    del sample
    idx = np.flatnonzero((both >= FIT_FROM) & (rods < ROD_FREE))
    del both
    if idx.size > MAX_VOXELS:
        idx = idx[:: idx.size // MAX_VOXELS + 1]
    tp, dp = mask.axial_at(box, idx)   # height above the floor plane, distance from the axis
    y = np.asarray(raw).reshape(-1)[idx].astype(np.float64)
    fp, wp = _faces(tp, dp, mask.radius, s, (0.0, 0.0), wall, floor)
    faces = [name for name, img, seen in (("floor", fp, floor), ("wall", wp, wall))
             if seen and np.count_nonzero(img > 0.5 * FIT_FROM) >= MIN_FIT_VOXELS]
    moved = {"floor": 0.0, "wall": 0.0}
    fitted = {}
    for _ in range(GAUSS_NEWTON if faces else 0):
        # the faces' images and their derivatives at the shifts so far: a Gauss-Newton step
        fp, wp, dfp, dwp = _faces(tp, dp, mask.radius, s, (moved["floor"], moved["wall"]), wall, floor,
                                  derivatives=True)
        parts = {"floor": (fp, dfp), "wall": (wp, dwp)}
        fitted = _fit_faces(y, [q for name in faces for q in parts[name]], faces, air)
        if not all(math.isfinite(fitted[name][1]) for name in faces):
            break
        for name in faces:
            moved[name] += fitted[name][1]
    info = {"voxels": int(idx.size), "air": air}
    contrast = {"floor": float(levels[0]), "wall": float(levels[1])}
    shift = {"floor": 0.0, "wall": 0.0}
    for name in ("floor", "wall"):
        c, delta = fitted.get(name, (math.nan, math.nan))
        given = contrast[name]
        ok = (c > 0 and math.isfinite(delta) and abs(moved[name]) <= MAX_SHIFT * pix
              and not (math.isfinite(given) and abs(c / given - 1.0) > MAX_CHANGE))
        if ok:
            contrast[name], shift[name] = c, moved[name]
        info.update({f"{name}_fitted": bool(ok), f"{name}_contrast": contrast[name],
                     f"{name}_shift_vox": shift[name] / pix})
    weight = tuple(contrast[name] if seen and math.isfinite(contrast[name]) else 0.0
                   for name, seen in (("floor", floor), ("wall", wall)))
    return _faces_image(mask, box, s, (shift["floor"], shift["wall"]), weight, wall, floor), info
