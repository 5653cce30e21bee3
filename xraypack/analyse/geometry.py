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
are mapped by ``sin(pi t / 2)`` to absorb the square-root ends of the arcs). The ``eta`` integral uses
Gauss-Chebyshev nodes of the second kind, exact for a whole cylinder.

Accuracy knobs: ``n_eta`` (planes) and ``n_xi`` (Gauss-Legendre nodes per
panel). The error, measured in ``benchmarks/bench_analyse_accuracy.py``, comes
from the ``eta`` integral of sections whose shape changes with ``eta`` and,
for spherocylinders, the circular arcs of the caps.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..rodtable import RodTable

__all__ = ["RodSlicer", "DEFAULT_N_ETA", "DEFAULT_N_XI"]

#: Default accuracy knobs (see ``benchmarks/results/analyse.md``).
DEFAULT_N_ETA = 12
#: Gauss nodes per panel: one is exact for a cylinder's straight sections.
DEFAULT_N_XI = {"cylinder": 1, "spherocylinder": 4}
#: (rod, region) pairs per chunk, to bound the memory of the chord arrays.
_CHUNK = 1024
_TINY = 1e-300


class RodSlicer:
    """Rod material inside co-axial cylinders ``{r < rho, z0 < z < z1}``.

    Parameters
    ----------
    table : RodTable
        The rods; their shape (cylinder or spherocylinder) is used.
    n_eta, n_xi : int, optional
        Accuracy knobs: planes across each rod, and Gauss nodes per panel of a
        section (default 1 for cylinders, 4 for spherocylinders). The defaults keep phi in a bin of L/10 within 1e-3 of the
        exact value.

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
        for name, v in (("n_eta", n_eta), ("n_xi", n_xi)):
            if not float(v).is_integer() or v < 1:
                raise InputError(f"{name} must be a positive integer, got {v!r}")
        self.n_eta, self.n_xi = int(n_eta), int(n_xi)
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

    def per_rod(self, rho: float, z0: float, z1: float) -> np.ndarray:
        """Volume of each rod inside one region ``{r < rho, z0 < z < z1}``."""
        rr, zz0, zz1 = (np.array([v], dtype=np.float64) for v in (rho, z0, z1))
        inside, rods, _ = self._classify(rr, zz0, zz1)
        out = np.where(inside[0], self.volumes, 0.0)
        if len(rods):
            out[rods] = self.pair_volumes(rods, rr[[0] * len(rods)], zz0[[0] * len(rods)], zz1[[0] * len(rods)])
        return out

    def pair_volumes(self, rods, rho, z0, z1) -> np.ndarray:
        """Volume of rod ``rods[m]`` inside ``{r < rho[m], z0[m] < z < z1[m]}``."""
        rods = np.asarray(rods, dtype=np.int64)
        out = np.empty(len(rods))
        for start in range(0, len(rods), _CHUNK):
            sl = slice(start, start + _CHUNK)
            out[sl] = self._pairs(rods[sl], rho[sl], z0[sl], z1[sl])
        return out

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

    def _pairs(self, i, rho, z0, z1) -> np.ndarray:
        a, h, s, c = (v[i][:, None] for v in (self.a, self.h, self.s, self.c))
        zc, rc = self.zc[i][:, None], self.rc[i][:, None]
        # Finite limits that do not cut the rod stand in for infinite ones.
        z0r = np.maximum(z0[:, None], -self.zext[i][:, None] - a + zc) - zc
        z1r = np.minimum(z1[:, None], self.zext[i][:, None] + a + zc) - zc
        rho = np.minimum(rho[:, None], rc + self.rext[i][:, None] + a)
        w = a * self._eta_sin  # (m, n_eta) half-width of the section in each plane
        eta = a * self._eta_x
        hs, wc = h * s, w * c
        reach = hs + (w if self.sphero else wc)
        # Radial restriction r < rho: an interval of xi in each plane.
        pe = self.p[i][:, None] + eta
        root = np.sqrt(np.maximum(rho * rho - pe * pe, 0.0))
        q = self.q[i][:, None]
        lo_lim = np.maximum(-reach, -q - root)
        hi_lim = np.maximum(np.minimum(reach, -q + root), lo_lim)
        bps = [np.broadcast_to(b, w.shape) for b in (-hs - wc, -hs + wc, hs - wc, hs + wc)]
        cs, ss = np.maximum(c, _TINY), np.maximum(s, _TINY)
        for zz in (z0r, z1r):
            bps += [(-h - zz * c) / ss, (h - zz * c) / ss, (zz * s + w) / cs, (zz * s - w) / cs]
            if self.sphero:
                for sign in (-1.0, 1.0):
                    d = zz - sign * h * c
                    r = np.sqrt(np.maximum(w * w - d * d, 0.0))
                    bps += [sign * hs - r, sign * hs + r]
        bp = np.stack(np.broadcast_arrays(*bps), axis=-1)
        bp = np.sort(np.clip(bp, lo_lim[..., None], hi_lim[..., None]), axis=-1)
        bp = np.concatenate([lo_lim[..., None], bp, hi_lim[..., None]], axis=-1)
        half = 0.5 * (bp[..., 1:] - bp[..., :-1])  # (m, n_eta, n_panels)
        xi = (bp[..., :-1] + half)[..., None] + half[..., None] * self._xi_t
        weight = ((a * self._eta_w)[..., None] * half)[..., None] * self._xi_w
        e = (slice(None), None, None)
        lo, hi = _chord(xi, s[e], c[e], h[e], w[..., None, None], self.sphero)
        ln = np.clip(np.minimum(hi, z1r[e]) - np.maximum(lo, z0r[e]), 0.0, None)
        return (weight * ln).sum(axis=(1, 2, 3))


def _chord(xi, s, c, h, w, sphero: bool):
    """z interval, relative to the rod centre, of the vertical chord at `xi`.

    The section is centred at the origin of the (xi, z) plane with its axis
    along (s, c), half-length `h` and half-width `w`; a stadium adds half-discs
    of radius `w` at both ends.
    """
    cs, ss = np.maximum(c, _TINY), np.maximum(s, _TINY)
    lo = np.maximum((-h - xi * s) / cs, (xi * c - w) / ss)
    hi = np.minimum((h - xi * s) / cs, (xi * c + w) / ss)
    if sphero:
        empty = hi <= lo
        for sign in (-1.0, 1.0):
            d = xi - sign * h * s
            disc = w * w - d * d
            hit = disc > 0
            r = np.sqrt(np.maximum(disc, 0.0))
            zm = sign * h * c
            lo = np.where(hit, np.where(empty, zm - r, np.minimum(lo, zm - r)), lo)
            hi = np.where(hit, np.where(empty, zm + r, np.maximum(hi, zm + r)), hi)
            empty = empty & ~hit
    return lo, np.maximum(hi, lo)
