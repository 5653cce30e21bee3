"""Physical checks of a rod table before and after the analysis: what cannot be a packing.

- rod centres outside the container (a rod's centre lies inside its body,
  and the body inside the container): counted; more than
  :data:`FAR` container sizes away means the table's frame is wrong;
- overlapping rods: pairs whose axis segments are closer than
  ``(1 - OVERLAP) (a_i + a_j)``;
- phi above 1 in any bin or region, which only overlapping rods can give.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..rodtable import RodTable

__all__ = ["outside_rods", "overlapping_pairs", "segment_distances", "check_frame", "phi_warnings",
           "FAR", "OVERLAP"]

#: Rod centres farther than this many container sizes from the container are refused.
FAR = 10.0
#: Relative overlap (of the sum of the radii) that counts as rods overlapping.
OVERLAP = 0.05
#: Voxels a scanned table's rods may overlap by besides (their centres and sizes are measured).
SCAN_SLACK = 0.5
#: Largest number of candidate pairs examined for overlaps (memory bound; beyond, they are sampled).
MAX_PAIRS = 5_000_000
#: Tables up to this many rods are always checked for overlaps.
CHECK_RODS = 100_000


def outside_rods(table: RodTable) -> tuple[np.ndarray, np.ndarray]:
    """Which rod centres lie outside the container, and how far outside (0 inside), in the table's units.

    Parameters
    ----------
    table : RodTable
        The rods and their container.

    Returns
    -------
    outside : (n,) ndarray of bool
        Centres more than 1e-9 container sizes outside.
    distance : (n,) ndarray of float
        Distance of each centre outside the container (table units; 0 inside).
    """
    c = table.centers
    r = np.hypot(c[:, 0], c[:, 1])
    d = np.maximum.reduce([r - table.container_radius, -c[:, 2], c[:, 2] - table.container_height,
                           np.zeros(table.n)])
    tol = 1e-9 * max(table.container_radius, table.container_height)
    return d > tol, d


def check_frame(table: RodTable, where: str = "rod table") -> str | None:
    """Refuse rods far outside the container; a warning text for those just outside (or None).

    Parameters
    ----------
    table : RodTable
        The rods and their container (periodic and empty tables are not checked).
    where : str, optional
        What the table is, for the messages.

    Returns
    -------
    warning : str or None
        How many centres lie outside the container and how far, or None if none do.

    Raises
    ------
    InputError
        If a centre lies more than :data:`FAR` container sizes outside.
    """
    if table.is_periodic or table.n == 0:
        return None
    out, d = outside_rods(table)
    if not out.any():
        return None
    size = max(table.container_radius, table.container_height)
    far = d > FAR * size
    u = table.units
    if far.any():
        raise InputError(f"{where}: {int(far.sum())} of {table.n} rod centres lie more than {FAR:g} container "
                         f"sizes outside the container (up to {float(d.max()):.3g} {u}); is the container "
                         "(container_radius, container_height) or the frame right?")
    return (f"{int(out.sum())} of {table.n} rod centres lie outside the container (up to {float(d.max()):.3g} {u} "
            f"beyond R = {table.container_radius:.4g} or outside 0 < z < H = {table.container_height:.4g}); "
            "the global phi counts their whole volume, the profiles only the part inside")


def segment_distances(p1: np.ndarray, u1: np.ndarray, h1: np.ndarray,
                      p2: np.ndarray, u2: np.ndarray, h2: np.ndarray) -> np.ndarray:
    """Shortest distance between segments ``p + t u``, ``|t| <= h`` (rows are pairs).

    Parameters
    ----------
    p1, p2 : (M, 3) ndarray
        Segment centres (mm).
    u1, u2 : (M, 3) ndarray
        Unit axes.
    h1, h2 : (M,) ndarray
        Half lengths (mm).

    Returns
    -------
    d : (M,) ndarray of float
        Distance of each pair of segments (mm).
    """
    w = p1 - p2
    b = np.einsum("ij,ij->i", u1, u2)
    d = np.einsum("ij,ij->i", u1, w)
    e = np.einsum("ij,ij->i", u2, w)
    den = 1.0 - b * b
    par = den < 1e-12
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(par, 0.0, (b * e - d) / np.where(par, 1.0, den))
    s = np.clip(s, -h1, h1)
    t = np.clip(b * s + e, -h2, h2)
    s = np.clip(b * t - d, -h1, h1)
    t = np.clip(b * s + e, -h2, h2)
    diff = w + s[:, None] * u1 - t[:, None] * u2
    return np.sqrt(np.einsum("ij,ij->i", diff, diff))


def overlapping_pairs(table: RodTable, *, overlap: float = OVERLAP) -> int:
    """Number of rod pairs whose bodies overlap by more than `overlap` of the sum of their radii.

    The axis segments (the full length for cylinders, the straight part for
    spherocylinders) are compared; a cylinder pair is counted only when
    their axes are that close, so flat ends touching side on are not
    overlaps. Periodic images are not considered. A scanned table (one with
    a ``voxel_size`` in its metadata) is measured, not constructed: its rods
    may overlap by up to :data:`SCAN_SLACK` voxel besides.

    Parameters
    ----------
    table : RodTable
        The rods.
    overlap : float, optional
        Relative overlap, of the sum of the two radii, that counts.

    Returns
    -------
    n : int
        Number of overlapping pairs (among at most :data:`MAX_PAIRS` sampled candidate pairs).
    """
    from scipy.spatial import cKDTree

    if table.n < 2:
        return 0
    a = 0.5 * table.diameters
    h = 0.5 * table.lengths if table.shape == "cylinder" else table.segment_half_lengths()
    reach = float(2 * h.max() + 2 * a.max())
    pairs = cKDTree(table.centers).query_pairs(reach, output_type="ndarray")
    if len(pairs) > MAX_PAIRS:
        pairs = pairs[np.random.default_rng(0).choice(len(pairs), MAX_PAIRS, replace=False)]
    if not len(pairs):
        return 0
    i, j = pairs[:, 0], pairs[:, 1]
    dist = segment_distances(table.centers[i], table.axes[i], h[i], table.centers[j], table.axes[j], h[j])
    slack = 0.0
    if table.source == "scan":
        vs = np.atleast_1d(np.asarray(table.meta.get("voxel_size", 0.0), dtype=np.float64))
        slack = SCAN_SLACK * float(vs.max()) if np.isfinite(vs).all() else 0.0
    return int(np.sum(dist < (1.0 - overlap) * (a[i] + a[j]) - slack))


def phi_warnings(a: object) -> list[str]:
    """Warnings of an :class:`~xraypack.analyse.Analysis`: phi above 1 anywhere, overlapping rods.

    Overlaps are looked for in tables of up to :data:`CHECK_RODS` rods, and in
    any table whose phi exceeds 1.

    Parameters
    ----------
    a : Analysis
        A finished analysis (its phi, profiles, phi_inf and table).

    Returns
    -------
    warnings : list of str
        One line for phi above 1 (with the overlap count) or for overlapping
        rods; empty when neither is found.
    """
    worst, where = a.phi, "the container"
    if a.has_walls:
        for name, coord in (("phi_z", "z"), ("phi_r", "r")):
            p = a.profiles[name]
            if p.value.size and np.nanmax(p.value) > worst:
                k = int(np.nanargmax(p.value))
                worst, where = float(p.value[k]), f"{name} at {coord} = {p.centers[k]:.4g} {a.table.units}"
        if a.phi_inf is not None and a.phi_inf > worst:
            worst, where = a.phi_inf, "phi_inf"
    above = worst > 1.0 + 1e-9
    if not above and a.table.n > CHECK_RODS:
        return []
    n_over = overlapping_pairs(a.table)
    if not above:
        return [f"{n_over} rod pairs overlap by more than {OVERLAP:.0%} of their radii: "
                "the rod volumes count their shared material twice"] if n_over else []
    why = (f"{n_over} rod pairs overlap by more than {OVERLAP:.0%} of their radii"
           if n_over else "no overlapping pairs were found; is the container too small?")
    return [f"phi exceeds 1 (up to {worst:.4g} in {where}): a packing cannot; {why}"]

