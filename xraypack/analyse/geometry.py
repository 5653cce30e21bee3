"""Volume of each rod inside co-axial cylinders ``{r < rho, z0 < z < z1}``.

Every region the analyser needs is a finite cylinder co-axial with the
container, or a difference of two (slabs, annuli, shells at a given distance
from the walls). :class:`RodSlicer` computes the rod material inside such
regions from the exact shape of each rod (flat-ended cylinder, or
spherocylinder with its caps), not from its centre.

Method
------
Each rod is cut by vertical planes parallel to its axis, at offsets ``eta``
from the axis along the horizontal direction ``e2`` perpendicular to it. In the
plane at offset ``eta`` the rod's section is a rectangle (cylinder) or a
stadium (spherocylinder) of half-width ``w = sqrt(a**2 - eta**2)``, tilted like
the rod, and the region is an axis-aligned rectangle: ``z0 < z < z1`` and an
interval of the in-plane abscissa ``xi`` (the radial condition). The area of
their intersection is integrated over ``xi`` with vertical chords on panels
split at every corner of the section and every crossing of a chord end with
``z0`` or ``z1``, so that on each panel the integrand is smooth (linear for a
cylinder: its ``xi`` integral is then exact; for a spherocylinder the nodes
are mapped by ``sin(pi t / 2)`` to absorb the square-root ends of the arcs).
The ``eta`` integral uses Gauss-Chebyshev nodes of the second kind (exact for a
whole cylinder), or, where the integrand has a kink or a square-root point
inside the rod (the cylinder ``r = rho`` tangent to a plane; a limit ``z0`` or
``z1`` through a corner of the section or the top of a cap), sin-mapped
Gauss-Legendre nodes on the pieces between those points.

Accuracy knobs: ``n_eta`` (planes; ``ceil(n_eta/2)`` per piece when split)
and ``n_xi`` (Gauss-Legendre nodes per panel). The remaining error comes from
kinks not located exactly (the cylinder ``r = rho`` crossing the edge of a
section) and the caps' arcs; ``benchmarks/bench_analyse_accuracy.py``
measures it against independent references (``benchmarks/results/analyse.csv``, ``docs/performance.md``).
The integration over (rod, region) pairs runs in one Numba kernel; only pairs
where the region boundary cuts the rod are integrated, the others count as
whole or nothing.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numba
import numpy as np
import scipy.sparse

from ..errors import InputError
from ..rodtable import RodTable

__all__ = ["RodSlicer", "WeightedSlicer", "DEFAULT_N_ETA", "DEFAULT_N_XI", "check_accuracy", "accuracy_memory"]

#: Default accuracy knobs (see ``benchmarks/results/analyse.csv``, ``docs/performance.md``).
DEFAULT_N_ETA = 16
#: Gauss nodes per panel: one is exact for a cylinder's straight sections.
DEFAULT_N_XI = {"cylinder": 1, "spherocylinder": 6}
#: (rod, region) pairs per chunk, to bound the memory of the chord arrays.
_CHUNK = 1024
_TINY = 1e-300


#: Most eta pieces of one (rod, region) pair: ten break points.
_MAX_PIECES = 11


def _positive_int(name, v) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not float(v).is_integer() \
            or v < 1:
        raise InputError(f"{name} must be a whole number >= 1, got {v!r}")
    return int(v)


def accuracy_memory(n_eta: int, n_xi: int) -> int:
    """Bytes the quadrature of :class:`RodSlicer` allocates at most for these knobs.

    The Gauss-Legendre nodes of ``n`` points come from an ``n x n``
    eigenvalue problem (about three such float64 arrays), and each chunk of
    ``(rod, region)`` pairs holds its planes (four float64 arrays of
    ``_CHUNK x 11 x ceil(n_eta / 2)``, or ``_CHUNK x n_eta``).

    Parameters
    ----------
    n_eta : int
        Planes across each rod.
    n_xi : int
        Gauss nodes per panel of a section.

    Returns
    -------
    int
        Bytes.
    """
    split = max(3, -(-int(n_eta) // 2))
    nodes = 3 * 8 * max(split, int(n_xi)) ** 2
    planes = 4 * 8 * _CHUNK * max(_MAX_PIECES * split, int(n_eta))
    return nodes + planes


def check_accuracy(n_eta: int, n_xi: int | None = None) -> None:
    """Refuse accuracy knobs that are not whole numbers >= 1, or need more memory than is available.

    Parameters
    ----------
    n_eta : int
        Planes across each rod.
    n_xi : int, optional
        Gauss nodes per panel of a section (default: the larger of the shapes' defaults).

    Raises
    ------
    InputError
        When a knob is not a whole number >= 1, or :func:`accuracy_memory`
        exceeds the available memory.
    """
    from ..readers.common import available_memory, human_bytes

    n_eta = _positive_int("n_eta (--accuracy, planes across each rod)", n_eta)
    n_xi = max(DEFAULT_N_XI.values()) if n_xi is None else _positive_int("n_xi", n_xi)
    need, have = accuracy_memory(n_eta, n_xi), available_memory()
    if need > have:
        raise InputError(f"accuracy {n_eta} planes across each rod needs {human_bytes(need)} of memory, more "
                         f"than the {human_bytes(have)} available; the default {DEFAULT_N_ETA} keeps phi in a "
                         "bin within 1e-3")


class RodSlicer:
    """Rod material inside co-axial cylinders ``{r < rho, z0 < z < z1}``.

    Parameters
    ----------
    table : RodTable
        The rods; their shape (cylinder or spherocylinder) is used.
    n_eta, n_xi : int, optional
        Accuracy knobs: planes across each rod (default 16), and Gauss nodes
        per panel of a section (default 1 for cylinders, 6 for
        spherocylinders). The defaults keep phi in a bin of L/10 within 1e-3
        of the exact value (``benchmarks/results/analyse.csv``, ``docs/performance.md``).

    Examples
    --------
    >>> t = RodTable(centers=[[0, 0, 5.0]], axes=[[0, 0, 1.0]], lengths=[4.0],
    ...              diameters=[1.0], shape="cylinder", container_radius=3.0,
    ...              container_height=10.0, source="synthetic")
    >>> s = RodSlicer(t)
    >>> round(float(s.total([np.inf], [0.0], [5.0])[0] / np.pi), 12)
    0.5
    """

    def __init__(self, table: RodTable, *, n_eta: int = DEFAULT_N_ETA, n_xi: int | None = None):
        if n_xi is None:
            n_xi = DEFAULT_N_XI[table.shape]
        check_accuracy(n_eta, n_xi)
        self.n_eta, self.n_xi = int(n_eta), int(n_xi)
        self.n_eta_split = max(3, -(-self.n_eta // 2))  # nodes per piece where eta is split
        self.sphero = table.shape == "spherocylinder"
        u = table.axes
        self.a = 0.5 * table.diameters
        self.h = table.segment_half_lengths()
        self.s = np.hypot(u[:, 0], u[:, 1])  # sin(theta), theta from the vertical
        self.c = u[:, 2].copy()  # cos(theta) >= 0 (canonical axes)
        uh = np.zeros((len(u), 2))
        uh[:, 0] = 1.0
        tilted = self.s > 0
        uh[tilted] = u[tilted, :2] / self.s[tilted, None]
        e2 = np.column_stack([-uh[:, 1], uh[:, 0]])
        cxy = table.centers[:, :2]
        self.q = np.einsum("ij,ij->i", cxy, uh)  # centre along the horizontal axis direction
        self.p = np.einsum("ij,ij->i", cxy, e2)  # centre along e2
        self.zc = table.centers[:, 2].copy()
        self.rc = np.hypot(cxy[:, 0], cxy[:, 1])
        self.volumes = table.volumes()
        # Bounding extents of each rod: half height and horizontal half reach.
        cap = self.a if self.sphero else self.a * self.s
        self.zext = self.h * self.c + cap
        self.rext = self.h * self.s + self.a
        th = np.arange(1, self.n_eta + 1) * np.pi / (self.n_eta + 1)
        self._eta_x = np.cos(th)  # eta / a
        self._eta_sin = np.sin(th)  # w / a
        self._eta_w = np.pi / (self.n_eta + 1) * np.sin(th)  # weight of d(eta), over a
        t, wt = np.polynomial.legendre.leggauss(self.n_xi)
        if self.sphero:
            # xi = mid + half * sin(pi t / 2): removes the square-root ends of the
            # caps' arcs, so Gauss converges fast on every panel.
            t, wt = np.sin(0.5 * np.pi * t), wt * 0.5 * np.pi * np.cos(0.5 * np.pi * t)
        self._xi_t, self._xi_w = t, wt
        # Gauss-Legendre mapped by sin(pi t / 2), for pieces with square-root ends.
        t, wt = np.polynomial.legendre.leggauss(self.n_eta_split)
        self._sp_t, self._sp_w = np.sin(0.5 * np.pi * t), wt * 0.5 * np.pi * np.cos(0.5 * np.pi * t)

    @property
    def n(self) -> int:
        """Number of rods."""
        return len(self.a)

    # -------------------------------------------------------------- public
    def total(self, rho, z0, z1) -> np.ndarray:
        """Total rod volume in each region ``{r < rho[k], z0[k] < z < z1[k]}``.

        Parameters
        ----------
        rho, z0, z1 : (K,) array_like
            Radius, bottom and top of each region; ``inf`` means no limit.

        Returns
        -------
        (K,) ndarray
            Rod volume inside each region, in cubed units.
        """
        rho, z0, z1 = (np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (rho, z0, z1))
        if not (rho.shape == z0.shape == z1.shape) or rho.ndim != 1:
            raise InputError(f"rho, z0, z1 must be 1-D of one length, got {rho.shape}, {z0.shape}, {z1.shape}")
        inside, rods, regs = self._classify(rho, z0, z1)
        out = inside.astype(np.float64) @ self.volumes if self.n else np.zeros(len(rho))
        if len(rods):
            v = self.pair_volumes(rods, rho[regs], z0[regs], z1[regs])
            out += np.bincount(regs, weights=v, minlength=len(rho))
        return out

    @staticmethod
    def region_volume(rho, z0, z1) -> np.ndarray:
        """Volume of each region ``{r < rho[k], z0[k] < z < z1[k]}``: ``pi rho^2 (z1 - z0)``."""
        rho, z0, z1 = (np.asarray(v, dtype=np.float64) for v in (rho, z0, z1))
        return np.pi * rho**2 * (z1 - z0)

    def per_rod(self, rho: float, z0: float, z1: float) -> np.ndarray:
        """Volume of each rod inside one region ``{r < rho, z0 < z < z1}``."""
        rr, zz0, zz1 = (np.array([v], dtype=np.float64) for v in (rho, z0, z1))
        inside, rods, _ = self._classify(rr, zz0, zz1)
        out = np.where(inside[0], self.volumes, 0.0)
        if len(rods):
            out[rods] = self.pair_volumes(rods, rr[[0] * len(rods)], zz0[[0] * len(rods)], zz1[[0] * len(rods)])
        return out

    def matrix(self, rho, z0, z1) -> scipy.sparse.csr_matrix:
        """Volume of each rod inside each region, as a sparse ``(K, n)`` matrix.

        Row ``k`` holds the volume of every rod inside ``{r < rho[k],
        z0[k] < z < z1[k]}``, so ``matrix(...) @ w`` is the rod volume in each
        region with rod ``i`` counted ``w[i]`` times (``w = 1``: :meth:`total`,
        to rounding).
        """
        rho, z0, z1 = (np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (rho, z0, z1))
        if not (rho.shape == z0.shape == z1.shape) or rho.ndim != 1:
            raise InputError(f"rho, z0, z1 must be 1-D of one length, got {rho.shape}, {z0.shape}, {z1.shape}")
        inside, rods, regs = self._classify(rho, z0, z1)
        ir, irod = np.nonzero(inside)
        v = self.pair_volumes(rods, rho[regs], z0[regs], z1[regs]) if len(rods) else np.zeros(0)
        data = np.concatenate([self.volumes[irod], v])
        rows = np.concatenate([ir, regs])
        cols = np.concatenate([irod, rods])
        return scipy.sparse.csr_matrix((data, (rows, cols)), shape=(len(rho), self.n))

    def pair_volumes(self, rods, rho, z0, z1) -> np.ndarray:
        """Volume of rod ``rods[m]`` inside ``{r < rho[m], z0[m] < z < z1[m]}``."""
        rods = np.asarray(rods, dtype=np.int64)
        rho = np.asarray(rho, dtype=np.float64)
        out = np.empty(len(rods))
        # Where the integrand over eta has a kink or a square-root point inside
        # the rod, the planes are placed piecewise between those points.
        z0, z1 = np.asarray(z0, dtype=np.float64), np.asarray(z1, dtype=np.float64)
        breaks = np.sort(self._eta_breaks(rods, rho, z0, z1), axis=1)  # nan last
        count = np.sum(np.isfinite(breaks), axis=1)
        for k in np.unique(count):
            group = np.flatnonzero(count == k)
            for start in range(0, len(group), _CHUNK):
                g = group[start:start + _CHUNK]
                i = rods[g]
                if k:
                    eta, weta = self._eta_pieces(i, breaks[g, :k])
                else:
                    a = self.a[i][:, None]
                    eta, weta = a * self._eta_x, a * self._eta_w
                out[g] = self._pairs(i, rho[g], z0[g], z1[g], eta, weta)
        return out

    def _eta_breaks(self, i, rho, z0, z1):
        """Offsets eta inside the rod where the section's area changes abruptly (nan: none).

        The cylinder ``r = rho`` is tangent to the plane at ``eta = +-rho - p``;
        a limit ``z = z0`` passes through a corner of the section (cylinder) or
        the top of a cap (spherocylinder) where ``w(eta)`` takes the values below.
        """
        a, p, h, s, c, zc = (v[i] for v in (self.a, self.p, self.h, self.s, self.c, self.zc))
        cols = [-rho - p, rho - p]
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            for z in (z0, z1):
                for sign in (-1.0, 1.0):
                    d = np.abs(z - zc - sign * h * c)
                    wstar = d if self.sphero else d / s
                    e = np.sqrt(a * a - wstar * wstar)
                    cols += [e, -e]
            b = np.column_stack(cols)
        inside = np.abs(b) < a[:, None]
        return np.where(inside, b, np.nan)

    def _eta_pieces(self, i, breaks):
        """Planes on the pieces of ``[-a, a]`` between `breaks` (sin-mapped Gauss-Legendre)."""
        a = self.a[i][:, None]
        bp = np.concatenate([-a, breaks, a], axis=1)  # sorted breaks inside (-a, a)
        half = 0.5 * np.diff(bp, axis=1)
        mid = bp[:, :-1] + half
        eta = (mid[..., None] + half[..., None] * self._sp_t).reshape(len(i), -1)
        weta = (half[..., None] * self._sp_w).reshape(len(i), -1)
        return eta, weta

    # ------------------------------------------------------------ internals
    def _classify(self, rho, z0, z1):
        """Rods wholly inside each region, and the (rod, region) pairs to integrate."""
        zlo = (self.zc - self.zext)[None, :]
        zhi = (self.zc + self.zext)[None, :]
        rin = (self.rc + self.rext)[None, :]
        rout = (self.rc - self.rext)[None, :]
        R, Z0, Z1 = rho[:, None], z0[:, None], z1[:, None]
        inside = (rin <= R) & (zlo >= Z0) & (zhi <= Z1)
        outside = (rout >= R) | (zhi <= Z0) | (zlo >= Z1) | (R <= 0) | (Z1 <= Z0)
        regs, rods = np.nonzero(~inside & ~outside)
        return inside, rods, regs

    def _pairs(self, i, rho, z0, z1, eta, weta) -> np.ndarray:
        a, zc = self.a[i], self.zc[i]
        # Finite limits that do not cut the rod stand in for infinite ones.
        z0r = np.maximum(z0, -self.zext[i] - a + zc) - zc
        z1r = np.minimum(z1, self.zext[i] + a + zc) - zc
        rho = np.minimum(rho, self.rc[i] + self.rext[i] + a)
        return _pairs_kernel(a, self.h[i], self.s[i], self.c[i], self.p[i], self.q[i], z0r, z1r, rho,
                             np.ascontiguousarray(eta), np.ascontiguousarray(weta), self._xi_t, self._xi_w,
                             self.sphero)


class WeightedSlicer:
    """A :class:`RodSlicer` that counts rod ``i`` ``weights[i]`` times: one bootstrap resample.

    It answers :meth:`total` like the slicer it wraps, so every profile and
    layer function of the analyser runs on it unchanged. The per-rod volumes
    of each set of regions are computed once (:meth:`RodSlicer.matrix`) and
    kept for the most recent `cache` sets, so that a new resample of the same
    regions costs one sparse product.

    Parameters
    ----------
    slicer : RodSlicer
    weights : (n,) array_like, optional
        Times each rod is counted (default 1 each); set :attr:`weights` for
        the next resample.
    cache : int, optional
        Sets of regions kept (least recently used ones are dropped).
    """

    def __init__(self, slicer: RodSlicer, weights=None, *, cache: int = 64):
        self.slicer = slicer
        self.weights = np.ones(slicer.n) if weights is None else np.asarray(weights, dtype=np.float64)
        self._cache: OrderedDict = OrderedDict()
        self._size = int(cache)

    @property
    def n(self) -> int:
        """Number of rods of the table (not of the resample)."""
        return self.slicer.n

    @property
    def volumes(self) -> np.ndarray:
        """Volume of each rod times its weight."""
        return self.slicer.volumes * self.weights

    def region_volume(self, rho, z0, z1) -> np.ndarray:
        """The wrapped slicer's region volumes (its ``region_volume``)."""
        return self.slicer.region_volume(rho, z0, z1)

    def total(self, rho, z0, z1) -> np.ndarray:
        """Weighted rod volume in each region ``{r < rho[k], z0[k] < z < z1[k]}``."""
        rho, z0, z1 = (np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (rho, z0, z1))
        key = (rho.tobytes(), z0.tobytes(), z1.tobytes())
        m = self._cache.get(key)
        if m is None:
            m = self.slicer.matrix(rho, z0, z1)
            self._cache[key] = m
            while len(self._cache) > self._size:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(key)
        return m @ self.weights


@numba.njit(cache=True)
def _chord_overlap(xi, s, c, h, w, z0, z1, sphero):  # pragma: no cover - compiled
    """Length inside ``z0 < z < z1`` of the vertical chord at `xi` through one section.

    The section is centred at the origin of the (xi, z) plane with its axis
    along (s, c), half-length `h` and half-width `w` (a rectangle); a stadium
    (`sphero`) adds half-discs of radius `w` at both ends. `z0`, `z1` are
    relative to the centre.
    """
    cs = max(c, _TINY)
    ss = max(s, _TINY)
    lo = max((-h - xi * s) / cs, (xi * c - w) / ss)
    hi = min((h - xi * s) / cs, (xi * c + w) / ss)
    if sphero:
        for side in range(2):
            sign = 2.0 * side - 1.0
            d = xi - sign * h * s
            disc = w * w - d * d
            if disc > 0:
                r = math.sqrt(disc)
                zm = sign * h * c
                if hi <= lo:
                    lo, hi = zm - r, zm + r
                else:
                    lo, hi = min(lo, zm - r), max(hi, zm + r)
    return max(min(hi, z1) - max(lo, z0), 0.0)


@numba.njit(cache=True)
def _pairs_kernel(a, h, s, c, p, q, z0, z1, rho, eta, weta, xt, xw, sphero):  # pragma: no cover - compiled
    """Rod volume of each (rod, region) pair: planes `eta`, panels in xi between breakpoints.

    In each plane the xi range is the section's extent clipped to the radial
    interval; it is split at the section's corners and wherever a chord end
    crosses ``z0`` or ``z1``, and each panel gets the Gauss nodes `xt`, `xw`.
    """
    m, k_eta = eta.shape
    out = np.zeros(m)
    for j in range(m):
        hs = h[j] * s[j]
        cs = max(c[j], _TINY)
        ss = max(s[j], _TINY)
        acc = 0.0
        bp = np.empty(24)
        for k in range(k_eta):
            we = weta[j, k]
            if we == 0.0:
                continue
            e = eta[j, k]
            w = math.sqrt(max(a[j] * a[j] - e * e, 0.0))
            wc = w * c[j]
            reach = hs + (w if sphero else wc)
            pe = p[j] + e
            root = math.sqrt(max(rho[j] * rho[j] - pe * pe, 0.0))
            lo_lim = max(-reach, -q[j] - root)
            hi_lim = min(reach, -q[j] + root)
            if hi_lim <= lo_lim:
                continue
            bp[0] = lo_lim
            bp[1] = hi_lim
            bp[2] = -hs - wc
            bp[3] = -hs + wc
            bp[4] = hs - wc
            bp[5] = hs + wc
            n = 6
            for side in range(2):
                zz = z0[j] if side == 0 else z1[j]
                bp[n] = (-h[j] - zz * c[j]) / ss
                bp[n + 1] = (h[j] - zz * c[j]) / ss
                bp[n + 2] = (zz * s[j] + w) / cs
                bp[n + 3] = (zz * s[j] - w) / cs
                n += 4
                if sphero:
                    for side2 in range(2):
                        sign = 2.0 * side2 - 1.0
                        d = zz - sign * h[j] * c[j]
                        disc = w * w - d * d
                        if disc > 0:
                            r = math.sqrt(disc)
                            bp[n] = sign * hs - r
                            bp[n + 1] = sign * hs + r
                            n += 2
            for t in range(n):  # clip, and insertion-sort (n <= 22)
                v = min(max(bp[t], lo_lim), hi_lim)
                u = t
                while u > 0 and bp[u - 1] > v:
                    bp[u] = bp[u - 1]
                    u -= 1
                bp[u] = v
            for t in range(n - 1):
                half = 0.5 * (bp[t + 1] - bp[t])
                if half <= 0.0:
                    continue
                mid = bp[t] + half
                for u in range(len(xt)):
                    x = mid + half * xt[u]
                    acc += we * half * xw[u] * _chord_overlap(x, s[j], c[j], h[j], w, z0[j], z1[j], sphero)
        out[j] = acc
    return out
