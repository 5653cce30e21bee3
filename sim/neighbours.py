"""Verlet neighbour list of rod pairs, filtered by axis-segment distance.

Candidates come from a cell list of side at least ``L + skin`` (``L`` the
end-to-end length), built in O(N); only pairs whose axis segments are closer
than ``sigma + skin`` are kept, so the force loop visits the few rods that can
touch, not the hundreds whose centres lie within a rod length. The list stays
valid while every axis point has moved less than half the skin: a point of a
segment moves at most as far as its farther endpoint (tip), so the test is on
the tips, and growth of the rods uses up skin too (:meth:`NeighbourList.valid`).

In a periodic cube each kept pair carries its image shift, and every image
within reach is listed, so a box only needs to exceed ``L + skin``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .geometry import closest_approach

__all__ = ["NeighbourList", "build_pairs"]


@njit(cache=True, inline="always")
def _wrap(k, nc, ext, periodic):
    """Cell index along one side, the image shift it implies, and whether it exists."""
    if periodic:
        if k < 0:
            return k + nc, -ext, True
        if k >= nc:
            return k - nc, ext, True
        return k, 0.0, True
    return k, 0.0, 0 <= k < nc


@njit(cache=True, parallel=True)
def _rod_pairs(x, u, h, cut, periodic, ext, nc, head, nxt, ci, rods, rows_j, rows_shift, counts):
    """For every rod ``i = rods[r]`` (in parallel), its partners j > i closer than
    `cut`, in the serial visiting order: row r of `rows_j` / `rows_shift`
    (``counts[r]`` may exceed the rows' width: then only the first ones were stored)."""
    width = rows_j.shape[1]
    rc = 2.0 * h + cut  # centre distance beyond which segments cannot be within cut
    rc2 = rc * rc
    cut2 = cut * cut
    for r in prange(rods.shape[0]):
        i = rods[r]
        m = 0
        for dx in range(-1, 2):
            kx, sx, okx = _wrap(ci[i, 0] + dx, nc[0], ext[0], periodic)
            if not okx:
                continue
            for dy in range(-1, 2):
                ky, sy, oky = _wrap(ci[i, 1] + dy, nc[1], ext[1], periodic)
                if not oky:
                    continue
                for dz in range(-1, 2):
                    kz, sz, okz = _wrap(ci[i, 2] + dz, nc[2], ext[2], periodic)
                    if not okz:
                        continue
                    # With fewer than 3 cells per side the same cell is reached
                    # through several offsets, each with its own image shift.
                    j = head[(kx * nc[1] + ky) * nc[2] + kz]
                    while j >= 0:
                        if j > i:
                            rx = x[j, 0] + sx - x[i, 0]
                            ry = x[j, 1] + sy - x[i, 1]
                            rz = x[j, 2] + sz - x[i, 2]
                            # bounding boxes of the two segments, widened by cut
                            if (abs(rx) < h * (abs(u[i, 0]) + abs(u[j, 0])) + cut
                                    and abs(ry) < h * (abs(u[i, 1]) + abs(u[j, 1])) + cut
                                    and abs(rz) < h * (abs(u[i, 2]) + abs(u[j, 2])) + cut
                                    and rx * rx + ry * ry + rz * rz < rc2):
                                d2, _, _ = closest_approach(rx, ry, rz, u[i, 0], u[i, 1], u[i, 2], h,
                                                            u[j, 0], u[j, 1], u[j, 2], h)
                                if d2 < cut2:
                                    if m < width:
                                        rows_j[r, m] = j
                                        rows_shift[r, m, 0] = sx
                                        rows_shift[r, m, 1] = sy
                                        rows_shift[r, m, 2] = sz
                                    m += 1
                        j = nxt[j]
        counts[r] = m


@njit(cache=True)
def build_pairs(x: np.ndarray, u: np.ndarray, h: float, cut: float, periodic: bool, lo: np.ndarray,
                ext: np.ndarray, out_i: np.ndarray, out_j: np.ndarray, out_shift: np.ndarray) -> int:
    """Fill the arrays with pairs (i < j, image) whose segments are closer than `cut`.

    Parameters
    ----------
    x, u : (N, 3) ndarray
        Centres (in ``[lo, lo + ext)`` for a periodic box) and unit axes.
    h : float
        Axis half length.
    cut : float
        Segment distance below which a pair is kept.
    periodic : bool
        Periodic cube of side ``ext[0]`` (else open cells clamped to the domain).
    lo, ext : (3,) ndarray
        Domain corner and extent.
    out_i, out_j, out_shift : ndarray
        Output buffers of capacity M.

    Returns
    -------
    int
        Number of pairs found (may exceed M: then only M were stored).

    Notes
    -----
    The rods are searched in parallel (``prange``); the pairs are stored in
    the serial order (by i, then by cell offset and cell chain), so the list,
    and every sum over it, does not depend on the number of threads.
    """
    n = x.shape[0]
    rc = 2.0 * h + cut
    nc = np.empty(3, dtype=np.int64)
    side = np.empty(3)
    for c in range(3):
        nc[c] = max(1, int(ext[c] / rc))
        side[c] = ext[c] / nc[c]
    ncell = nc[0] * nc[1] * nc[2]
    head = -np.ones(ncell, dtype=np.int64)
    nxt = -np.ones(n, dtype=np.int64)
    ci = np.empty((n, 3), dtype=np.int64)
    for i in range(n):
        for c in range(3):
            k = int(math.floor((x[i, c] - lo[c]) / side[c]))
            if k < 0:
                k = 0
            elif k >= nc[c]:
                k = nc[c] - 1
            ci[i, c] = k
        cell = (ci[i, 0] * nc[1] + ci[i, 1]) * nc[2] + ci[i, 2]
        nxt[i] = head[cell]
        head[cell] = i
    # rows of 16 partners hold almost every rod; the few with more are searched again
    rods = np.arange(n)
    counts = np.zeros(n, dtype=np.int64)
    rows_j = np.empty((n, 16), dtype=np.int64)
    rows_shift = np.empty((n, 16, 3))
    _rod_pairs(x, u, h, cut, periodic, ext, nc, head, nxt, ci, rods, rows_j, rows_shift, counts)
    more = np.nonzero(counts > 16)[0]
    slot = -np.ones(n, dtype=np.int64)  # row of rod i in the second search
    wide = max(counts.max(), 16) if n > 0 else 16
    more_j = np.empty((more.shape[0], wide), dtype=np.int64)
    more_shift = np.empty((more.shape[0], wide, 3))
    more_counts = np.zeros(more.shape[0], dtype=np.int64)
    if more.shape[0] > 0:
        _rod_pairs(x, u, h, cut, periodic, ext, nc, head, nxt, ci, more, more_j, more_shift, more_counts)
        for r in range(more.shape[0]):
            slot[more[r]] = r
    cap = out_i.shape[0]
    m = 0
    for i in range(n):
        r = slot[i]
        for k in range(counts[i]):
            if m < cap:
                out_i[m] = i
                if r < 0:
                    out_j[m] = rows_j[i, k]
                    out_shift[m, 0] = rows_shift[i, k, 0]
                    out_shift[m, 1] = rows_shift[i, k, 1]
                    out_shift[m, 2] = rows_shift[i, k, 2]
                else:
                    out_j[m] = more_j[r, k]
                    out_shift[m, 0] = more_shift[r, k, 0]
                    out_shift[m, 1] = more_shift[r, k, 1]
                    out_shift[m, 2] = more_shift[r, k, 2]
            m += 1
    return m


@njit(cache=True)
def max_tip_displacement(x: np.ndarray, u: np.ndarray, h: float, x0: np.ndarray, u0: np.ndarray,
                         h0: float) -> float:
    """Largest distance any rod endpoint has moved from its reference position.

    Parameters
    ----------
    x, u : (N, 3) ndarray
        Current centres and unit axes.
    h : float
        Current axis half length.
    x0, u0 : (N, 3) ndarray
        Reference centres and unit axes.
    h0 : float
        Reference axis half length.

    Returns
    -------
    d : float
        Largest distance between an endpoint ``x + s h u`` and its reference
        ``x0 + s h0 u0`` (``s = -1, 1``), in the length units of `x`.
    """
    n = x.shape[0]
    worst = 0.0
    for i in range(n):
        for sgn in (-1.0, 1.0):
            dx = x[i, 0] + sgn * h * u[i, 0] - x0[i, 0] - sgn * h0 * u0[i, 0]
            dy = x[i, 1] + sgn * h * u[i, 1] - x0[i, 1] - sgn * h0 * u0[i, 1]
            dz = x[i, 2] + sgn * h * u[i, 2] - x0[i, 2] - sgn * h0 * u0[i, 2]
            d = dx * dx + dy * dy + dz * dz
            if d > worst:
                worst = d
    return math.sqrt(worst)


class NeighbourList:
    """Pairs within ``sigma + skin``, rebuilt only when the tips have moved too far.

    Parameters
    ----------
    periodic : bool
        Periodic cube (positions wrapped into the box at each rebuild).
    lo, ext : (3,) array_like
        Domain corner and extent (the cylinder's bounding box, or the cube).
    skin : float
        Extra distance, as a fraction of the diameter.
    """

    def __init__(self, periodic, lo, ext, skin=0.3):
        self.periodic = bool(periodic)
        self.lo = np.asarray(lo, dtype=np.float64)
        self.ext = np.asarray(ext, dtype=np.float64)
        self.skin_fraction = float(skin)
        self.pi = np.zeros(0, dtype=np.int64)
        self.pj = np.zeros(0, dtype=np.int64)
        self.shift = np.zeros((0, 3))
        self.npairs = 0
        self.builds = 0
        self._ref = None

    def valid(self, x, u, h, sigma) -> bool:
        """Whether the list still holds every pair closer than `sigma`."""
        if self._ref is None:
            return False
        x0, u0, h0, sigma0, skin = self._ref
        if x.shape != x0.shape:
            return False
        growth = max(sigma - sigma0, 0.0)  # tip motion from a change of h is in disp
        disp = max_tip_displacement(x, u, h, x0, u0, h0)
        return 2.0 * disp + growth < skin

    def reference(self):
        """``(x, u, h, sigma)`` at the last build (arrays owned by the list; a build must exist)."""
        x0, u0, h0, sigma0, _ = self._ref
        return x0, u0, h0, sigma0

    def adopt(self, pi, pj, shift, npairs, x0, u0, h0, sigma0, builds):
        """Take over a list rebuilt by a compiled loop (:mod:`sim.loops`) at (x0, u0, h0, sigma0)."""
        self.pi, self.pj, self.shift, self.npairs = pi, pj, shift, int(npairs)
        self._ref = (x0, u0, float(h0), float(sigma0), self.skin_fraction * float(sigma0))
        self.builds += int(builds)

    def update(self, x, u, h, sigma) -> bool:
        """Rebuild if needed (wrapping `x` in place for a periodic box); True if rebuilt."""
        if self.valid(x, u, h, sigma):
            return False
        if self.periodic:
            x -= self.lo
            np.mod(x, self.ext, out=x)
            x += self.lo
        skin = self.skin_fraction * sigma
        cut = sigma + skin
        n = len(x)
        cap = max(len(self.pi), 8 * n + 16)
        while True:
            pi = np.empty(cap, dtype=np.int64)
            pj = np.empty(cap, dtype=np.int64)
            sh = np.empty((cap, 3))
            m = build_pairs(x, u, float(h), float(cut), self.periodic, self.lo, self.ext, pi, pj, sh)
            if m <= cap:
                break
            cap = int(m * 1.3) + 16
        self.pi, self.pj, self.shift, self.npairs = pi, pj, sh, m
        self._ref = (x.copy(), u.copy(), float(h), float(sigma), skin)
        self.builds += 1
        return True
