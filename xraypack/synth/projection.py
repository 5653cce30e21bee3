"""A CT scan simulated in projection space: line integrals, a polychromatic beam, photon noise, FBP.

:func:`render_projection_ct` makes the volume a scanner would reconstruct,
slice by slice (parallel beam, one detector row per z-plane):

1. **Phantom.** Each z-plane is rasterised on a grid `oversample` times finer
   in x and y (odd, default 3) into two material maps, the partial-volume
   fractions of rod material (acrylic) and of container material (the wall
   and floor, `wall_material`), with :func:`~xraypack.synth.rasterise.render_slab`
   as for the image renderer. Air is taken as vacuum.
2. **Line integrals.** ``skimage.transform.radon`` of each map at `angles`
   angles evenly spaced over [0, 180) degrees (default ``ceil(pi/2 * max(nx, ny))``)
   gives the path length (mm) through each material along every fine ray.
3. **Beam.** The transmission of a fine ray is
   ``T = sum_E w_E exp(-mu_rod(E) L_rod - mu_wall(E) L_wall)`` over the bins
   of the spectrum (:data:`SPECTRUM_KEV`, :data:`SPECTRUM_WEIGHTS`, photon
   fractions; a photon-counting detector), or ``exp(-mu(E) L)`` at one energy.
   A detector pixel (one voxel wide) records the mean ``T`` of its
   `oversample` fine rays, so edges and beam hardening come from the physics:
   ``-log`` of a sum of exponentials is not linear in the path lengths, which
   makes the reconstructed material darker in the middle of a thick object
   (cupping) and streaks between dense parts.
4. **Detector.** Each detector column has a gain ``1 + gain_sigma * N(0, 1)``
   (clipped at 0.01), the same at every angle and in every slice and not
   corrected by the flat field: rings around the rotation axis. With
   `photons` (unattenuated counts per detector pixel and projection) the
   counts are Poisson of ``photons * gain * T``; a pixel that counts nothing
   is taken as half a photon. The projection is ``p = -log(counts / photons)``
   (``-log(gain * T)`` without `photons`).
5. **Reconstruction.** ``skimage.transform.iradon`` (filtered back-projection,
   `filter_name`, linear interpolation) of ``p / dx`` gives the attenuation
   ``mu`` (1/mm) in every voxel, on a square that holds the whole grid.
6. **Calibration.** ``g = air + (rod_level - air) mu / mu_ref`` with
   ``mu_ref`` the thin-layer attenuation of the rod material,
   ``sum_E w_E mu_rod(E)`` (``mu_rod(E)`` at one energy): air reconstructs to
   `air` and the rods to `rod_level` where the beam is not hardened, below it
   where it is, as :func:`~xraypack.synth.render_ct` writes them; then
   ``round(g * full_scale)`` clipped to the dtype (:data:`~xraypack.synth.ct.FULL_SCALE`).

The rotation axis is the centre of voxel ``(ny // 2, nx // 2)`` (scikit-image's
convention): the grid's x-y centre, or half a voxel from it along an even
axis. Voxel sizes must be equal in x and y. The attenuation table is
:data:`MU_RHO`; a packing of acrylic rods in an acrylic or glass container is
what the table covers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InputError
from ..rodtable import RodTable
from ..volume import Volume
from . import _kernels
from .ct import DTYPES, FULL_SCALE, finite, nonneg, plane_overlap, seed_entropy
from .grid import Grid, rod_bounds
from .rasterise import (RodArrays, check_grid_memory, check_rods, check_supersample, label_dtype, render_slab,
                        resolve_grid, table_in_mm)

__all__ = ["render_projection_ct", "MU_RHO", "DENSITY", "SPECTRUM_KEV", "SPECTRUM_WEIGHTS", "FILTERS",
           "mu_linear", "spectrum_bins"]

#: Photon energies (keV) of :data:`MU_RHO`.
TABLE_KEV = np.array([15.0, 20.0, 30.0, 40.0, 50.0, 60.0, 80.0, 100.0])

#: Mass attenuation coefficients mu/rho (cm^2/g, coherent scattering included) at
#: :data:`TABLE_KEV`, from NIST Standard Reference Database 126 (J. H. Hubbell and
#: S. M. Seltzer, "Tables of X-Ray Mass Attenuation Coefficients and Mass
#: Energy-Absorption Coefficients", NISTIR 5632, https://physics.nist.gov/PhysRefData/XrayMassCoef/):
#: Table 4, "Polymethyl Methacrylate (Lucite, Perspex)" and "Glass, Borosilicate
#: (Pyrex)"; Table 3, aluminium (Z = 13, the tube filter). No absorption edge
#: lies in 15-100 keV for these materials, so log-log interpolation is used between the rows.
MU_RHO = {
    "acrylic": np.array([1.101, 0.5714, 0.3032, 0.2350, 0.2074, 0.1924, 0.1751, 0.1641]),
    "glass": np.array([5.217, 2.297, 0.7987, 0.4341, 0.3022, 0.2417, 0.1890, 0.1657]),
    "aluminium": np.array([7.955, 3.441, 1.128, 0.5685, 0.3681, 0.2778, 0.2018, 0.1704]),
}

#: Densities (g/cm^3), those of NIST's Tables 1 and 2: PMMA 1.19, borosilicate glass 2.23, aluminium 2.699.
DENSITY = {"acrylic": 1.19, "glass": 2.23, "aluminium": 2.699}

#: Tube spectrum: 80 kVp, 1 mm aluminium filter, six bins of 10 keV from 20 to 80 keV (bin centres, keV).
SPECTRUM_KEV = np.arange(25.0, 80.0, 10.0)
TUBE_KVP = 80.0
FILTER_AL_MM = 1.0


def spectrum_bins(kvp: float = TUBE_KVP, filter_al_mm: float = FILTER_AL_MM) -> tuple[np.ndarray, np.ndarray]:
    """Bin centres (keV) and photon fractions of the tube spectrum.

    Kramers' law for the photons per keV of a thick-target tube,
    ``(kvp - E) / E``, integrated over each 10 keV bin from 20 keV to `kvp`,
    times the transmission of `filter_al_mm` of aluminium at the bin centre;
    normalised to a sum of 1.

    Parameters
    ----------
    kvp : float
        Tube voltage, kV (the highest photon energy, keV).
    filter_al_mm : float
        Aluminium filter thickness, mm.

    Returns
    -------
    centres : (n,) float64 ndarray
        keV.
    fractions : (n,) float64 ndarray
        Photon fractions, summing to 1.
    """
    edges = np.arange(20.0, kvp + 1e-9, 10.0)
    a, b = edges[:-1], edges[1:]
    n = kvp * np.log(b / a) - (b - a)
    centres = 0.5 * (a + b)
    n = n * np.exp(-mu_linear("aluminium", centres) * filter_al_mm)
    return centres, n / n.sum()


def mu_linear(material: str, kev: ArrayLike) -> np.ndarray:
    """Linear attenuation coefficient (1/mm) of `material` at `kev`, log-log interpolated in :data:`MU_RHO`.

    Parameters
    ----------
    material : {'acrylic', 'glass', 'aluminium'}
        A key of :data:`MU_RHO` (another raises KeyError).
    kev : array_like
        Photon energies, keV (held at the table's ends outside 15-100 keV).

    Returns
    -------
    float64 ndarray
        1/mm, of the shape of `kev`.
    """
    e = np.asarray(kev, dtype=float)
    mr = np.exp(np.interp(np.log(e), np.log(TABLE_KEV), np.log(MU_RHO[material])))
    return mr * DENSITY[material] / 10.0  # cm^2/g * g/cm^3 = 1/cm -> 1/mm


#: Photon fractions of the :data:`SPECTRUM_KEV` bins.
SPECTRUM_WEIGHTS = spectrum_bins()[1]

#: Filters of ``skimage.transform.iradon`` (None: plain back-projection).
FILTERS = ("ramp", "shepp-logan", "cosine", "hamming", "hann", None)
WALL_MATERIALS = ("acrylic", "glass")
#: z-planes rasterised at a time.
SLAB = 8


def _check_spectrum(spectrum) -> tuple[np.ndarray, np.ndarray]:
    """(energies keV, photon fractions) of 'tube' or of one energy in keV."""
    if isinstance(spectrum, str) and spectrum.strip().lower() == "tube":
        return SPECTRUM_KEV.copy(), SPECTRUM_WEIGHTS.copy()
    try:
        kev = float(spectrum)
    except (TypeError, ValueError):
        raise InputError(f"spectrum: {spectrum!r} is not 'tube' or an energy in keV") from None
    lo, hi = TABLE_KEV[0], TABLE_KEV[-1]
    if not (math.isfinite(kev) and lo <= kev <= hi):
        raise InputError(f"spectrum: {spectrum!r} keV is outside the attenuation table, {lo:g}-{hi:g} keV")
    return np.array([kev]), np.array([1.0])


def _check_options(*, photons, angles, gain_sigma, spectrum, filter_name, oversample, wall_material, dtype,
                   rod_level, air, full_scale):
    if dtype not in DTYPES:
        raise InputError(f"dtype: {dtype!r} is not one of {', '.join(DTYPES)}")
    if photons is not None:
        p = finite("photons", photons)
        if p <= 0:
            raise InputError(f"photons: must be a positive count per detector pixel, got {photons!r}")
        photons = p
    if angles is not None:
        if not (isinstance(angles, (int, np.integer)) and not isinstance(angles, bool) and angles >= 2):
            raise InputError(f"angles: must be an integer >= 2, got {angles!r}")
        angles = int(angles)
    gain_sigma = nonneg("gain_sigma", gain_sigma)
    if gain_sigma >= 1:
        raise InputError(f"gain_sigma: must be below 1 (a fractional gain spread), got {gain_sigma!r}")
    if filter_name not in FILTERS:
        raise InputError(f"filter_name: {filter_name!r} is not one of {', '.join(map(str, FILTERS))}")
    if not (isinstance(oversample, (int, np.integer)) and 1 <= oversample <= 9 and oversample % 2 == 1):
        raise InputError(f"oversample: must be an odd integer from 1 to 9, got {oversample!r}")
    if wall_material not in WALL_MATERIALS:
        raise InputError(f"wall_material: {wall_material!r} is not one of {', '.join(WALL_MATERIALS)}")
    rod_level = finite("rod_level", rod_level)
    air = finite("air", air)
    scale = FULL_SCALE[dtype] if full_scale is None else nonneg("full_scale", full_scale)
    if scale == 0:
        raise InputError("full_scale: must be positive")
    energies, weights = _check_spectrum(spectrum)
    return photons, angles, gain_sigma, int(oversample), rod_level, air, scale, energies, weights


def _geometry(table: RodTable, grid: Grid, s: int, wall: float, floor: float) -> dict:
    """Rotation centre, detector half-widths and the fine phantom square (all in voxels or fine pixels)."""
    nz, ny, nx = grid.shape
    d = grid.voxel_size[2]
    jc, ic = ny // 2, nx // 2
    yc = grid.origin[1] + (jc + 0.5) * d
    xc = grid.origin[2] + (ic + 0.5) * d
    # the detector covers the whole grid at every angle
    h_fov = int(math.ceil(math.hypot(max(jc, ny - 1 - jc), max(ic, nx - 1 - ic)))) + 1
    # the fine phantom covers the material only
    if table.is_periodic:
        r_mat = h_fov * d
    else:
        lo, hi = rod_bounds(table)
        cx = np.maximum(np.abs(lo[:, 0] - xc), np.abs(hi[:, 0] - xc))
        cy = np.maximum(np.abs(lo[:, 1] - yc), np.abs(hi[:, 1] - yc))
        r_mat = float(np.max(np.hypot(cx, cy)))
        if wall > 0 or floor > 0:
            r_mat = max(r_mat, table.container_radius + wall + math.hypot(xc, yc))
    h_mat = min(h_fov, int(math.ceil(r_mat / d + 0.5)) + 1)
    return {"jc": jc, "ic": ic, "h_fov": h_fov, "h_mat": h_mat, "s": s, "d": d,
            "hf": s * h_mat + s // 2, "nf": s * (2 * h_mat + 1), "P": 2 * h_fov + 1}


def _work_bytes(grid: Grid, geo: dict, n_angles: int, labels: bool, has_wall: bool) -> float:
    """Bytes of the working arrays besides the output volume (and its labels)."""
    nz, ny, nx = grid.shape
    s, nf, P = geo["s"], geo["nf"], geo["P"]
    fine = s * s * ny * nx
    planes = min(SLAB, nz)
    b = planes * fine * (4 + (12 if labels else 0))          # fine fractions, labels, depth
    b += (3 * fine * 4) if has_wall else 0                   # annulus, disk, a plane of wall
    b += 4 * nf * nf * 8                                     # two material squares, radon's rotated copies
    b += 6 * nf * n_angles * 8                               # fine sinograms and transmissions
    pad = max(64, 2 ** int(math.ceil(math.log2(2 * P))))
    b += 4 * P * n_angles * 8 + 2 * pad * n_angles * 16 + 3 * P * P * 8   # iradon
    return float(b)


def render_projection_ct(table: RodTable, *, voxel_size: float | Sequence[float],
                         shape: Sequence[int] | None = None, origin: Sequence[float] | None = None,
                         margin: float | None = None,
                         wall: float = 0.0, floor: float | None = None, wall_material: str = "acrylic",
                         rod_level: float = 1.0, air: float = 0.0, photons: float | None = None,
                         angles: int | None = None, gain_sigma: float = 0.0, spectrum: str | float = "tube",
                         filter_name: str | None = "ramp", oversample: int = 3, dtype: str = "uint16",
                         full_scale: float | None = None, seed: int | None = None, labels: bool = False,
                         supersample: int | None = None,
                         max_memory: int | None = None) -> Volume | tuple[Volume, np.ndarray]:
    """A CT volume of a rod table reconstructed from simulated projections.

    Parameters
    ----------
    table : RodTable
        Rods in the container frame (as :func:`~xraypack.synth.render_volume` takes them).
    voxel_size : float or (dz, dy, dx)
        mm; ``dy == dx``.
    shape, origin, margin, wall, floor
        The grid and the container, as in :func:`~xraypack.synth.render_ct`.
    wall_material : {'acrylic', 'glass'}
        Container material (borosilicate glass: about 3.4 times the rods'
        attenuation at 40 keV, so above the uint8 range with the default levels).
    rod_level, air : float, optional
        Grey values of thin acrylic and of air (default 1 and 0).
    photons : float, optional
        Unattenuated photons per detector pixel and projection (30 is a low
        dose, 1e4 a normal one); default no noise.
    angles : int, optional
        Projections over 180 degrees (default ``ceil(pi/2 * max(nx, ny))``).
    gain_sigma : float, optional
        Standard deviation of the detector columns' gains (rings); below 1.
    spectrum : 'tube' or float, optional
        The 80 kVp tube spectrum (:data:`SPECTRUM_KEV`), or one energy in
        keV (15-100) for a monochromatic beam.
    filter_name : str or None, optional
        FBP filter, one of :data:`FILTERS` (default ``'ramp'``).
    oversample : int, optional
        Fine pixels per voxel edge in x and y for the phantom and the rays
        (odd, 1-9; default 3).
    dtype : {'uint16', 'uint8', 'float32'}
    full_scale : float, optional
        Output value of grey 1.0 (default :data:`~xraypack.synth.ct.FULL_SCALE` of the dtype).
    seed : int, optional
        Seed of the noise and the gains (default: fresh entropy).
    labels : bool, optional
        Also return the ground-truth labels, as :func:`~xraypack.synth.render_volume`.
    supersample : int, optional
        Sub-voxels per fine-pixel edge at rod surfaces (default automatic).
    max_memory : int, optional
        Bytes the volume, the labels and the working arrays may take (default:
        the memory available now); more is refused before allocating.

    Returns
    -------
    volume : Volume
        With ``voxel_size``; data ``(nz, ny, nx)`` of `dtype`.
    labels : (nz, ny, nx) ndarray, only if `labels`
        Rod ``i`` of the table is label ``i + 1``, 0 elsewhere.

    Raises
    ------
    InputError
        As :func:`~xraypack.synth.render_ct`, and for ``dy != dx``, a
        non-positive `photons`, fewer than 2 `angles`, an unknown spectrum,
        filter or wall material.
    """
    photons, angles, gain_sigma, s, rod_level, air, scale, energies, weights = _check_options(
        photons=photons, angles=angles, gain_sigma=gain_sigma, spectrum=spectrum, filter_name=filter_name,
        oversample=oversample, wall_material=wall_material, dtype=dtype, rod_level=rod_level, air=air,
        full_scale=full_scale)
    wall = nonneg("wall", wall)
    floor = wall if floor is None else nonneg("floor", floor)
    entropy = seed_entropy(seed)
    check_rods(table)
    table = table_in_mm(table)
    if table.is_periodic and (wall > 0 or floor > 0):
        raise InputError("wall: a periodic box has no container wall or floor")
    grid = resolve_grid(table, voxel_size, shape, origin, margin=margin, wall=wall, floor=floor)
    dz, dy, dx = grid.voxel_size
    if not math.isclose(dy, dx, rel_tol=1e-9):
        raise InputError(f"voxel_size: projection CT needs equal x and y voxel sizes, got dy = {dy:g}, dx = {dx:g} mm")
    check_rods(table, grid)
    nz, ny, nx = grid.shape
    fine = Grid((nz, s * ny, s * nx), (dz, dy / s, dx / s), grid.origin)
    supersample = check_supersample(supersample, table, fine.voxel_size)
    geo = _geometry(table, grid, s, wall, floor)
    n_angles = angles if angles is not None else int(math.ceil(0.5 * math.pi * max(nx, ny)))
    has_wall = wall > 0 or floor > 0
    check_grid_memory(grid, np.dtype(DTYPES[dtype]).itemsize
                      + (np.dtype(label_dtype(table.n)).itemsize if labels else 0),
                      extra=_work_bytes(grid, geo, n_angles, labels, has_wall), max_memory=max_memory)

    mu_rod = mu_linear("acrylic", energies)
    mu_wall = mu_linear(wall_material, energies)
    mu_ref = float(np.sum(weights * mu_rod))
    theta = np.arange(n_angles) * (180.0 / n_angles)
    gains = np.ones(geo["P"])
    if gain_sigma > 0:
        gains = np.maximum(1.0 + gain_sigma * np.random.default_rng([entropy, 1]).standard_normal(geo["P"]), 0.01)
    walls = _wall_factors(table, grid, fine, wall, floor, supersample) if has_wall else None

    rods = RodArrays.from_table(table)
    out = np.empty(grid.shape, dtype=DTYPES[dtype])
    lab = np.zeros(grid.shape, dtype=label_dtype(table.n)) if labels else None
    info = np.iinfo(out.dtype) if out.dtype.kind == "u" else None
    beam = dict(mu_rod=mu_rod, mu_wall=mu_wall, weights=weights, photons=photons, gains=gains, theta=theta,
                filter_name=filter_name, entropy=entropy)
    c = s // 2
    for k0 in range(0, nz, SLAB):
        k1 = min(k0 + SLAB, nz)
        frac = np.zeros((k1 - k0, s * ny, s * nx), dtype=np.float32)
        flab = np.zeros(frac.shape, dtype=lab.dtype) if labels else None
        render_slab(rods, fine, k0, k1, frac, labels=flab, supersample=supersample)
        if labels:
            lab[k0:k1] = flab[:, c::s, c::s]
        del flab
        for kk in range(k0, k1):
            f_rod = frac[kk - k0]
            f_wall = None
            if walls is not None:
                f_wall = walls["wall_z"][kk] * walls["annulus"] + walls["floor_z"][kk] * walls["disk_out"]
                np.minimum(f_wall, 1.0 - f_rod, out=f_wall)
                np.maximum(f_wall, 0.0, out=f_wall)
            mu = _slice_mu(f_rod, f_wall, kk, geo, beam)
            g = air + (rod_level - air) * (mu / mu_ref)
            g *= scale
            if info is not None:
                np.rint(g, out=g)
                np.clip(g, info.min, info.max, out=g)
            out[kk] = g
        del frac
    vol = Volume(data=out, voxel_size=grid.voxel_size, path=None, voxel_size_source="option")
    return (vol, lab) if labels else vol


def _wall_factors(table, grid: Grid, fine: Grid, wall: float, floor: float, supersample: int) -> dict:
    """Fine-pixel wall annulus and outer disk, and the per-plane wall and floor fractions."""
    nz = grid.shape[0]
    _, nyf, nxf = fine.shape
    _, dyf, dxf = fine.voxel_size
    r_out = table.container_radius + wall
    disk_out = _kernels.disk_image(nyf, nxf, fine.origin[1], fine.origin[2], dyf, dxf, r_out, supersample)
    disk_in = _kernels.disk_image(nyf, nxf, fine.origin[1], fine.origin[2], dyf, dxf, table.container_radius,
                                  supersample)
    z_top = grid.origin[0] + nz * grid.voxel_size[0]
    return {"annulus": (disk_out - disk_in).astype(np.float32), "disk_out": disk_out.astype(np.float32),
            "wall_z": (plane_overlap(grid, 0.0, z_top) if wall > 0 else np.zeros(nz)).astype(np.float32),
            "floor_z": (plane_overlap(grid, -floor, 0.0) if floor > 0 else np.zeros(nz)).astype(np.float32)}


def _square(plane: np.ndarray, geo: dict) -> np.ndarray:
    """The fine plane in the (nf, nf) square centred on the rotation axis, zero outside its inscribed circle."""
    s, hf, nf = geo["s"], geo["hf"], geo["nf"]
    jcf, icf = s * geo["jc"] + s // 2, s * geo["ic"] + s // 2
    sq = np.zeros((nf, nf))
    # fine pixel (j, i) -> square (j - jcf + hf, i - icf + hf)
    j0, i0 = max(0, jcf - hf), max(0, icf - hf)
    j1, i1 = min(plane.shape[0], jcf - hf + nf), min(plane.shape[1], icf - hf + nf)
    sq[j0 - jcf + hf:j1 - jcf + hf, i0 - icf + hf:i1 - icf + hf] = plane[j0:j1, i0:i1]
    yy, xx = np.ogrid[-hf:hf + 1, -hf:hf + 1]
    sq[yy * yy + xx * xx > hf * hf] = 0.0
    return sq


def _slice_mu(f_rod, f_wall, kk: int, geo: dict, beam: dict) -> np.ndarray:
    """The reconstructed attenuation (1/mm) of one z-plane, (ny, nx) of the coarse grid."""
    from skimage.transform import iradon, radon

    s, d, theta = geo["s"], geo["d"], beam["theta"]
    n_a = theta.size
    h_mat, h_fov = geo["h_mat"], geo["h_fov"]
    nf = geo["nf"]
    # path lengths (mm) through each material along every fine ray
    paths = []
    for f in (f_rod, f_wall):
        if f is None or not np.any(f):
            paths.append(None)
            continue
        paths.append(radon(_square(f, geo), theta=theta, circle=True, preserve_range=True) * (d / s))
    att = np.zeros((len(beam["weights"]), nf, n_a))
    for path, mu in zip(paths, (beam["mu_rod"], beam["mu_wall"])):
        if path is not None:
            att += mu[:, None, None] * path[None]
    t_fine = np.tensordot(beam["weights"], np.exp(-att), axes=1)
    # a detector pixel records the mean transmission of its fine rays
    t_det = np.ones((geo["P"], n_a))
    t_det[h_fov - h_mat:h_fov + h_mat + 1] = t_fine.reshape(2 * h_mat + 1, s, n_a).mean(axis=1)
    expected = beam["gains"][:, None] * t_det
    if beam["photons"] is not None:
        n0 = beam["photons"]
        counts = np.random.default_rng([beam["entropy"], 0, kk]).poisson(n0 * expected).astype(np.float64)
        proj = -np.log(np.maximum(counts, 0.5) / n0)
    else:
        proj = -np.log(expected)
    rec = iradon(proj / d, theta=theta, output_size=geo["P"], filter_name=beam["filter_name"],
                 interpolation="linear", circle=False, preserve_range=True)
    ny, nx = f_rod.shape[0] // s, f_rod.shape[1] // s
    r0, c0 = h_fov - geo["jc"], h_fov - geo["ic"]
    return rec[r0:r0 + ny, c0:c0 + nx]
