"""The container: its axis, inner radius and floor, found from the scan.

The acrylic wall and floor are as bright as the rods. Averaged over a slab of
slices, the binarised wall is a ring that is foreground in every slice, while
rods fill only a fraction of each pixel column. Per slab, the inner edge of
that ring (the innermost ring pixel in each of 180 angular sectors) is fitted
with a circle (algebraic least squares, outliers beyond 2 voxels dropped and
refitted); the RMS distance of the edge points from the circle is the
reported residual. The axis is the line through the slab centres; the floor
is where the foreground fraction inside the wall falls from 1 to half way to
its value in the packing.

Positions here are in mm, image order, with the volume's corner at 0: voxel
``k`` spans ``[k, k+1] * dz``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

from ..errors import InputError

if TYPE_CHECKING:
    from collections.abc import Sequence

    from numpy.typing import ArrayLike

__all__ = ["Container", "ContainerMask", "VERTICAL", "axis_rotation", "find_container", "fit_circle"]

#: The axis of an upright container (image order z, y, x).
VERTICAL = (1.0, 0.0, 0.0)
#: Of the wall ring's 180 sectors, the fewest that must be seen (half the circle).
MIN_ARC_SECTORS = 90
#: Pixels inside the wall's plateau in which a dense packing's dip against the wall is looked for.
DIP_REACH = 4.0

@dataclass(frozen=True)
class ContainerMask:
    """The container interior, computed for any block of the volume (never whole).

    ``kind`` None: no mask; ``'floor'``: above the floor; ``'full'``: above the
    floor and inside the inner radius. A voxel is inside when its centre is.
    With a tilted `axis` (unit vector, image order z, y, x) "above the floor"
    is along the axis and the radius is the distance from it; the axis passes
    through ``(floor, center)``.

    Indexing (``mask[k0:k1]``, ``mask[k]``, ...) gives the bool ndarray of
    that block.

    Parameters
    ----------
    kind : {None, 'floor', 'full'}
    shape : tuple of int
        ``(nz, ny, nx)`` voxels of the whole volume.
    spacing : tuple of float
        ``(dz, dy, dx)`` mm.
    floor : float
        z (mm, volume corner at 0) where the axis meets the floor.
    center : tuple of float
        ``(cy, cx)`` mm: the axis at the floor.
    radius : float
        Inner radius, mm.
    axis : tuple of float
        Unit vector, image order, pointing up.
    """

    kind: str | None
    shape: tuple
    spacing: tuple
    floor: float = 0.0
    center: tuple = (0.0, 0.0)
    radius: float = math.inf
    axis: tuple = VERTICAL

    def __getitem__(self, key):
        key = key if isinstance(key, tuple) else (key,)
        key = key + (slice(None),) * (3 - len(key))
        idx = [np.arange(n)[k] for n, k in zip(self.shape, key)]
        z, y, x = ((np.atleast_1d(i) + 0.5) * d for i, d in zip(idx, self.spacing))
        if tuple(self.axis) != VERTICAL:
            m = self._tilted(z, y, x)
        else:
            m = np.broadcast_to((z > self.floor)[:, None, None], (z.size, y.size, x.size))
            if self.kind == "full":
                disk = (y[:, None] - self.center[0]) ** 2 + (x[None, :] - self.center[1]) ** 2 < self.radius ** 2
                m = m & disk[None]
        m = np.ascontiguousarray(m)
        return m.reshape(tuple(i.size for i in idx if np.ndim(i)))

    def _tilted(self, z, y, x):
        t, d2 = self._axial(z[:, None, None], y[None, :, None], x[None, None, :])
        m = t > 0
        if self.kind == "full":
            m = m & (d2 < self.radius ** 2)
        return m

    def _axial(self, z, y, x):
        """Height above the floor along the axis and squared distance from it, at points (z, y, x) mm (broadcast)."""
        u = np.asarray(self.axis, dtype=np.float64)
        wz, wy, wx = z - self.floor, y - self.center[0], x - self.center[1]
        t = wz * u[0] + wy * u[1] + wx * u[2]
        d2 = (wz - t * u[0]) ** 2 + (wy - t * u[1]) ** 2 + (wx - t * u[2]) ** 2
        return t, d2

    def axial_at(self, box: tuple, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Height above the floor (along the axis) and distance from the axis of some voxel centres of a block.

        Parameters
        ----------
        box : tuple of slice
            The block, ``(slice(k0, k1),)`` or a slice per axis (steps of 1).
        idx : (m,) int ndarray
            Flat indices of the voxels in the block.

        Returns
        -------
        t, d : (m,) float64 ndarray
            mm.
        """
        starts, shape = block(self.shape, box)
        pos = np.unravel_index(idx, shape)
        t, d2 = self._axial(*((q + k0 + 0.5) * d for q, k0, d in zip(pos, starts, self.spacing)))
        return t, np.sqrt(np.maximum(d2, 0.0))


