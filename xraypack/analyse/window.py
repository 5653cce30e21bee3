"""The part of the container that phi refers to: the scanned volume and a region of interest.

A scan whose field of view does not hold the whole packing sees only part
of the container, and a user may ask for phi of a region of it. The
**window** of a rod table is the intersection of

- its **region of interest** (metadata ``roi``, set by ``xraypack segment
  --roi``): ``box:X0,X1,Y0,Y1,Z0,Z1`` or ``cylinder:CX,CY,R,Z0,Z1``, mm in
  the table's frame (an upright cylinder about ``(CX, CY)``);
- the **scanned volume** (metadata ``volume_shape``, ``volume_origin``,
  ``voxel_size``): the box of the voxels, for a frame upright in the scanner
  (a tilted container's turned box is not clipped to).

The analyser works on the window only when it cuts the container's region
``{r < R, 0 < z < H}`` (:func:`table_window`); then every region of phi is
intersected with it: each rod counts only its part inside the window (rods
cut by the window's faces are integrated on points spread evenly through
their body, :class:`WindowSlicer`), and each region's volume is the volume
of its part inside the window (:meth:`Window.volume`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse

from ..errors import InputError
from ..rodtable import RodTable
from .geometry import RodSlicer

__all__ = ["Region", "Window", "WindowSlicer", "parse_roi", "scanned_box", "table_window", "rod_points", "ROI_SYNTAX"]

#: How a region of interest is written (``--roi``, metadata ``roi``).
ROI_SYNTAX = "box:X0,X1,Y0,Y1,Z0,Z1 or cylinder:CX,CY,R,Z0,Z1 (mm)"
#: Nodes of the area integral across the window (midpoint rule).
AREA_NODES = 8192
#: Points in the body of a rod cut by the window (each cap of a spherocylinder gets 256 more).
POINTS_BODY = 2048
#: The step of the R3 sequence: powers of 1 / g, g = 1.22074408460... the real root of g^4 = g + 1.
_G3 = 1.2207440846057596
R3_STEP = np.array([1 / _G3, 1 / _G3 ** 2, 1 / _G3 ** 3])
#: Rods whose points are made at once.
POINT_BATCH = 256
#: Relative tolerance of "the window holds the container".
TOL = 1e-9


@dataclass(frozen=True)
class Region:
    """A box ``x0 < x < x1, y0 < y < y1, z0 < z < z1`` or an upright cylinder, mm in the table's frame.

    Attributes
    ----------
    kind : {'box', 'cylinder'}
    values : tuple of float
        ``(x0, x1, y0, y1, z0, z1)`` for a box, ``(cx, cy, r, z0, z1)`` for a cylinder.
    """

    kind: str
    values: tuple

    @property
    def z_range(self) -> tuple[float, float]:
        return float(self.values[-2]), float(self.values[-1])

    @property
    def x_range(self) -> tuple[float, float]:
        v = self.values
        return (v[0], v[1]) if self.kind == "box" else (v[0] - v[2], v[0] + v[2])

    def text(self) -> str:
        """The metadata form, ``box:...`` or ``cylinder:...`` (exact floats)."""
        return f"{self.kind}:" + ",".join(repr(float(v)) for v in self.values)

    def y_interval(self, x) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)``: the region's y at each `x` (``lo >= hi`` outside it)."""
        x = np.asarray(x, dtype=np.float64)
        v = self.values
        if self.kind == "box":
            inside = (x > v[0]) & (x < v[1])
            return np.where(inside, v[2], np.inf), np.where(inside, v[3], -np.inf)
        half = np.sqrt(np.maximum(v[2] ** 2 - (x - v[0]) ** 2, 0.0))
        half = np.where(np.abs(x - v[0]) < v[2], half, -np.inf)
        return v[1] - half, v[1] + half

    def contains(self, x, y, z) -> np.ndarray:
        """Whether points are inside (open region)."""
        v = self.values
        if self.kind == "box":
            return (x > v[0]) & (x < v[1]) & (y > v[2]) & (y < v[3]) & (z > v[4]) & (z < v[5])
        return ((x - v[0]) ** 2 + (y - v[1]) ** 2 < v[2] ** 2) & (z > v[3]) & (z < v[4])

    def corners(self) -> np.ndarray:
        """(M, 3) points of its boundary (x, y, z) that hold it in any convex set holding them."""
        v = self.values
        if self.kind == "box":
            return np.array([(x, y, z) for x in v[0:2] for y in v[2:4] for z in v[4:6]], dtype=np.float64)
        # a polygon about the circle (its vertices outside it), at both ends
        n = 64
        t = 2 * np.pi * np.arange(n) / n
        rr = v[2] / math.cos(math.pi / n)
        ring = np.column_stack([v[0] + rr * np.cos(t), v[1] + rr * np.sin(t)])
        return np.vstack([np.column_stack([ring, np.full(n, z)]) for z in v[3:5]])

    def classify(self, lo, hi, p0, p1, a):
        """``(inside, outside)`` of rods: their bounding boxes `lo`, `hi` (N, 3), axis ends `p0`, `p1`, radii `a`.

        Conservative: a rod called inside is wholly inside, one called outside
        wholly outside; the others are cut (or not known not to be).
        """
        v = self.values
        if self.kind == "box":
            b0, b1 = np.array(v[0::2]), np.array(v[1::2])
            return (lo >= b0).all(axis=1) & (hi <= b1).all(axis=1), ((hi <= b0) | (lo >= b1)).any(axis=1)
        c = np.array(v[:2])
        z0, z1 = v[3], v[4]
        far = np.maximum(np.hypot(*(p0[:, :2] - c).T), np.hypot(*(p1[:, :2] - c).T)) + a
        near = _segment_distance(c, p0[:, :2], p1[:, :2]) - a
        inside = (far <= v[2]) & (lo[:, 2] >= z0) & (hi[:, 2] <= z1)
        outside = (near >= v[2]) | (hi[:, 2] <= z0) | (lo[:, 2] >= z1)
        return inside, outside


