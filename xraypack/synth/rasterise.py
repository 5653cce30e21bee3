"""Rod table -> partial-volume fraction of rod material in every voxel.

:func:`render_volume` is the core of the renderer; :mod:`xraypack.synth.ct`
adds what a scanner adds. The grid and its mapping to the container frame are
defined in :mod:`xraypack.synth.grid`.

The cost is proportional to the number of rods times the voxels near each rod:
the volume is worked through in slabs of z-planes, every plane visits only the
rods that reach it, and within a plane only the rod's bounding rectangle at that
height (the planes run in parallel, so no two threads write the same voxel).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..rodtable import RodTable
from ..volume import Volume, check_voxel_size
from . import _kernels
from .grid import Grid, default_grid, rod_bounds

__all__ = ["render_volume", "resolve_grid", "check_rods", "RodArrays", "render_slab", "label_dtype",
           "check_grid_memory", "BentRods", "bend_geometry"]

#: z-planes rendered at a time (bounds the labels' work arrays).
SLAB = 64


@dataclass
class RodArrays:
    """The rods of a table as the kernel's float64 arrays (periodic images included).

    A bent rod (:func:`bend_geometry`) has its chord's midpoint in `centers`,
    its chord's direction in `axes`, half its centre line's arc length in
    `half`, and its arc in `bend_dirs`, `bend_radius` and `bend_sag`
    (sagitta 0: straight; the default for every rod).
    """

    centers: np.ndarray
    axes: np.ndarray
    half: np.ndarray
    radius: np.ndarray
    capsule: bool
    z_lo: np.ndarray
    z_hi: np.ndarray
    index: np.ndarray  # row of the table each entry is an image of
    bend_dirs: np.ndarray | None = None
    bend_radius: np.ndarray | None = None
    bend_sag: np.ndarray | None = None

    def __post_init__(self):
        n = len(self.centers)
        if self.bend_sag is None:
            self.bend_sag = np.zeros(n)
        if self.bend_radius is None:
            self.bend_radius = np.full(n, np.inf)
        if self.bend_dirs is None:
            self.bend_dirs = np.zeros((n, 3))
        self.bend_dirs = np.ascontiguousarray(self.bend_dirs, dtype=np.float64)
        self.bend_radius = np.ascontiguousarray(self.bend_radius, dtype=np.float64)
        self.bend_sag = np.ascontiguousarray(self.bend_sag, dtype=np.float64)

    @classmethod
    def from_table(cls, table: RodTable) -> "RodArrays":
        lo, hi = rod_bounds(table)
        centers = table.centers.copy()
        index = np.arange(table.n)
        bent = bend_geometry(table)
        if bent is not None:
            # the bent body lies within its sagitta of the straight rod about its centroid
            pad = bent.sagitta[:, None]
            lo, hi = lo - pad, hi + pad
        if table.is_periodic:
            centers, index, lo, hi = _periodic_images(table, lo, hi)
        extra = {}
        if bent is not None:
            centers = centers - bent.offset[index][:, None] * bent.direction[index]
            extra = dict(bend_dirs=bent.direction[index], bend_radius=bent.radius[index],
                         bend_sag=bent.sagitta[index])
        return cls(
            centers=np.ascontiguousarray(centers, dtype=np.float64),
            axes=np.ascontiguousarray(table.axes[index], dtype=np.float64),
            half=np.ascontiguousarray(table.segment_half_lengths()[index], dtype=np.float64),
            radius=np.ascontiguousarray(0.5 * table.diameters[index], dtype=np.float64),
            capsule=table.shape == "spherocylinder",
            z_lo=lo[:, 2].copy(), z_hi=hi[:, 2].copy(), index=index, **extra,
        )

    @property
    def n(self) -> int:
        return len(self.centers)


#: Largest half angle (radians) of a bent rod's centre-line arc: a quarter circle.
MAX_BEND_ANGLE = 0.5 * np.pi


@dataclass
class BentRods:
    """The arcs of a table's bent rods, one row per table row (mm).

    Attributes
    ----------
    sagitta : (N,) ndarray
        Largest distance of the centre line from its chord (0: straight).
    direction : (N, 3) ndarray
        Unit vector (x, y, z) from the chord's midpoint to the arc's, across the axis.
    radius : (N,) ndarray
        Radius of the centre line's arc (inf for a straight rod).
    half_angle : (N,) ndarray
        Half the angle the arc turns through.
    offset : (N,) ndarray
        Distance along `direction` from the chord's midpoint to the body's centroid.
    """

    sagitta: np.ndarray
    direction: np.ndarray
    radius: np.ndarray
    half_angle: np.ndarray
    offset: np.ndarray

    def chord_midpoints(self, table: RodTable) -> np.ndarray:
        """(N, 3) midpoints of the chords between the centre lines' ends.

        Parameters
        ----------
        table : RodTable
            The table these arcs are of.

        Returns
        -------
        (N, 3) ndarray
        """
        return table.centers - self.offset[:, None] * self.direction

    def centre_line(self, table: RodTable, t) -> np.ndarray:
        """Points of every rod's centre line at fractions `t` (-1 to 1) of its half arc length.

        Parameters
        ----------
        table : RodTable
            The table these arcs are of.
        t : array_like
            Fractions of the half arc length from the middle, -1 to 1.

        Returns
        -------
        (N, len(t), 3) ndarray
            x, y, z.
        """
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        c = self.chord_midpoints(table)[:, None, :]
        u, n = table.axes[:, None, :], self.direction[:, None, :]
        phi = self.half_angle[:, None] * t[None, :]
        rb = np.where(np.isfinite(self.radius), self.radius, 0.0)[:, None]
        h = table.segment_half_lengths()[:, None]
        straight = (self.sagitta == 0)[:, None]
        along = np.where(straight, h * t[None, :], rb * np.sin(phi))
        across = np.where(straight, 0.0, rb * (np.cos(phi) - np.cos(self.half_angle)[:, None]))
        return c + along[..., None] * u + across[..., None] * n


def _arc_radius(half_length, sagitta):
    """The radius ``R`` of an arc of half length ``h`` and sagitta ``s``: ``s = R (1 - cos(h / R))`` (bisection on h / R)."""
    ratio = sagitta / half_length
    lo, hi = np.zeros_like(ratio), np.full_like(ratio, MAX_BEND_ANGLE)
    for _ in range(64):
        mid = 0.5 * (lo + hi)
        f = (1.0 - np.cos(mid)) / np.maximum(mid, 1e-300)
        below = f < ratio
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    beta = 0.5 * (lo + hi)
    return half_length / np.maximum(beta, 1e-300), beta


def bend_geometry(table: RodTable) -> BentRods | None:
    """The arcs of the rods of a table with a ``bend`` column (None without one, or when no rod is bent).

    ``bend`` is the sagitta of each rod's centre line (the arc between the
    centres of its end faces, or of its caps for a spherocylinder), in the
    table's units; 0 is a straight rod. Optional ``bend_ux``, ``bend_uy``,
    ``bend_uz`` give the direction from the chord to the arc (made
    perpendicular to the axis); without them a fixed perpendicular is used.
    The table's centre is the centroid of the bent body; ``length`` stays the
    end-to-end length along the centre line, and a flat bent rod's volume is
    ``pi a^2 L`` (Pappus).

    Parameters
    ----------
    table : RodTable

    Returns
    -------
    BentRods or None

    Raises
    ------
    InputError
        A negative or non-finite bend, a bend of more than a quarter circle, or
        a direction along the axis.
    """
    if "bend" not in table.columns:
        return None
    sag = np.asarray(table.columns["bend"], dtype=np.float64)
    if not np.all(np.isfinite(sag)) or np.any(sag < 0):
        i = int(np.flatnonzero(~(np.isfinite(sag) & (sag >= 0)))[0])
        raise InputError(f"rod table: bend of rod id {int(table.ids[i])} is {sag[i]!r}; "
                         "must be a sagitta >= 0 in the table's units")
    if not np.any(sag > 0):
        return None
    h = table.segment_half_lengths()
    a = 0.5 * table.diameters
    limit = h * (1.0 - np.cos(MAX_BEND_ANGLE)) / MAX_BEND_ANGLE
    if np.any(sag > limit * (1 + 1e-12)):
        i = int(np.flatnonzero(sag > limit * (1 + 1e-12))[0])
        raise InputError(f"rod table: bend of rod id {int(table.ids[i])} is {sag[i]:.4g} {table.units}; "
                         f"at most {limit[i]:.4g} (a quarter circle of its centre line)")
    u = table.axes
    if all(k in table.columns for k in ("bend_ux", "bend_uy", "bend_uz")):
        d = np.column_stack([np.asarray(table.columns[k], dtype=np.float64) for k in ("bend_ux", "bend_uy", "bend_uz")])
    else:
        d = np.where((np.abs(u[:, 0]) < 0.9)[:, None], [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    d = d - np.sum(d * u, axis=1)[:, None] * u
    norm = np.linalg.norm(d, axis=1)
    bad = (sag > 0) & ~(norm > 1e-9)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"rod table: bend direction of rod id {int(table.ids[i])} is along its axis or not finite")
    d = d / np.where(norm > 1e-9, norm, 1.0)[:, None]
    bent = sag > 0
    rb, beta = np.full_like(sag, np.inf), np.zeros_like(sag)
    rb[bent], beta[bent] = _arc_radius(h[bent], sag[bent])
    offset = np.zeros_like(sag)
    R, al, aa = rb[bent], beta[bent], a[bent]
    # the centroid's distance from the bend axis: a torus sector (Pappus), with a spherocylinder's two caps
    tube = (R + aa * aa / (4 * R)) * np.sin(al) / al
    if table.shape == "spherocylinder":
        v_tube, v_caps = np.pi * aa**2 * 2 * R * al, 4.0 / 3.0 * np.pi * aa**3
        caps = R * np.cos(al) - 3.0 / 8.0 * aa * np.sin(al)
        tube = (v_tube * tube + v_caps * caps) / (v_tube + v_caps)
    offset[bent] = tube - R * np.cos(al)
    return BentRods(sagitta=sag, direction=d, radius=rb, half_angle=beta, offset=offset)


def _periodic_images(table: RodTable, lo, hi):
    """Every periodic image of every rod that reaches into the box [-S/2, S/2]^2 x [0, S]."""
    size = float(table.meta["box_size"])
    box_lo = np.array([-0.5 * size, -0.5 * size, 0.0])
    box_hi = box_lo + size
    shifts = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], float) * size
    keep_c, keep_i, keep_lo, keep_hi = [], [], [], []
    for s in shifts:
        inside = np.all((lo + s < box_hi) & (hi + s > box_lo), axis=1)
        idx = np.flatnonzero(inside)
        keep_c.append(table.centers[idx] + s)
        keep_i.append(idx)
        keep_lo.append(lo[idx] + s)
        keep_hi.append(hi[idx] + s)
    return (np.concatenate(keep_c), np.concatenate(keep_i), np.concatenate(keep_lo),
            np.concatenate(keep_hi))


#: Automatic sub-voxel count: (voxels per diameter) x (sub-voxels per edge) >= this.
SUB_PER_DIAMETER = 24


def check_supersample(supersample: int | None, table: RodTable | None = None,
                      voxel_size: float | tuple[float, float, float] | None = None) -> int:
    """The sub-voxel count per edge, validated (1 to 16); None -> automatic.

    Automatic: ``ceil(24 / (voxels per diameter))``, at most 4, for the thinnest
    rod and the largest voxel edge (4 at 6 voxels per diameter, 2 at 16): the
    rendered volume is then right to about 1e-3 (1.3e-3 at 4 voxels per
    diameter) and every voxel's fraction to about 1% of its volume
    (``benchmarks/results/synth_accuracy.csv``, ``docs/performance.md``).

    Parameters
    ----------
    supersample : int or None
        The count asked for; None for the automatic one.
    table : RodTable, optional
        The rods (their thinnest diameter), for the automatic count.
    voxel_size : float or (dz, dy, dx), optional
        mm, for the automatic count.

    Returns
    -------
    int
        Sub-voxels per edge, 1 to 16 (4 when automatic without rods).

    Raises
    ------
    InputError
        `supersample` not an integer from 1 to 16, or a bad `voxel_size` for the automatic count.
    """
    if supersample is None:
        if table is None or table.n == 0:
            return 4
        vpd = float(table.diameters.min()) / max(check_voxel_size(voxel_size))
        return int(min(4, max(1, np.ceil(SUB_PER_DIAMETER / vpd - 1e-9))))
    if not (isinstance(supersample, (int, np.integer)) and 1 <= supersample <= 16):
        raise InputError(f"supersample: must be an integer from 1 to 16, got {supersample!r}")
    return int(supersample)


def label_dtype(n_rods: int):
    """uint16 for up to 65535 rods, else uint32 (label 0 is background).

    Parameters
    ----------
    n_rods : int

    Returns
    -------
    numpy dtype class
    """
    return np.uint16 if n_rods < 65535 else np.uint32


def check_grid_memory(grid: Grid, bytes_per_voxel: int, *, extra: float = 0, max_memory: int | None = None) -> None:
    """InputError before allocating when the grid's volumes (and `extra` bytes) would not fit.

    The limit is `max_memory` bytes, or the memory available now
    (:func:`xraypack.memory.check_fits`).

    Parameters
    ----------
    grid : Grid
        The voxel grid.
    bytes_per_voxel : int
        Bytes of the volumes per voxel.
    extra : float
        Further bytes needed.
    max_memory : int, optional
        Bytes the volumes may take (default: the memory available now).

    Raises
    ------
    InputError
        The volumes would not fit.
    """
    from ..memory import check_fits

    need = float(np.prod(np.asarray(grid.shape, dtype=np.float64))) * bytes_per_voxel + extra
    shape = "x".join(str(int(n)) for n in grid.shape)
    check_fits(f"grid of {shape} voxels", need, max_memory=max_memory,
               hint="use a larger voxel size or a smaller shape")


def table_in_mm(table: RodTable) -> RodTable:
    """The table with lengths in mm (:meth:`xraypack.rodtable.RodTable.in_mm`), its ``bend`` column too.

    Parameters
    ----------
    table : RodTable

    Returns
    -------
    RodTable
    """
    out = table.in_mm()
    if out is not table and "bend" in table.columns and table.container_radius > 0:
        scale = out.container_radius / table.container_radius
        out.columns = {**out.columns, "bend": np.asarray(table.columns["bend"], dtype=np.float64) * scale}
    return out


def check_rods(table: RodTable, grid: Grid | None = None) -> None:
    """InputError unless the table has rods in the container frame (and, with `grid`, inside it).

    Without `grid`: the table must have rods, and every rod centre must lie in
    the container (``r <= R``, ``0 <= z``; a periodic box is not checked),
    which catches tables in another frame (a corner origin, voxel units).
    With `grid`: every rod must lie inside the volume (to half a voxel).

    Parameters
    ----------
    table : RodTable
    grid : Grid, optional

    Raises
    ------
    InputError
        No rods, a centre outside the container, or a rod outside the grid.
    """
    if table.n == 0:
        raise InputError("rod table: has no rods to render")
    if table.is_periodic:
        return
    if grid is None:
        r = np.hypot(table.centers[:, 0], table.centers[:, 1])
        tol = 1e-9 * max(table.container_radius, table.container_height)
        bad = (r > table.container_radius + tol) | (table.centers[:, 2] < -tol)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise InputError(
                f"rod table: {int(bad.sum())} rod centre(s) outside the container (first: id "
                f"{int(table.ids[i])} at r = {r[i]:.4g}, z = {table.centers[i, 2]:.4g} {table.units}; "
                f"R = {table.container_radius:.4g}); the frame has its origin on the container axis at the floor"
            )
        return
    lo, hi = rod_bounds(table)
    g_lo, g_hi = grid.lower, grid.upper
    # up to half a voxel outside is tolerated (and cut off)
    tol = 0.5 * np.asarray(grid.voxel_size[::-1])
    out = np.any(lo < g_lo - tol, axis=1) | np.any(hi > g_hi + tol, axis=1)
    if np.any(out):
        r = int(np.flatnonzero(out)[0])
        raise InputError(
            f"rod table: {int(out.sum())} rod(s) reach outside the volume (first: id {int(table.ids[r])}, "
            f"extent x,y,z {np.round(lo[r], 4).tolist()} to {np.round(hi[r], 4).tolist()} mm; "
            f"volume {np.round(g_lo, 4).tolist()} to {np.round(g_hi, 4).tolist()} mm)"
        )


def _plane_lists(rods: RodArrays, grid: Grid, k0: int, k1: int):
    """CSR lists of the rods whose voxels may lie in each plane k0 <= k < k1."""
    dz = grid.voxel_size[0]
    z0 = grid.origin[0]
    half_diag = 0.5 * float(np.sqrt(np.sum(np.square(grid.voxel_size))))
    kmin = np.ceil((rods.z_lo - half_diag - z0) / dz - 0.5).astype(np.int64)
    kmax = np.floor((rods.z_hi + half_diag - z0) / dz - 0.5).astype(np.int64)
    kmin = np.maximum(kmin, k0)
    kmax = np.minimum(kmax, k1 - 1)
    valid = np.flatnonzero(kmax >= kmin)
    counts = kmax[valid] - kmin[valid] + 1
    rod_of = np.repeat(valid, counts)
    starts = np.repeat(np.cumsum(counts) - counts, counts)
    plane_of = np.repeat(kmin[valid], counts) + (np.arange(rod_of.size) - starts) - k0
    order = np.argsort(plane_of, kind="stable")
    ptr = np.zeros(k1 - k0 + 1, dtype=np.int64)
    np.cumsum(np.bincount(plane_of, minlength=k1 - k0), out=ptr[1:])
    return ptr, np.ascontiguousarray(rod_of[order], dtype=np.int64)


def render_slab(rods: RodArrays, grid: Grid, k0: int, k1: int, out: np.ndarray, *,
                labels: np.ndarray | None = None, supersample: int = 4) -> None:
    """Render planes ``k0 <= k < k1`` into `out` (float32, shape ``(k1 - k0, ny, nx)``).

    Adds each rod's fraction and clips the sum at 1 (overlapping rods do not
    make denser material). With `labels` (same shape, integer), sets the label
    ``table row + 1`` of the deepest rod containing each voxel centre.

    Parameters
    ----------
    rods : RodArrays
    grid : Grid
    k0, k1 : int
        The planes.
    out : (k1 - k0, ny, nx) float32 ndarray
        Fractions are added, then clipped at 1.
    labels : (k1 - k0, ny, nx) int ndarray, optional
    supersample : int
        Sub-voxels per edge in voxels cut by a surface.
    """
    ptr, plane_rods = _plane_lists(rods, grid, k0, k1)
    want = labels is not None
    if want:
        lab = np.zeros(out.shape, dtype=np.int32)
        depth = np.zeros(out.shape, dtype=np.float32)
    else:
        lab = np.zeros((1, 1, 1), dtype=np.int32)
        depth = np.zeros((1, 1, 1), dtype=np.float32)
    _kernels.render_planes(
        out, lab, depth, k0, np.asarray(grid.origin, dtype=np.float64),
        np.asarray(grid.voxel_size, dtype=np.float64), rods.centers, rods.axes, rods.half,
        rods.radius, rods.capsule, ptr, plane_rods, int(supersample), want,
        rods.bend_dirs, rods.bend_radius, rods.bend_sag,
    )
    np.minimum(out, 1.0, out=out)
    if want:
        # kernel labels are image rows + 1; map periodic images to their table row
        rows = np.concatenate([[0], rods.index + 1])
        labels[...] = rows[lab]


def resolve_grid(table: RodTable, voxel_size: float | tuple[float, float, float],
                 shape: tuple[int, int, int] | None = None, origin: tuple[float, float, float] | None = None, *,
                 margin: float | None = None, wall: float = 0.0, floor: float | None = None) -> Grid:
    """The grid asked for: `shape` and `origin` if given, else :func:`default_grid`'s.

    Parameters
    ----------
    table : RodTable
        The rods, mm (for the default grid).
    voxel_size : float or (dz, dy, dx)
        mm.
    shape : (nz, ny, nx), optional
        Voxels.
    origin : (z0, y0, x0), optional
        mm; default with `shape`: the axis at the x-y centre, the floor at z 0.
    margin : float, optional
        mm of air around the container (default grid).
    wall : float
        Wall thickness, mm (default grid).
    floor : float, optional
        Floor thickness, mm (default grid).

    Returns
    -------
    Grid
        Shape (voxels), voxel size and origin (mm).

    Raises
    ------
    InputError
        A bad voxel size, or `origin` without `shape`.
    """
    vs = check_voxel_size(voxel_size, name="voxel_size")
    if shape is None and origin is None:
        return default_grid(table, vs, margin=margin, wall=wall, floor=floor)
    if shape is None:
        raise InputError("shape: must be given with origin (nz, ny, nx)")
    shape = tuple(int(n) for n in shape)
    if origin is None:
        # axis at the x-y centre, floor at the bottom of slice 0
        origin = (0.0, -0.5 * shape[1] * vs[1], -0.5 * shape[2] * vs[2])
    return Grid(shape, vs, origin)


def render_volume(table: RodTable, *, voxel_size: float | tuple[float, float, float],
                  shape: tuple[int, int, int] | None = None, origin: tuple[float, float, float] | None = None,
                  margin: float | None = None, labels: bool = False, supersample: int | None = None,
                  max_memory: int | None = None) -> Volume | tuple[Volume, np.ndarray]:
    """Partial-volume fraction of rod material in every voxel.

    Parameters
    ----------
    table : RodTable
        Rods in the container frame, flat-ended cylinders or spherocylinders
        (``table.shape``); a periodic box (``meta['geometry'] ==
        'periodic_box'``) is rendered with its periodic images. Lengths in
        another unit than mm are converted (:func:`table_in_mm`).
        A ``bend`` column (sagitta, with ``bend_ux``, ``bend_uy``,
        ``bend_uz`` for its direction) renders bent rods (:func:`bend_geometry`).
    voxel_size : float or (dz, dy, dx)
        mm (anisotropic allowed).
    shape : (nz, ny, nx), optional
        Default: the container plus `margin` (:func:`~xraypack.synth.grid.default_grid`).
    origin : (z0, y0, x0), optional
        mm, the outer corner of voxel (0, 0, 0); voxel ``(k, j, i)`` has its
        centre at ``z = z0 + (k + 0.5) dz``, ``y = y0 + (j + 0.5) dy``,
        ``x = x0 + (i + 0.5) dx``. Default with `shape`: the container axis at
        the x-y centre and ``z0 = 0``.
    margin : float, optional
        mm of air around the container for the default shape (two voxels).
    labels : bool, optional
        Also return the ground-truth label volume.
    supersample : int, optional
        Sub-voxels per edge in voxels cut by a rod surface; default automatic,
        from the voxels per diameter (:func:`check_supersample`).
    max_memory : int, optional
        Bytes the volumes may take (default: the memory available now).

    Returns
    -------
    volume : Volume
        float32 ``(nz, ny, nx)`` fraction in [0, 1] (overlaps clipped at 1).
        Its grid is ``resolve_grid(table, voxel_size, shape, origin)``.
    labels : ndarray, only if `labels`
        uint16 (uint32 beyond 65534 rods): voxel whose centre is inside rod
        ``i`` (table row) is ``i + 1``; 0 elsewhere; the deepest rod wins
        where rods overlap.

    Raises
    ------
    InputError
        No rods, a bad voxel size or shape, a rod reaching outside the volume,
        or volumes larger than `max_memory`.
    """
    check_rods(table)
    table = table_in_mm(table)
    supersample = check_supersample(supersample, table, voxel_size)
    grid = resolve_grid(table, voxel_size, shape, origin, margin=margin)
    check_rods(table, grid)
    rods = RodArrays.from_table(table)
    check_grid_memory(grid, 4 + (np.dtype(label_dtype(table.n)).itemsize if labels else 0), max_memory=max_memory)
    out = np.zeros(grid.shape, dtype=np.float32)
    lab = np.zeros(grid.shape, dtype=label_dtype(table.n)) if labels else None
    for k0 in range(0, grid.shape[0], SLAB):
        k1 = min(k0 + SLAB, grid.shape[0])
        render_slab(rods, grid, k0, k1, out[k0:k1],
                    labels=None if lab is None else lab[k0:k1], supersample=supersample)
    vol = Volume(data=out, voxel_size=grid.voxel_size, path=None, voxel_size_source="option")
    return (vol, lab) if labels else vol
