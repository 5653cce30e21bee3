"""What a CT scanner adds: container wall and floor, blur, noise, rings, cupping, drift.

:func:`render_ct` turns a rod table into a grey-value volume the way a scan of
the paper's experiment looks. Every effect is off unless asked for. Grey values
are computed in "material units" (rod material at `rod_level`, default 1) and
scaled by `full_scale` to the output dtype:

1. ``g = air + (rod_level - air) f_rod + (wall_level - air) f_wall`` with the
   partial-volume fractions ``f`` of rod and container material (the wall and
   floor are exact partial volumes too: an annulus/disk in x-y times a slab in z);
2. beam-hardening cupping: the material term ``g - air`` times
   ``1 + cupping (r / R_out)^2`` (brighter towards the wall, ``R_out`` the
   outer wall radius);
3. the point-spread function: a Gaussian of standard deviation `blur` (in units
   of the smallest voxel edge, so isotropic in mm for anisotropic voxels;
   ``scipy.ndimage.gaussian_filter``, mode ``reflect``, which keeps the total);
4. ring artefacts: `n_rings` rings around the container axis (the rotation
   axis), each of random radius, sign and amplitude up to `rings`, 0.7 voxel
   wide, the same in every slice;
5. a slow multiplicative drift along z, from ``1 - drift/2`` at the bottom of the
   volume to ``1 + drift/2`` at the top;
6. noise: Gaussian of standard deviation `noise` (or ``|rod_level - air| / cnr``),
   or Poisson with that standard deviation at the rod level (variance
   proportional to the grey value);
7. ``round(g * full_scale)`` clipped to the dtype's range (float32: no rounding).

The volume is produced in slabs of z-planes (with a halo of the blur's kernel
radius), so the peak memory is the output array plus a few slabs; each plane's
noise has its own generator seeded from ``(seed, plane)``, so the result does
not depend on the slab size.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import SupportsFloat

import numpy as np
from scipy import ndimage

from ..errors import InputError
from ..rodtable import RodTable
from ..volume import Volume
from . import _kernels
from .grid import Grid
from .rasterise import (RodArrays, check_grid_memory, check_rods, check_supersample, label_dtype, render_slab,
                        resolve_grid, table_in_mm)

__all__ = ["render_ct", "DTYPES", "FULL_SCALE"]

DTYPES = {"uint16": np.uint16, "uint8": np.uint8, "float32": np.float32}
#: Output value of grey 1.0 (the rod material) by dtype: room above for noise and cupping.
FULL_SCALE = {"uint16": 30000.0, "uint8": 150.0, "float32": 1.0}
#: Planes per slab.
SLAB = 48
#: scipy's default kernel radius in standard deviations.
TRUNCATE = 4.0


def nonneg(name: str, value: SupportsFloat | str) -> float:
    """`value` as a float, refused (one line naming `name`) unless finite and >= 0.

    Parameters
    ----------
    name : str
        The option's name, for the message.
    value : float-like
        The value given.

    Returns
    -------
    float

    Raises
    ------
    InputError
        Not a number, not finite, or negative.
    """
    v = float(value)
    if not (math.isfinite(v) and v >= 0):
        raise InputError(f"{name}: must be a number >= 0, got {value!r}")
    return v


def finite(name: str, value: SupportsFloat | str) -> float:
    """`value` as a float, refused (one line naming `name`) unless finite.

    Parameters
    ----------
    name : str
        The option's name, for the message.
    value : float-like
        The value given.

    Returns
    -------
    float

    Raises
    ------
    InputError
        Not a number, or not finite.
    """
    v = float(value)
    if not math.isfinite(v):
        raise InputError(f"{name}: must be a finite number, got {value!r}")
    return v


def plane_overlap(grid: Grid, lo: float, hi: float) -> np.ndarray:
    """Fraction of each z-plane's thickness inside ``lo <= z <= hi``.

    Parameters
    ----------
    grid : Grid
        The voxel grid (mm).
    lo, hi : float
        The slab's bottom and top, mm in the grid's frame.

    Returns
    -------
    (nz,) float ndarray
        Between 0 and 1.
    """
    dz = grid.voxel_size[0]
    zlo = grid.origin[0] + np.arange(grid.shape[0]) * dz
    return np.clip((np.minimum(zlo + dz, hi) - np.maximum(zlo, lo)) / dz, 0.0, 1.0)


def seed_entropy(seed: int | None) -> int:
    """The entropy of a random generator: `seed`, or fresh entropy when it is None.

    Parameters
    ----------
    seed : int or None
        A non-negative integer.

    Returns
    -------
    int
        `seed` itself, or :class:`numpy.random.SeedSequence`'s fresh entropy.

    Raises
    ------
    InputError
        `seed` negative, fractional or not a number.
    """
    if seed is None:
        return np.random.SeedSequence().entropy
    try:
        s = int(seed)
    except (TypeError, ValueError):
        raise InputError(f"seed: must be a non-negative integer, got {seed!r}") from None
    if s < 0 or s != seed:
        raise InputError(f"seed: must be a non-negative integer, got {seed!r}")
    return s


def _ring_image(grid: Grid, n_rings: int, amplitude: float, r_out: float, entropy) -> np.ndarray:
    """(ny, nx) additive rings around the axis, radius uniform in (0, r_out)."""
    rng = np.random.default_rng([entropy, 1])
    y = grid.centres(1)[:, None]
    x = grid.centres(2)[None, :]
    r = np.hypot(x, y)
    width = 0.7 * min(grid.voxel_size[1:])
    img = np.zeros((grid.shape[1], grid.shape[2]))
    for rad, amp, sign in zip(rng.uniform(0.0, r_out, n_rings), rng.uniform(0.3, 1.0, n_rings),
                              rng.choice([-1.0, 1.0], n_rings)):
        img += sign * amp * amplitude * np.exp(-0.5 * ((r - rad) / width) ** 2)
    return img


def render_ct(table: RodTable, *, voxel_size: float | Sequence[float], shape: Sequence[int] | None = None,
              origin: Sequence[float] | None = None, margin: float | None = None,
              wall: float = 0.0, floor: float | None = None, wall_level: float | None = None,
              rod_level: float = 1.0, air: float = 0.0, blur: float = 0.0, noise: float = 0.0,
              cnr: float | None = None, noise_model: str = "gaussian", rings: float = 0.0,
              n_rings: int = 12, cupping: float = 0.0, drift: float = 0.0, dtype: str = "uint16",
              full_scale: float | None = None, seed: int | None = None, labels: bool = False,
              supersample: int | None = None, max_memory: int | None = None) -> Volume | tuple[Volume, np.ndarray]:
    """A CT-like grey-value volume of a rod table.

    Parameters
    ----------
    table : RodTable
        Rods in the container frame (as :func:`~xraypack.synth.render_volume` takes them).
    voxel_size : float or (dz, dy, dx)
        mm.
    shape, origin, margin
        The grid, as in :func:`~xraypack.synth.render_volume`; the default
        holds the container, its wall and floor, and every rod.
    wall, floor : float, optional
        Thickness (mm) of the container's wall (outside ``r = R``, up to the top
        of the volume) and floor (below ``z = 0``, out to ``R + wall``). No wall
        or floor by default; `floor` defaults to `wall`.
    wall_level, rod_level, air : float, optional
        Grey values of the container material (default: `rod_level`, acrylic
        like the rods), the rod material (1) and air (0).
    blur : float, optional
        PSF standard deviation in units of the smallest voxel edge.
    noise : float, optional
        Noise standard deviation in grey units (rod material = `rod_level`).
    cnr : float, optional
        Contrast-to-noise ratio ``|rod_level - air| / sigma``; sets the noise
        instead of `noise`.
    noise_model : {'gaussian', 'poisson'}
    rings : float, optional
        Largest ring-artefact amplitude (grey units); `n_rings` rings.
    n_rings : int, optional
        Rings around the axis, radii uniform within the outer wall radius.
    cupping : float, optional
        Fractional brightening of material at the outer wall radius.
    drift : float, optional
        Total fractional intensity change from bottom to top of the volume.
    dtype : {'uint16', 'uint8', 'float32'}
    full_scale : float, optional
        Output value of grey 1.0 (default :data:`FULL_SCALE` of the dtype).
    seed : int, optional
        Seed of the noise and the rings (default: fresh entropy).
    labels : bool, optional
        Also return the ground-truth label volume (see :func:`render_volume`).
    supersample : int, optional
        Sub-voxels per edge at rod surfaces; default automatic
        (:func:`~xraypack.synth.rasterise.check_supersample`).
    max_memory : int, optional
        Bytes the volume, the labels and the slab buffers may take (default:
        the memory available now); more is refused before allocating.

    Returns
    -------
    volume : Volume
        With ``voxel_size``; data ``(nz, ny, nx)`` of `dtype`; write it with
        :func:`xraypack.volume.write_volume`.
    labels : (nz, ny, nx) ndarray, only if `labels`
        Rod ``i`` of the table is label ``i + 1``, 0 elsewhere.

    Raises
    ------
    InputError
        No rods, rods outside the volume or the container, a bad voxel size,
        a negative or non-finite option, an unknown dtype or noise model, or
        more memory than `max_memory`.
    """
    levels = _check_levels(dtype=dtype, noise_model=noise_model, wall=wall, floor=floor, blur=blur, rings=rings,
                           cupping=cupping, drift=drift, rod_level=rod_level, air=air, wall_level=wall_level,
                           cnr=cnr, noise=noise, full_scale=full_scale)
    wall, floor = levels.wall, levels.floor
    entropy = seed_entropy(seed)

    check_rods(table)
    table = table_in_mm(table)
    if table.is_periodic and (wall > 0 or floor > 0):
        raise InputError("wall: a periodic box has no container wall or floor")
    supersample = check_supersample(supersample, table, voxel_size)
    grid = resolve_grid(table, voxel_size, shape, origin, margin=margin, wall=wall, floor=floor)
    check_rods(table, grid)
    rods = RodArrays.from_table(table)
    check_grid_memory(grid, np.dtype(DTYPES[dtype]).itemsize
                      + (np.dtype(label_dtype(table.n)).itemsize if labels else 0),
                      extra=_slab_bytes(grid, levels.blur, labels), max_memory=max_memory)
    f = _scanner_factors(table, grid, levels, n_rings, entropy, supersample)
    out = np.empty(grid.shape, dtype=DTYPES[dtype])
    lab = np.zeros(grid.shape, dtype=label_dtype(table.n)) if labels else None
    _render_slabs(rods, grid, levels, f, out, lab, supersample)
    vol = Volume(data=out, voxel_size=grid.voxel_size, path=None, voxel_size_source="option")
    return (vol, lab) if labels else vol


@dataclass(frozen=True)
class _Levels:
    """Validated grey levels, artefacts and noise of :func:`render_ct`."""

    dtype: str
    noise_model: str
    wall: float
    floor: float
    blur: float
    rings: float
    cupping: float
    drift: float
    rod_level: float
    air: float
    wall_level: float
    sigma: float
    scale: float


def _check_levels(*, dtype, noise_model, wall, floor, blur, rings, cupping, drift, rod_level, air, wall_level,
                  cnr, noise, full_scale) -> _Levels:
    """The options of :func:`render_ct` checked; InputError naming the bad one."""
    if dtype not in DTYPES:
        raise InputError(f"dtype: {dtype!r} is not one of {', '.join(DTYPES)}")
    if noise_model not in ("gaussian", "poisson"):
        raise InputError(f"noise_model: {noise_model!r} is not 'gaussian' or 'poisson'")
    wall = nonneg("wall", wall)
    floor = wall if floor is None else nonneg("floor", floor)
    rod_level = finite("rod_level", rod_level)
    air = finite("air", air)
    wall_level = rod_level if wall_level is None else finite("wall_level", wall_level)
    if cnr is not None:
        cnr = nonneg("cnr", cnr)
        if cnr == 0 or rod_level == air:
            raise InputError(f"cnr: needs a positive value and rod_level != air, got cnr={cnr!r}")
        sigma = abs(rod_level - air) / cnr
    else:
        sigma = nonneg("noise", noise)
    if noise_model == "poisson" and sigma > 0 and rod_level <= 0:
        raise InputError("noise_model: poisson noise needs rod_level > 0")
    scale = FULL_SCALE[dtype] if full_scale is None else nonneg("full_scale", full_scale)
    if scale == 0:
        raise InputError("full_scale: must be positive")
    return _Levels(dtype=dtype, noise_model=noise_model, wall=wall, floor=floor, blur=nonneg("blur", blur),
                   rings=nonneg("rings", rings), cupping=nonneg("cupping", cupping),
                   drift=finite("drift", drift), rod_level=rod_level, air=air, wall_level=wall_level,
                   sigma=sigma, scale=scale)


def _scanner_factors(table, grid, lv: _Levels, n_rings, entropy, supersample) -> dict:
    """Per-plane and per-pixel factors (small arrays): wall and floor, cupping, rings, drift, blur."""
    nz, ny, nx = grid.shape
    dz, dy, dx = grid.voxel_size
    y = grid.centres(1)[:, None]
    x = grid.centres(2)[None, :]
    r_out = table.container_radius + lv.wall
    f = {"has_wall": lv.wall > 0 or lv.floor > 0}
    if f["has_wall"]:
        disk_out = _kernels.disk_image(ny, nx, grid.origin[1], grid.origin[2], dy, dx, r_out, supersample)
        disk_in = _kernels.disk_image(ny, nx, grid.origin[1], grid.origin[2], dy, dx,
                                      table.container_radius, supersample)
        z_top = grid.origin[0] + nz * dz
        f["wall_z"] = (plane_overlap(grid, 0.0, z_top) if lv.wall > 0 else np.zeros(nz)).astype(np.float32)
        f["floor_z"] = (plane_overlap(grid, -lv.floor, 0.0) if lv.floor > 0 else np.zeros(nz)).astype(np.float32)
        f["annulus"] = (disk_out - disk_in).astype(np.float32)
        f["disk_out"] = disk_out.astype(np.float32)
    f["cup"] = (1.0 + lv.cupping * (np.hypot(x, y) / r_out) ** 2).astype(np.float32) if lv.cupping > 0 else None
    f["ring"] = (_ring_image(grid, int(n_rings), lv.rings, r_out, entropy).astype(np.float32)
                 if lv.rings > 0 else None)
    zc = grid.centres(0)
    f["drift_z"] = 1.0 + lv.drift * ((zc - grid.origin[0]) / (nz * dz) - 0.5)
    f["sig_vox"] = [lv.blur * min(grid.voxel_size) / d for d in grid.voxel_size]
    f["halo"] = _halo(grid, lv.blur)
    f["entropy"] = entropy
    return f


def _material_to_grey(plane, kk, lv: _Levels, f):
    """A plane of rod fractions -> grey values before the PSF (wall, floor, cupping), in place."""
    if f["has_wall"]:
        f_wall = f["wall_z"][kk] * f["annulus"] + f["floor_z"][kk] * f["disk_out"]
        # where a rod pokes into the wall there is still only one material
        np.minimum(f_wall, 1.0 - plane, out=f_wall)
        np.maximum(f_wall, 0.0, out=f_wall)
    plane *= lv.rod_level - lv.air
    if f["has_wall"]:
        f_wall *= lv.wall_level - lv.air
        plane += f_wall
    if f["cup"] is not None:
        plane *= f["cup"]
    plane += lv.air


def _detector(plane, kk, lv: _Levels, f, info):
    """A blurred plane -> detector values (rings, drift, noise, scale, rounding), in place."""
    if f["ring"] is not None:
        plane += f["ring"]
    plane *= np.float32(f["drift_z"][kk])
    sigma = lv.sigma
    if sigma > 0:
        rng = np.random.default_rng([f["entropy"], 0, kk])
        if lv.noise_model == "gaussian":
            plane += rng.standard_normal(plane.shape, dtype=np.float32) * np.float32(sigma)
        else:
            counts_per_grey = lv.rod_level / sigma**2
            plane[...] = rng.poisson(np.maximum(plane, 0.0) * counts_per_grey) / counts_per_grey
    if lv.scale != 1.0:
        plane *= np.float32(lv.scale)
    if info is not None:
        np.rint(plane, out=plane)
        np.clip(plane, info.min, info.max, out=plane)


def _halo(grid: Grid, blur: float) -> int:
    """Planes of the PSF's kernel radius along z."""
    return int(TRUNCATE * blur * min(grid.voxel_size) / grid.voxel_size[0] + 0.5) if blur > 0 else 0