def _segment_distance(c, p0, p1) -> np.ndarray:
    """Distance of the point `c` (2,) from each segment ``p0 p1`` (N, 2)."""
    d = p1 - p0
    dd = np.einsum("ij,ij->i", d, d)
    t = np.clip(np.einsum("ij,ij->i", c - p0, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    q = p0 + t[:, None] * d
    return np.hypot(*(q - c).T)


def parse_roi(text: str, *, what: str = "--roi") -> Region:
    """A region of interest from its text (:data:`ROI_SYNTAX`).

    Parameters
    ----------
    text : str
        ``box:X0,X1,Y0,Y1,Z0,Z1`` or ``cylinder:CX,CY,R,Z0,Z1`` (mm).
    what : str, optional
        The name errors give the input (``--roi``, a metadata key).

    Returns
    -------
    Region

    Raises
    ------
    InputError
        One line naming `what`: an unknown kind, the wrong count of numbers,
        a number that is not finite, an empty region (``x0 >= x1``, ``r <= 0``, ...).
    """
    kind, sep, rest = str(text).strip().partition(":")
    kind = kind.strip().lower()
    if not sep or kind not in ("box", "cylinder"):
        raise InputError(f"{what}: {text!r} is not {ROI_SYNTAX}")
    try:
        vals = tuple(float(v) for v in rest.split(","))
    except ValueError:
        raise InputError(f"{what}: {text!r} is not {ROI_SYNTAX}") from None
    need = 6 if kind == "box" else 5
    if len(vals) != need:
        raise InputError(f"{what}: a {kind} has {need} numbers ({ROI_SYNTAX}), got {len(vals)} in {text!r}")
    if not all(math.isfinite(v) for v in vals):
        raise InputError(f"{what}: {text!r} has a number that is not finite")
    if kind == "box":
        for name, lo, hi in zip("xyz", vals[0::2], vals[1::2]):
            if not lo < hi:
                raise InputError(f"{what}: the box is empty ({name}0 = {lo:g} is not below {name}1 = {hi:g})")
    else:
        if not vals[2] > 0:
            raise InputError(f"{what}: the cylinder is empty (radius {vals[2]:g} mm)")
        if not vals[3] < vals[4]:
            raise InputError(f"{what}: the cylinder is empty (z0 = {vals[3]:g} is not below z1 = {vals[4]:g})")
    return Region(kind, vals)


@dataclass(frozen=True)
class Window:
    """The intersection of regions (:class:`Region`): a prism along z whose section is convex."""

    parts: tuple

    @property
    def z_range(self) -> tuple[float, float]:
        lo = max(p.z_range[0] for p in self.parts)
        hi = min(p.z_range[1] for p in self.parts)
        return lo, hi

    @property
    def x_range(self) -> tuple[float, float]:
        return max(p.x_range[0] for p in self.parts), min(p.x_range[1] for p in self.parts)

    def _nodes(self):
        x0, x1 = self.x_range
        if not x1 > x0:
            return np.zeros(0), 0.0
        dx = (x1 - x0) / AREA_NODES
        return x0 + (np.arange(AREA_NODES) + 0.5) * dx, dx

    def _y(self, x):
        lo, hi = np.full(x.shape, -np.inf), np.full(x.shape, np.inf)
        for p in self.parts:
            a, b = p.y_interval(x)
            lo, hi = np.maximum(lo, a), np.minimum(hi, b)
        return lo, hi

    def contains(self, x, y, z) -> np.ndarray:
        """Whether points (x, y, z arrays of one shape) are inside every part."""
        out = np.ones(np.shape(x), dtype=bool)
        for p in self.parts:
            out &= p.contains(x, y, z)
        return out

    def volume(self, rho, z0, z1) -> np.ndarray:
        """Volume of each ``{r < rho[k], z0[k] < z < z1[k]} ∩ window`` (r from the table's axis)."""
        rho, z0, z1 = (np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (rho, z0, z1))
        wz0, wz1 = self.z_range
        dz = np.clip(np.minimum(z1, wz1) - np.maximum(z0, wz0), 0.0, None)
        x, dx = self._nodes()
        if not x.size:
            return np.zeros(rho.shape)
        lo, hi = self._y(x)
        area = np.empty(rho.shape)
        for k, r in enumerate(rho):
            if not r > 0:
                area[k] = 0.0
                continue
            half = np.sqrt(np.maximum(r * r - x * x, 0.0)) if math.isfinite(r) else np.full(x.shape, np.inf)
            half = np.where(np.abs(x) < r, half, -np.inf)
            area[k] = float(np.clip(np.minimum(hi, half) - np.maximum(lo, -half), 0.0, None).sum() * dx)
        return area * dz

    def farthest(self) -> float:
        """The largest distance from the table's axis of a point of the window's section."""
        x0, x1 = self.x_range
        if not x1 > x0:
            return 0.0
        eps = 1e-12 * (x1 - x0)
        x = np.linspace(x0 + eps, x1 - eps, AREA_NODES + 1)
        lo, hi = self._y(x)
        ok = hi > lo
        if not ok.any():
            return 0.0
        return float(np.hypot(x[ok], np.maximum(np.abs(lo[ok]), np.abs(hi[ok]))).max())

    def holds(self, R: float, H: float) -> bool:
        """Whether the container's region ``{r < R, 0 < z < H}`` lies inside the window."""
        tol = TOL * max(R, H, 1.0)
        wz0, wz1 = self.z_range
        if wz0 > tol or wz1 < H - tol:
            return False
        for p in self.parts:
            v = p.values
            if p.kind == "box":
                if v[0] > -R + tol or v[1] < R - tol or v[2] > -R + tol or v[3] < R - tol:
                    return False
            elif math.hypot(v[0], v[1]) + R > v[2] + tol:
                return False
        return True

    def text(self) -> str:
        return " and ".join(p.text() for p in self.parts)


def scanned_box(table: RodTable) -> Region | None:
    """The scanned volume as a box in the table's frame.

    Parameters
    ----------
    table : RodTable
        With ``volume_shape``, ``volume_origin`` and ``voxel_size``.

    Returns
    -------
    Region or None
        None without that metadata, or for a grid turned against the frame
        (``volume_rotation``).
    """
    if not all(k in table.meta for k in ("volume_shape", "volume_origin", "voxel_size")):
        return None
    from ..frame import voxel_grid

    grid = voxel_grid(table)
    if grid.rotated:
        return None
    (z0, y0, x0), (nz, ny, nx), (dz, dy, dx) = grid.origin, grid.shape, grid.voxel_size
    return Region("box", (x0, x0 + nx * dx, y0, y0 + ny * dy, z0, z0 + nz * dz))


def table_window(table: RodTable, *, where: str = "rod table") -> Window | None:
    """The window of a rod table (module notes).

    Parameters
    ----------
    table : RodTable
    where : str, optional
        What the table is, for the messages.

    Returns
    -------
    Window or None
        None when the table has no region of interest and no scanned volume,
        or when the window holds the container's region ``{r < R, 0 < z < H}``
        (a periodic box: always).

    Raises
    ------
    InputError
        A ``roi`` key that :func:`parse_roi` refuses, or a window that misses the container.
    """
    if table.is_periodic:
        return None
    parts = []
    if table.meta.get("roi") not in (None, "", "none"):
        parts.append(parse_roi(table.meta["roi"], what=f"{where}: metadata roi"))
    box = scanned_box(table)
    if box is not None:
        parts.append(box)
    if not parts:
        return None
    w = Window(tuple(parts))
    R, H = table.container_radius, table.container_height
    if w.holds(R, H):
        return None
    if not float(w.volume([R], [0.0], [H])[0]) > 0:
        raise InputError(f"{where}: the region {w.text()} holds no part of the container "
                         f"(r < {R:g}, 0 < z < {H:g})")
    return w


def rod_points(table: RodTable, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points spread evenly through the bodies of some rods.

    Each point stands for an equal share of its rod's volume: a
    low-discrepancy sequence through the body (cylinders, and the body of a
    spherocylinder) and equal-volume shells of each cap.

    Parameters
    ----------
    table : RodTable
        The rods.
    idx : (M,) int array_like
        Rows of `table` to spread points through.

    Returns
    -------
    xyz : (P, 3) float64 ndarray
        The points, in the table's frame and units.
    weight : (P,) float64 ndarray
        The volume each stands for, table units cubed.
    rod : (P,) int ndarray
        The rod (of `idx`) each belongs to.
    """
    idx = np.asarray(idx, dtype=np.int64)
    if not idx.size:
        return np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int64)
    a = 0.5 * table.diameters[idx]
    h = table.segment_half_lengths()[idx]
    u = table.axes[idx]
    c = table.centers[idx]
    ref = np.where(np.abs(u[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    e1 = np.cross(u, ref)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(u, e1)
    # A low-discrepancy (R3, generalised golden ratio) sequence in (s, rho^2, theta): equal shares
    # of the body, spread so that a plane through the rod at any angle cuts off the right share.
    q = (np.arange(POINTS_BODY)[:, None] * R3_STEP + 0.5) % 1.0
    S = (2 * q[None, :, 0] - 1) * h[:, None]
    rho = np.sqrt(q[:, 1])[None] * a[:, None]
    th = 2 * np.pi * q[:, 2]
    X, Y = rho * np.cos(th)[None], rho * np.sin(th)[None]
    body = (c[:, None, :] + S[..., None] * u[:, None, :] + X[..., None] * e1[:, None, :]
            + Y[..., None] * e2[:, None, :])
    vol_body = np.pi * a ** 2 * 2 * h
    pts = [body.reshape(len(idx), -1, 3)]
    wts = [np.repeat((vol_body / POINTS_BODY)[:, None], POINTS_BODY, axis=1)]
    if table.shape == "spherocylinder":
        nc, nt = 4, 16
        rs = ((np.arange(nc) + 0.5) / nc) ** (1 / 3)              # equal-volume shells, times a
        cz = (np.arange(nc) + 0.5) / nc                           # equal-area polar bands (cos)
        sz = np.sqrt(1 - cz ** 2)
        ph = 2 * np.pi * (np.arange(nt) + 0.5) / nt
        lx = (rs[:, None, None] * sz[None, :, None] * np.cos(ph)[None, None, :]).reshape(-1)
        ly = (rs[:, None, None] * sz[None, :, None] * np.sin(ph)[None, None, :]).reshape(-1)
        lz = np.broadcast_to(rs[:, None, None] * cz[None, :, None], (nc, nc, nt)).reshape(-1)
        m = lx.size
        for sign in (-1.0, 1.0):
            cap = (c[:, None, :] + (sign * h)[:, None, None] * u[:, None, :]
                   + (sign * lz[None, :, None] * a[:, None, None]) * u[:, None, :]
                   + (lx[None, :, None] * a[:, None, None]) * e1[:, None, :]
                   + (ly[None, :, None] * a[:, None, None]) * e2[:, None, :])
            pts.append(cap)
            wts.append(np.repeat((2.0 / 3.0 * np.pi * a ** 3 / m)[:, None], m, axis=1))
    xyz = np.concatenate(pts, axis=1)
    w = np.concatenate(wts, axis=1)
    rod = np.repeat(np.arange(len(idx))[:, None], xyz.shape[1], axis=1)
    return xyz.reshape(-1, 3), w.reshape(-1), idx[rod.reshape(-1)]


def _bounds(table: RodTable) -> tuple[np.ndarray, np.ndarray]:
    """Each rod's axis-aligned bounding box ``(lo, hi)``, (N, 3) each (exact for both shapes)."""
    u, a, h = table.axes, 0.5 * table.diameters, table.segment_half_lengths()
    if table.shape == "cylinder":
        half = h[:, None] * np.abs(u) + a[:, None] * np.sqrt(np.clip(1 - u ** 2, 0.0, 1.0))
    else:
        half = h[:, None] * np.abs(u) + a[:, None]
    return table.centers - half, table.centers + half


@numba.njit(cache=True)
def _point_sums(r, z, w, col, rho, z0, z1, n_col):  # pragma: no cover - compiled
    """``out[k, col[p]]``: the weights of the points inside ``{r < rho[k], z0[k] < z < z1[k]}``."""
    out = np.zeros((rho.size, n_col))
    for k in range(rho.size):
        for p in range(r.size):
            if r[p] < rho[k] and z[p] > z0[k] and z[p] < z1[k]:
                out[k, col[p]] += w[p]
    return out


class WindowSlicer:
    """Rod volume inside co-axial regions intersected with a :class:`Window`.

    It answers like :class:`~xraypack.analyse.geometry.RodSlicer` (``total``,
    ``matrix``, ``n``, ``volumes``) and adds :meth:`region_volume`. Rods
    wholly inside the window are integrated exactly by a ``RodSlicer``; rods
    cut by it by their points inside it (:func:`rod_points`); rods outside
    count nothing.

    Attributes
    ----------
    volumes : (n,) ndarray
        Each rod's volume inside the window.
    cut : (n,) bool ndarray
        The rods cut by the window's faces.
    """

    def __init__(self, table: RodTable, window: Window, *, n_eta: int | None = None, n_xi: int | None = None):
        from .geometry import DEFAULT_N_ETA

        self.window = window
        n = table.n
        lo, hi = _bounds(table)
        p0, p1 = table.endpoints()
        a = 0.5 * table.diameters
        inside, outside = np.ones(n, bool), np.zeros(n, bool)
        for part in window.parts:
            i, o = part.classify(lo, hi, p0, p1, a)
            inside &= i
            outside |= o
        inside &= ~outside
        self.cut = ~inside & ~outside
        self._inside = np.flatnonzero(inside)
        self.inner = RodSlicer(table.subset(self._inside), n_eta=DEFAULT_N_ETA if n_eta is None else n_eta,
                               n_xi=n_xi) if self._inside.size else None
        self.n_eta = self.inner.n_eta if self.inner is not None else (DEFAULT_N_ETA if n_eta is None else n_eta)
        self.n_xi = self.inner.n_xi if self.inner is not None else n_xi
        self._cut = np.flatnonzero(self.cut)
        r, z, wt, col = [np.zeros(0)], [np.zeros(0)], [np.zeros(0)], [np.zeros(0, dtype=np.int64)]
        for start in range(0, self._cut.size, POINT_BATCH):   # bounded memory: the points inside are kept
            xyz, w, rod = rod_points(table, self._cut[start:start + POINT_BATCH])
            keep = window.contains(xyz[:, 0], xyz[:, 1], xyz[:, 2])
            r.append(np.hypot(xyz[keep, 0], xyz[keep, 1]))
            z.append(xyz[keep, 2])
            wt.append(w[keep])
            col.append(np.searchsorted(self._cut, rod[keep]).astype(np.int64))
        self._r, self._z, self._w = (np.ascontiguousarray(np.concatenate(v)) for v in (r, z, wt))
        self._col = np.concatenate(col)
        self._n = n
        self.volumes = np.zeros(n)
        if self.inner is not None:
            self.volumes[self._inside] = self.inner.volumes
        self.volumes[self._cut] = np.bincount(self._col, weights=self._w, minlength=self._cut.size)

    @property
    def n(self) -> int:
        """Number of rods."""
        return self._n

    def _points(self, rho, z0, z1) -> np.ndarray:
        return _point_sums(self._r, self._z, self._w, self._col, rho, z0, z1, max(self._cut.size, 1))

    @staticmethod
    def _args(rho, z0, z1):
        rho, z0, z1 = (np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (rho, z0, z1))
        if not (rho.shape == z0.shape == z1.shape) or rho.ndim != 1:
            raise InputError(f"rho, z0, z1 must be 1-D of one length, got {rho.shape}, {z0.shape}, {z1.shape}")
        return rho, z0, z1

    def total(self, rho, z0, z1) -> np.ndarray:
        """Rod volume inside each ``{r < rho[k], z0[k] < z < z1[k]} ∩ window``."""
        rho, z0, z1 = self._args(rho, z0, z1)
        out = self.inner.total(rho, z0, z1) if self.inner is not None else np.zeros(rho.size)
        if self._cut.size:
            out = out + self._points(rho, z0, z1).sum(axis=1)
        return out

    def matrix(self, rho, z0, z1) -> scipy.sparse.csr_matrix:
        """Volume of each rod inside each region (``(K, n)``, sparse), as ``RodSlicer.matrix``."""
        rho, z0, z1 = self._args(rho, z0, z1)
        parts = []
        if self.inner is not None:
            m = self.inner.matrix(rho, z0, z1).tocoo()
            parts.append((m.data, m.row, self._inside[m.col]))
        if self._cut.size:
            dense = self._points(rho, z0, z1)
            r, c = np.nonzero(dense)
            parts.append((dense[r, c], r, self._cut[c]))
        if not parts:
            return scipy.sparse.csr_matrix((rho.size, self._n))
        data, rows, cols = (np.concatenate(v) for v in zip(*parts))
        return scipy.sparse.csr_matrix((data, (rows, cols)), shape=(rho.size, self._n))

    def region_volume(self, rho, z0, z1) -> np.ndarray:
        """Volume of each ``{r < rho[k], z0[k] < z < z1[k]} ∩ window``."""
        return self.window.volume(rho, z0, z1)