def block(shape: Sequence[int], box: tuple) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The first voxel and the shape of a block of a volume.

    Parameters
    ----------
    shape : (nz, ny, nx)
        The volume.
    box : tuple of slice
        The block, a slice (of step 1) per axis; missing axes are whole.

    Returns
    -------
    starts, shape : tuple of int
        The block's first voxel in the volume, and its shape.
    """
    box = tuple(box) + (slice(None),) * (3 - len(box))
    bounds = [sl.indices(n) for sl, n in zip(box, shape)]
    if any(step != 1 for _, _, step in bounds):
        raise ValueError(f"block: slices of step 1 only, not {box}")
    return tuple(lo for lo, _, _ in bounds), tuple(max(hi - lo, 0) for lo, hi, _ in bounds)


@dataclass
class Container:
    """Container geometry in the volume's own coordinates (mm, corner at 0).

    Attributes
    ----------
    center : (cy, cx)
        Where the axis meets the inner floor (the frame's origin), y and x.
    radius : float
        Inner radius.
    floor : float
        z of the frame's origin: the axis at the inner floor (0: the bottom of the volume).
    wall_found, floor_found : bool
        Whether the wall and floor were seen in the scan (else: options or defaults).
    residual : float
        RMS distance (mm) of the wall's inner surface points from the fitted cylinder.
    tilt : float
        Axis tilt from the vertical, degrees.
    axis : (uz, uy, ux)
        Unit vector of the axis, image order, pointing up.
    fits : dict
        The surface fits' figures (residuals, errors, points used).
    source : dict
        How each of center, radius, floor was obtained.
    """

    center: tuple
    radius: float
    floor: float
    wall_found: bool = False
    floor_found: bool = False
    residual: float = float("nan")
    tilt: float = 0.0
    source: dict = field(default_factory=dict)
    axis: tuple = VERTICAL
    fits: dict = field(default_factory=dict)
    slabs: np.ndarray | None = field(default=None, repr=False)

    @property
    def origin(self) -> np.ndarray:
        """The frame's origin (z, y, x) mm: the axis at the inner floor."""
        return np.array([self.floor, self.center[0], self.center[1]], dtype=np.float64)

    def rotation(self) -> np.ndarray:
        """:func:`axis_rotation` of the axis: columns the frame's x, y, z in the volume's (x, y, z)."""
        return axis_rotation(self.axis)

    def to_frame(self, points_zyx) -> np.ndarray:
        """Points (..., 3) in volume mm, image order, -> (x, y, z) in the container frame."""
        w = np.asarray(points_zyx, dtype=np.float64) - self.origin
        return w[..., ::-1] @ self.rotation()

    def directions_to_frame(self, dirs_zyx) -> np.ndarray:
        """Directions (..., 3) in image order -> (x, y, z) in the container frame."""
        return np.asarray(dirs_zyx, dtype=np.float64)[..., ::-1] @ self.rotation()

    def height_below(self, top_z: float) -> float:
        """Distance along the axis from the origin to the plane ``z = top_z`` (the top of the volume)."""
        return float((top_z - self.floor) / self.axis[0])

    def disk(self, shape, spacing) -> np.ndarray:
        """(ny, nx) bool: pixel centres inside the inner radius of an upright axis through `center`."""
        return ContainerMask("full", (1,) + tuple(shape[1:]), spacing, -math.inf, self.center, self.radius)[0]

    def interior(self, shape, spacing, kind="full") -> "ContainerMask":
        """The voxels inside the container (above the floor, and inside the wall for ``'full'``)."""
        return ContainerMask(kind, tuple(shape), tuple(spacing), self.floor, tuple(self.center), self.radius,
                             tuple(self.axis))

    @property
    def status(self) -> str:
        """``wall`` (seen), ``option`` (the radius given) or ``not seen``."""
        if self.source.get("radius") == "option":
            return "option"
        return "wall" if self.wall_found else "not seen"

    def as_dict(self) -> dict:
        return {
            "center_y": self.center[0], "center_x": self.center[1], "radius": self.radius,
            "floor": self.floor, "wall_found": self.wall_found, "floor_found": self.floor_found,
            "status": self.status, "wall_fit_residual": self.residual, "axis_tilt_deg": self.tilt,
            "axis": [float(v) for v in self.axis], **self.fits,
            **{f"{k}_from": v for k, v in self.source.items()},
        }


def axis_rotation(axis: Sequence[float]) -> np.ndarray:
    """The smallest rotation taking the volume's z to `axis` (unit vector, image order z, y, x).

    Parameters
    ----------
    axis : (3,) sequence of float
        ``(uz, uy, ux)``, normalised here.

    Returns
    -------
    (3, 3) ndarray
        Columns: the container frame's x, y and z directions in the volume's
        (x, y, z); the identity for an upright axis.
    """
    if tuple(float(v) for v in axis) == VERTICAL:
        return np.eye(3)
    u = np.asarray(axis, dtype=np.float64)[::-1]
    u = u / np.linalg.norm(u)
    k = np.array([-u[1], u[0], 0.0])  # e_z x u
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + K + K @ K / (1.0 + float(u[2]))


def fit_circle(y: ArrayLike, x: ArrayLike) -> tuple[float, float, float, float]:
    """Least-squares circle through points (Kasa fit).

    Parameters
    ----------
    y, x : (n,) array_like
        The points' coordinates (any one unit, e.g. mm).

    Returns
    -------
    cy, cx, r : float
        Centre and radius, in the unit of the points.
    rms : float
        RMS distance of the points from the circle, same unit.
    """
    y = np.asarray(y, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    A = np.column_stack([2 * y, 2 * x, np.ones_like(x)])
    b = y * y + x * x
    (cy, cx, c), *_ = np.linalg.lstsq(A, b, rcond=None)
    r = math.sqrt(max(c + cy * cy + cx * cx, 0.0))
    res = np.hypot(y - cy, x - cx) - r
    return cy, cx, r, float(np.sqrt(np.mean(res**2)))


def _ring_fit(frac, spacing_yx, thin=None):
    """Fit the wall ring in a foreground-fraction image: ``(cy, cx, r_in, rms, r_out)``, or None if no ring.

    `thin` (bool image, optional): pixels that are wall material on average
    (the slab's mean grey value above the threshold), where a thin wall's
    partial voxels keep its fraction below the ring's level.
    """
    raw = frac
    # Noise flips a few per cent of the wall voxels: smooth one pixel before
    # thresholding; a thin wall (2-3 voxels), which the smoothing lowers below
    # the level, counts where the slab's own fraction reaches it.
    frac = ndimage.gaussian_filter(frac, 1.0)
    ring = frac >= 0.75
    if thin is not None:
        ring = ring | thin
    if ring.sum() < 50:
        return None
    lab, n = ndimage.label(ring, structure=np.ones((3, 3)))
    if n == 0:
        return None
    sizes = np.bincount(lab.ravel())[1:]
    big = int(np.argmax(sizes)) + 1
    jj, ii = np.nonzero(lab == big)
    ny, nx = frac.shape
    # A wall ring spans most of the field of view.
    if (jj.max() - jj.min()) < 0.5 * ny and (ii.max() - ii.min()) < 0.5 * nx:
        return None
    dy, dx = spacing_yx
    y, x = (jj + 0.5) * dy, (ii + 0.5) * dx
    cy, cx, r, _ = fit_circle(y, x)
    ang = np.arctan2(y - cy, x - cx)
    rad = np.hypot(y - cy, x - cx)
    sector = ((ang + np.pi) / (2 * np.pi) * 180).astype(int) % 180
    # The outer edge of the wall (the outermost ring pixel of each of 180
    # sectors): rods leaning on the wall hide its inner edge, never the outer.
    order = np.lexsort((-rad, sector))
    first = np.ones(order.size, dtype=bool)
    first[1:] = sector[order][1:] != sector[order][:-1]
    pick = order[first]
    # The ring must close around the axis, but for the sectors outside the
    # view (a container partly outside the field of view): two thirds of the
    # sectors in view, and at least half the circle.
    t = (np.arange(180) + 0.5) / 180 * 2 * np.pi - np.pi
    sy, sx = cy + r * np.sin(t), cx + r * np.cos(t)
    in_view = int(np.count_nonzero((sy > 0) & (sy < ny * dy) & (sx > 0) & (sx < nx * dx)))
    if pick.size < max(MIN_ARC_SECTORS, 2 * in_view / 3):
        return None
    py, px = y[pick], x[pick]
    cy, cx, r, rms = fit_circle(py, px)
    r_out = r
    for _ in range(3):
        res = np.abs(np.hypot(py - cy, px - cx) - r)
        keep = res < max(2.0 * max(dy, dx), 3.0 * 1.4826 * float(np.median(res)))
        if keep.sum() < 30:
            break
        cy, cx, r, rms = fit_circle(py[keep], px[keep])
        r_out = r
    pix = 0.5 * (dy + dx)
    on_circle = np.abs(np.hypot(py - cy, px - cx) - r) < 2.0 * pix
    if rms > 1.5 * pix or on_circle.mean() < 0.7 or r < 0.25 * min(ny * dy, nx * dx):
        return None
    # Inner radius: where the radial profile of the unsmoothed fraction (median
    # over 36 sectors, so that rods against the wall do not count) crosses half
    # way from the packing's level to the wall's, going outwards.
    yy = (np.arange(ny) + 0.5)[:, None] * dy - cy
    xx = (np.arange(nx) + 0.5)[None, :] * dx - cx
    rr = np.hypot(yy, xx)
    sec = ((np.arctan2(yy, xx) + np.pi) / (2 * np.pi) * 36).astype(int) % 36
    step = 0.5 * pix
    sel = (rr > 0.5 * r) & (rr < r)
    rb = ((rr[sel] - 0.5 * r) / step).astype(int)
    nb = int(rb.max()) + 1
    sums = np.zeros((nb, 36))
    cnts = np.zeros((nb, 36))
    np.add.at(sums, (rb, sec[sel]), raw[sel])
    np.add.at(cnts, (rb, sec[sel]), 1)
    with np.errstate(invalid="ignore"):
        prof = np.nanmedian(np.where(cnts > 0, sums / np.maximum(cnts, 1), np.nan), axis=1)
    centres = 0.5 * r + (np.arange(nb) + 0.5) * step
    ok = np.isfinite(prof)
    prof, centres = prof[ok], centres[ok]
    top = float(np.max(prof)) if prof.size else 0.0
    k_top = int(np.argmax(prof)) if prof.size else 0
    inner = float(np.median(prof[: max(k_top // 2, 1)])) if prof.size else 0.0
    if top - inner < 0.3 and k_top > 0:
        # a dense packing in a small container (rods against the wall fill
        # most columns): the level of the dip the rods leave against the
        # wall's inner face, within DIP_REACH pixels of the plateau
        inner = float(np.min(prof[max(k_top - round(DIP_REACH * pix / step), 0):k_top]))
    if top - inner < 0.3:
        return None
    level = 0.5 * (inner + top)
    # last crossing below the wall's plateau
    below = np.flatnonzero(prof[:k_top + 1] <= level)
    if below.size == 0:
        return None
    k = int(below[-1]) + 1
    f0, f1 = prof[k - 1], prof[k]
    r_in = float(centres[k - 1] + (level - f0) / (f1 - f0) * step) if f1 != f0 else float(centres[k])
    # A slab in the floor is foreground everywhere inside; a packing is not,
    # even of vertical rods that fill a pixel through the whole slab: its
    # foreground share is the packing fraction, < 0.75 (a dense packing's
    # pixels are foreground in most of a thin slab's slices).
    inside = rr < 0.85 * r_in
    if not inside.any() or raw[inside].mean() > 0.8:
        return None
    # Outside a wall lies air (or the edge of the view), not a brighter
    # phase: a matrix round dark rods (the other phase) rings them too.
    outside = rr > r_out + 2.0 * pix
    if outside.any() and ring[outside].mean() > 0.5:
        return None
    return cy, cx, r_in, rms, r_out + 0.5 * pix


def _wall_band(data):
    """Grey range ``(lo, hi]`` of the middle of three classes (air, a darker wall, rods): multi-Otsu."""
    from skimage.filters import threshold_multiotsu

    from .binarise import sample_voxels

    values = sample_voxels(data)
    try:
        lo, hi = threshold_multiotsu(values, classes=3)
    except ValueError:  # fewer than three grey values
        return math.inf, math.inf
    return float(lo), float(hi)


def _slab_sums(data, bounds, threshold, band) -> list:
    """Per slab of slices ``bounds[i]:bounds[i+1]``: ``(k0, k1, foreground count, grey sum, middle-class count)``.

    The middle class (a darker wall) is counted on every third slice,
    smoothed over 3 x 3 pixels (a dark wall's contrast to air is small).
    """
    ny, nx = data.shape[1:]
    out = []
    for k0, k1 in zip(bounds[:-1], bounds[1:]):
        # kept for every slab until the rings are fitted: counts and float32 sums
        frac, bfrac = np.zeros((ny, nx), np.int32), np.zeros((ny, nx), np.int32)
        gsum = np.zeros((ny, nx), np.float32)
        for k in range(k0, k1):
            sl = np.asarray(data[k])
            frac += sl > threshold
            gsum += sl.astype(np.float32)
            if (k - k0) % 3 == 0:
                g = ndimage.uniform_filter(sl.astype(np.float32), 3)
                bfrac += (g > band[0]) & (g <= band[1])
        out.append((int(k0), int(k1), frac, gsum, bfrac))
    return out


def _merge_pairs(slabs: list) -> list:
    """The slabs of :func:`_slab_sums` joined two by two (an odd last one kept)."""
    out = []
    for i in range(0, len(slabs), 2):
        pair = slabs[i:i + 2]
        out.append((pair[0][0], pair[-1][1]) + tuple(sum(p[j] for p in pair) for j in (2, 3, 4)))
    return out


def _slab_rings(slabs: list, spacing_yx, dz: float, threshold: float) -> tuple[list, list]:
    """Ring fits ``(z, cy, cx, r_in, rms, r_out)`` of each slab: of the bright wall, and of the middle class where none."""
    fits, band_fits = [], []
    for k0, k1, count, gsum, bcount in slabs:
        n = max(k1 - k0, 1)
        f = _ring_fit(count / n, spacing_yx, thin=gsum / n > threshold)
        if f is not None:
            fits.append(((k0 + k1) / 2 * dz,) + f)
            continue
        # the middle class in every slab: one bright ring (a layer of rods
        # against the wall) must not hide a darker wall in the others;
        # scaled to the wall's plateau (noise keeps it below 1)
        top = float(np.percentile(bcount, 99.5))
        f = _ring_fit(np.minimum(bcount / top, 1.0), spacing_yx) if top > 0 else None
        if f is not None:
            band_fits.append(((k0 + k1) / 2 * dz,) + f)
    return fits, band_fits


def find_container(data: ArrayLike, spacing: Sequence[float], threshold: float, *, radius: float | None = None,
                   center: Sequence[float] | None = None, n_slabs: int = 8) -> Container:
    """Find (or take) the container axis, inner radius and floor.

    Parameters
    ----------
    data : (nz, ny, nx) array_like
        Grey values (or a paged view of them).
    spacing : (dz, dy, dx) sequence of float
        Voxel size, mm.
    threshold : float
        Grey value separating material from air.
    radius : float, optional
        Inner radius (mm), wins over the scan.
    center : (cy, cx), optional
        Axis position (mm from the volume corner, image order), wins over the scan.
    n_slabs : int
        Slabs of slices whose wall rings are fitted (at most ``nz // 8``, at least 1); joined
        two by two while fewer than half of them show a ring.

    Returns
    -------
    Container
        With ``radius`` NaN when neither given nor seen (the caller estimates it).

    Raises
    ------
    InputError
        When `center` is not two finite numbers or `radius` not a positive number.
    """
    nz, ny, nx = data.shape
    dz, dy, dx = spacing
    n_slabs = max(1, min(n_slabs, nz // 8))
    band = _wall_band(data)
    slabs = _slab_sums(data, np.linspace(0, nz, n_slabs + 1).astype(int), threshold, band)
    while True:
        fits, band_fits = _slab_rings(slabs, (dy, dx), dz, threshold)
        # Slabs inside the floor are foreground everywhere: no ring there.
        wall = len(fits) >= max(1, len(slabs) // 2)
        # A wall darker than the rods (between air and rod grey) is a ring of the
        # middle class instead.
        dark = not wall and len(band_fits) >= max(1, len(slabs) // 2)
        if wall or dark or len(slabs) == 1:
            break
        # Rods as wide as a slab is thick fill their pixels in most of its
        # slices and hide the ring (spheres in a small container): thicker slabs.
        slabs = _merge_pairs(slabs)
    if dark:
        fits, wall = band_fits, True
    source = {}
    c = Container(center=(ny * dy / 2, nx * dx / 2), radius=float("nan"), floor=0.0)
    if wall:
        f = np.array(fits)
        c.wall_found, c.slabs = True, f
        c.center = (float(np.median(f[:, 1])), float(np.median(f[:, 2])))
        c.radius = float(np.median(f[:, 3]))
        c.residual = float(np.sqrt(np.mean(f[:, 4] ** 2)))
        if len(f) >= 2 and np.ptp(f[:, 0]) > 0:
            sy = np.polyfit(f[:, 0], f[:, 1], 1)[0]
            sx = np.polyfit(f[:, 0], f[:, 2], 1)[0]
            c.tilt = float(np.degrees(np.arctan(np.hypot(sy, sx))))
        source.update(center="wall", radius="wall")
        if dark:
            source.update(center="wall (darker than the rods)", radius="wall (darker than the rods)")
    else:
        source.update(center="volume centre", radius="none")
    if center is not None:
        cen = np.asarray(center, dtype=np.float64).reshape(-1)
        if cen.size != 2 or not np.all(np.isfinite(cen)):
            raise InputError(f"container_center: expected two finite numbers (y, x), got {center!r}")
        c.center = (float(cen[0]), float(cen[1]))
        source["center"] = "option"
    if radius is not None:
        if not (math.isfinite(radius) and radius > 0):
            raise InputError(f"container_radius: must be a positive number, got {radius!r}")
        c.radius = float(radius)
        source["radius"] = "option"
    floor = _rough_floor(data, spacing, c, threshold, band if dark else None)
    if floor is not None:
        c.floor, c.floor_found = floor[0], True
        c.fits["floor_bottom"] = floor[1]
        source["floor"] = "floor"
    source.setdefault("floor", "volume bottom")
    c.source = source
    return c


def _rough_floor(data, spacing, c: Container, threshold, band):
    """``(z of the inner floor, z of the floor's bottom face)`` to a voxel or so, or None.

    A run of solid slices near the bottom inside the wall (or, without a
    wall, inside the field of view) with the packing above it. Without a wall
    the run must start at the bottom of the volume or have only air below it:
    a layer of rods in contact is solid at its mid-height too, but rods lie
    below it.
    """
    nz, ny, nx = data.shape
    dz, dy, dx = spacing
    r_in = c.radius if math.isfinite(c.radius) else 0.5 * min(ny * dy, nx * dx)
    disk = Container(center=c.center, radius=0.8 * r_in, floor=0.0).disk(data.shape, spacing)
    if not disk.any():
        return None
    step = max(1, nz // 400)
    ks = np.arange(0, nz, step)
    prof = np.empty(ks.size)
    low = np.empty(ks.size)
    for i, k in enumerate(ks):
        v = np.asarray(data[k])[disk]
        if band is not None:
            # the floor is as dark as the wall: the middle class, where a
            # light smoothing has taken the noise out of it
            g = ndimage.gaussian_filter(np.asarray(data[k], dtype=np.float32), 1.0)[disk]
            prof[i] = ((g > band[0]) & (g <= band[1])).mean()
            # its small contrast to air drowns the 10th percentile in
            # noise: the floor surface is where this fraction falls half way
            low[i] = prof[i]
        else:
            # smoothed over a pixel, so that noise flips no voxel of a solid slice at a low CNR
            prof[i] = (ndimage.gaussian_filter(np.asarray(data[k], dtype=np.float32), 1.0)[disk] > threshold).mean()
            low[i] = np.percentile(v, 10)
    solid = prof >= 0.85
    first = int(np.argmax(solid)) if solid.any() else -1
    if first > 0 and not c.wall_found:
        n_run = int(np.argmax(prof[first:] < 0.85)) if (prof[first:] < 0.85).any() else 0
        if n_run < 2 or (prof[:first] > 0.15).any():
            first = -1
    if not (0 <= first < max(1, ks.size // 3) and (prof[first:] < 0.8).any()):
        return None
    # Sub-voxel: the 10th percentile of each slice is material on the floor
    # and air anywhere in the packing (rods lying on the floor leave gaps): it
    # crosses half way between the two levels where the blurred floor surface is.
    n_floor = int(np.argmax(prof[first:] < 0.85))  # solid slices of the floor
    g_floor = np.median(low[first + n_floor // 4:first + max(1, 3 * n_floor // 4)])  # deep in it
    above = np.flatnonzero(prof[first:] < 0.8) + first
    g_pack = np.median(low[above])
    level = 0.5 * (g_floor + g_pack)
    # going up from the middle of the floor (its blurred bottom face, on air, crosses the level too)
    mid = first + n_floor // 2
    j = mid + int(np.argmax(low[mid:] < level))
    if j <= mid:
        return None
    g0, g1 = low[j - 1], low[j]
    t = (g0 - level) / (g0 - g1) if g0 != g1 else 0.5
    bottom = float(ks[first] * dz) if first > 0 else 0.0
    return float((ks[j - 1] + 0.5 + t * (ks[j] - ks[j - 1])) * dz), bottom