def _slab_bytes(grid: Grid, blur: float, labels: bool) -> float:
    """Bytes of the working arrays besides the output: the float32 slabs (rolling buffer,
    its copy, its blur), their labels, and the per-pixel factors (wall, cupping, rings)."""
    nz, ny, nx = grid.shape
    planes = min(SLAB, max(8, nz // 4)) + 2 * _halo(grid, blur)
    return 3.0 * planes * ny * nx * 4 + (2.0 * planes * ny * nx * 2 if labels else 0.0) + 6.0 * ny * nx * 8


def _render_slabs(rods, grid, lv: _Levels, f, out, lab, supersample):
    """Render `out` (and the labels `lab`) in z-slabs, each blurred with a halo of the PSF."""
    nz, ny, nx = grid.shape
    halo = f["halo"]
    info = np.iinfo(out.dtype) if out.dtype.kind == "u" else None
    labels = lab is not None
    slab = min(SLAB, max(8, nz // 4))
    # Rolling buffer of pre-blur grey planes [b0, b1): each plane is rendered once,
    # also when it serves as the halo of two slabs.
    b0 = b1 = 0
    buf = np.zeros((0, ny, nx), dtype=np.float32)
    lab_buf = np.zeros((0, ny, nx), dtype=lab.dtype) if labels else None
    for k0 in range(0, nz, slab):
        k1 = min(k0 + slab, nz)
        e0, e1 = max(0, k0 - halo), min(nz, k1 + halo)
        keep = slice(e0 - b0, b1 - b0)  # planes already rendered, e0 >= b0 always
        new = np.zeros((e1 - e0, ny, nx), dtype=np.float32)
        new[: b1 - e0] = buf[keep]
        new_lab = None
        if labels:
            new_lab = np.zeros(new.shape, dtype=lab.dtype)
            new_lab[: b1 - e0] = lab_buf[keep]
        buf, lab_buf, b0, b1, r0 = new, new_lab, e0, e1, max(b1, e0)
        del new, new_lab
        # render the planes not yet seen, and turn their fractions into grey
        part = buf[r0 - b0:]
        render_slab(rods, grid, r0, e1, part, labels=None if lab_buf is None else lab_buf[r0 - b0:],
                    supersample=supersample)
        for kk in range(r0, e1):
            _material_to_grey(buf[kk - b0], kk, lv, f)
        if labels:
            lab[k0:k1] = lab_buf[k0 - b0:k1 - b0]
        g = ndimage.gaussian_filter(buf, f["sig_vox"], mode="reflect", truncate=TRUNCATE) if lv.blur > 0 else buf
        for kk in range(k0, k1):
            plane = g[kk - b0].copy() if g is buf else g[kk - b0]
            _detector(plane, kk, lv, f, info)
            out[kk] = plane
        del g
