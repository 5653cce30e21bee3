"""A quick random deposition of non-overlapping rods in a cylinder.

Not a jammed packing (that is the simulator's job, :mod:`sim`): rods are
dropped one by one under "gravity" from a random position and orientation and
stop at the first contact with the floor or a rod below, the lowest of a few
random trials being kept. The result has what the renderer's test scenes need:
rods touching side by side and crossing, rods lying flat on the floor and rods
against the wall, at a packing fraction of roughly 0.2 to 0.35 for rods and 0.5
for spheres.

Overlap is tested on capsules (points within ``a`` of the axis segment): exact
for spherocylinders, conservative for flat-ended cylinders (their capsule of
segment length ``L`` contains them), so no two rods ever overlap.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..errors import InputError
from ..rodtable import RodTable

__all__ = ["deposit", "segment_distance", "vary_sizes", "bend_rods"]


@njit(cache=True)
def segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> float:
    """Shortest distance between the segments p1-q1 and p2-q2.

    Parameters
    ----------
    p1, q1, p2, q2 : (3,) ndarray of float64
        The segments' ends.

    Returns
    -------
    float
    """
    d1 = q1 - p1
    d2 = q2 - p2
    r = p1 - p2
    a = d1 @ d1
    e = d2 @ d2
    f = d2 @ r
    eps = 1e-300
    if a <= eps and e <= eps:
        return math.sqrt(r @ r)
    if a <= eps:
        s = 0.0
        t = min(max(f / e, 0.0), 1.0)
    else:
        c = d1 @ r
        if e <= eps:
            t = 0.0
            s = min(max(-c / a, 0.0), 1.0)
        else:
            b = d1 @ d2
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > 1e-14 * a * e else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((b - c) / a, 0.0), 1.0)
    diff = (p1 + s * d1) - (p2 + t * d2)
    return math.sqrt(diff @ diff)


@njit(cache=True)
def _lowest_point(cz, uz, h, a, flat):
    """Lowest z of a rod: of the end disc (flat) or end cap (capsule)."""
    reach = a * math.sqrt(max(0.0, 1.0 - uz * uz)) if flat else a
    return cz - h * abs(uz) - reach


@njit(cache=True)
def _gap(c, u, z, h_body, h_caps, a, flat, ends_p, ends_q, n, skip=-1):
    """Free distance of the rod at height z to the floor and to rods 0..n-1 but `skip` (negative: overlap)."""
    gap = _lowest_point(z, u[2], h_body, a, flat)
    p = np.empty(3)
    q = np.empty(3)
    for i in range(3):
        p[i] = c[i] - h_caps * u[i]
        q[i] = c[i] + h_caps * u[i]
    p[2] = z - h_caps * u[2]
    q[2] = z + h_caps * u[2]
    for j in range(n):
        if j == skip:
            continue
        # rods that are apart laterally never meet in a vertical fall
        if (min(p[0], q[0]) - max(ends_p[j, 0], ends_q[j, 0]) > 2 * a or
                min(ends_p[j, 0], ends_q[j, 0]) - max(p[0], q[0]) > 2 * a or
                min(p[1], q[1]) - max(ends_p[j, 1], ends_q[j, 1]) > 2 * a or
                min(ends_p[j, 1], ends_q[j, 1]) - max(p[1], q[1]) > 2 * a):
            continue
        g = segment_distance(p, q, ends_p[j], ends_q[j]) - 2.0 * a
        if g < gap:
            gap = g
    return gap


@njit(cache=True)
def _wall_gap(c, u, h_caps, a, radius):
    """Free distance of a rod's capsule to the wall r = radius (negative: through it)."""
    rp = math.hypot(c[0] - h_caps * u[0], c[1] - h_caps * u[1])
    rq = math.hypot(c[0] + h_caps * u[0], c[1] + h_caps * u[1])
    return radius - a - max(rp, rq)


@njit(cache=True)
def _settle(i, centres, axes, ends_p, ends_q, n, moves, step, radius, height, a, h_body, h_caps, flat, rot=1.0):
    """Random downhill moves of rod i (translation and tilt) that keep every gap >= 0."""
    c = centres[i].copy()
    u = axes[i].copy()
    for _m in range(moves):
        un = u.copy()
        for k in range(3):
            un[k] += rot * step / max(h_caps, a) * (2.0 * np.random.random() - 1.0)
        un /= math.sqrt(un @ un)
        if un[2] < 0.0:
            un *= -1.0
        if np.random.random() < 0.5:
            # pivot about the lower end (a leaning rod falls flatter)
            cn = c - h_caps * u + h_caps * un
        else:
            cn = c.copy()
        cn[0] += step * (2.0 * np.random.random() - 1.0)
        cn[1] += step * (2.0 * np.random.random() - 1.0)
        cn[2] -= step * np.random.random()
        if cn[2] > c[2]:
            continue
        if _wall_gap(cn, un, h_caps, a, radius) < 0.0:
            continue
        if cn[2] + h_body * un[2] + (a * math.sqrt(max(0.0, 1.0 - un[2] ** 2)) if flat else a) > height:
            continue
        if _gap(cn, un, cn[2], h_body, h_caps, a, flat, ends_p, ends_q, n, i) < 0.0:
            continue
        c = cn
        u = un
        ends_p[i] = c - h_caps * u
        ends_q[i] = c + h_caps * u
    centres[i] = c
    axes[i] = u


@njit(cache=True)
def _deposit(n_max, radius, height, a, h_body, h_caps, flat, trials, tilt, max_fail, seed, moves,
             sweep_every=25, sweep_moves=20):
    """Numba core of :func:`deposit`; returns (centres, axes) of the rods placed."""
    np.random.seed(seed)
    centres = np.zeros((n_max, 3))
    axes = np.zeros((n_max, 3))
    ends_p = np.zeros((n_max, 3))
    ends_q = np.zeros((n_max, 3))
    n = 0
    fails = 0
    tol = 1e-4 * a
    while n < n_max and fails < max_fail:
        best_z = 1e300
        best_c = np.zeros(3)
        best_u = np.zeros(3)
        for _trial in range(trials):
            cos_t = np.random.random() ** tilt
            phi = 2.0 * math.pi * np.random.random()
            sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
            u = np.array([sin_t * math.cos(phi), sin_t * math.sin(phi), cos_t])
            # lateral position such that both capsule ends fit inside the wall
            c = np.zeros(3)
            fits = False
            for _pos in range(50):
                rr = (radius - a) * math.sqrt(np.random.random())
                ang = 2.0 * math.pi * np.random.random()
                c[0] = rr * math.cos(ang)
                c[1] = rr * math.sin(ang)
                if _wall_gap(c, u, h_caps, a, radius) >= 0.0:
                    fits = True
                    break
            if not fits:
                continue
            # start above everything that could be under it
            z = height + 2.0 * (h_caps + a)
            for j in range(n):
                top = max(ends_p[j, 2], ends_q[j, 2]) + a + h_caps * cos_t + a + 1e-9
                if top > z:
                    z = top
            # conservative advancement down to the first contact: steps of the
            # free gap, at least a/8 (grazing passes), bisection on overlap
            z_free = z
            gap = 0.0
            for _it in range(10000):
                gap = _gap(c, u, z, h_body, h_caps, a, flat, ends_p, ends_q, n)
                if gap < 0.0:
                    lo, hi = z, z_free
                    for _b in range(40):
                        mid = 0.5 * (lo + hi)
                        if _gap(c, u, mid, h_body, h_caps, a, flat, ends_p, ends_q, n) < 0.0:
                            lo = mid
                        else:
                            hi = mid
                    z = hi
                    gap = 0.0
                    break
                if gap < tol:
                    break
                z_free = z
                z -= max(gap, 0.125 * a)
            c[2] = z
            top = z + h_body * u[2] + (a * sin_t if flat else a)
            if top > height:
                continue
            if z < best_z:
                best_z = z
                best_c[:] = c
                best_u[:] = u
        if best_z == 1e300:
            fails += 1
            continue
        fails = 0
        centres[n] = best_c
        axes[n] = best_u
        ends_p[n] = best_c - h_caps * best_u
        ends_q[n] = best_c + h_caps * best_u
        n += 1
        if moves > 0:
            _settle(n - 1, centres, axes, ends_p, ends_q, n, moves, 0.5 * a, radius, height, a,
                    h_body, h_caps, flat)
            if n % sweep_every == 0:
                # let the whole pile settle a little, bottom up
                order = np.argsort(centres[:n, 2])
                for i in order:
                    _settle(i, centres, axes, ends_p, ends_q, n, sweep_moves, 0.5 * a, radius,
                            height, a, h_body, h_caps, flat)
    return centres[:n].copy(), axes[:n].copy()


def deposit(*, alpha: float, diameter: float, radius: float, height: float, n: int | None = None,
            shape: str = "cylinder", trials: int = 8, tilt: float = 1.0, seed: int = 0,
            max_fail: int = 50, settle: int = 200) -> RodTable:
    """Drop rods one by one into a cylinder until `n` are in or no more fit.

    Parameters
    ----------
    alpha : float
        Aspect ratio ``L / D`` (1 with ``shape='spherocylinder'`` gives spheres).
    diameter : float
        Rod diameter ``D`` (the table's length unit, mm).
    radius, height : float
        Container inner radius and height. Rods are dropped into a container
        taller by one rod length until `max_fail` rods in a row find no place;
        then every rod reaching above `height` is removed (the paper's top cut).
    n : int, optional
        At most this many rods, the lowest (default: all that fit).
    shape : {'cylinder', 'spherocylinder'}
    trials : int
        Random drops per rod; the one that lands lowest is kept (more trials:
        denser, more horizontal packings).
    tilt : float
        Trial orientations have ``cos(theta) = U**tilt`` (U uniform): 1 is
        isotropic, larger is more horizontal.
    max_fail : int
        Rods in a row that find no place before the filling stops.
    settle : int
        Random downhill moves (small shifts and tilts that keep every rod
        apart) of each rod after it lands: lets it slide off the rods it hit.
    seed : int

    Returns
    -------
    RodTable
        ``source='synthetic'``, metadata ``placement: deposition``, ``seed``,
        ``alpha`` and ``phi``.
    """
    if shape not in ("cylinder", "spherocylinder"):
        raise InputError(f"shape: {shape!r} is not 'cylinder' or 'spherocylinder'")
    for name, v in (("alpha", alpha), ("diameter", diameter), ("radius", radius), ("height", height)):
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"{name}: must be a positive number, got {v!r}")
    if shape == "spherocylinder" and alpha < 1:
        raise InputError(f"alpha: a spherocylinder has alpha >= 1, got {alpha!r}")
    length = alpha * diameter
    a = 0.5 * diameter
    flat = shape == "cylinder"
    h_body = 0.5 * length if flat else 0.5 * length - a
    h_caps = 0.5 * length if flat else h_body
    if 2 * a > 2 * radius or (length if flat else 2 * a) > height + 2 * radius:
        raise InputError(f"rods of length {length} and diameter {diameter} do not fit the container")
    # Fill a taller container and cut it at `height` like the paper's top cut:
    # rods reaching above it are removed, so the top is not an artificial wall.
    fill = height + length
    n_max = int(3 * radius**2 * fill / (a * a * length)) + 1
    centres, axes = _deposit(n_max, float(radius), float(fill), a, h_body, h_caps, flat,
                             int(trials), float(tilt), int(max_fail), int(seed), int(settle))
    top = centres[:, 2] + h_body * np.abs(axes[:, 2]) + (
        a * np.sqrt(np.clip(1 - axes[:, 2] ** 2, 0, 1)) if flat else a)
    keep = np.flatnonzero(top <= height)
    if n is not None:
        keep = keep[np.argsort(top[keep], kind="stable")[: int(n)]]
        keep.sort()
    centres, axes = centres[keep], axes[keep]
    table = RodTable(centers=centres, axes=axes, lengths=np.full(len(centres), length),
                     diameters=np.full(len(centres), float(diameter)), shape=shape,
                     container_radius=radius, container_height=height, source="synthetic",
                     meta={"placement": "deposition", "seed": int(seed), "alpha": float(alpha)})
    return table.with_meta(phi=table.packing_fraction())


@njit(cache=True)
def _polyline_distance(p: np.ndarray, q: np.ndarray) -> float:
    """Shortest distance between the polylines through the points `p` (k, 3) and `q` (m, 3)."""
    best = np.inf
    for i in range(p.shape[0] - 1):
        for j in range(q.shape[0] - 1):
            d = segment_distance(p[i], p[i + 1], q[j], q[j + 1])
            if d < best:
                best = d
    return best


def vary_sizes(table: RodTable, *, length_spread: float = 0.05, diameter_spread: float = 0.03,
               seed: int = 0) -> RodTable:
    """The rods of `table` with manufactured spreads of length and diameter.

    Each rod keeps its centre and axis; its length becomes
    ``L (1 - length_spread (1 + U))`` and its diameter
    ``D (1 - diameter_spread (1 + V))`` with ``U``, ``V`` uniform on
    [-1, 1]. The sizes are spread by +-`length_spread` and +-`diameter_spread`
    about their means, ``(1 - length_spread) L`` and ``(1 - diameter_spread) D``;
    rods only shrink, so a packing without overlaps stays without.

    Parameters
    ----------
    table : RodTable
    length_spread, diameter_spread : float
        Half widths of the spreads, fractions of the mean (0 to 0.5).
    seed : int

    Returns
    -------
    RodTable
        The same rods and metadata, with ``length_spread``, ``diameter_spread``
        and ``spread_seed`` added to it.

    Raises
    ------
    InputError
        A spread outside 0 to 0.5.
    """
    for name, v in (("length_spread", length_spread), ("diameter_spread", diameter_spread)):
        if not (math.isfinite(v) and 0 <= v <= 0.5):
            raise InputError(f"{name}: must be a fraction from 0 to 0.5, got {v!r}")
    rng = np.random.default_rng(seed)
    fl = 1.0 - length_spread * (1.0 + rng.uniform(-1.0, 1.0, table.n))
    fd = 1.0 - diameter_spread * (1.0 + rng.uniform(-1.0, 1.0, table.n))
    lengths, diameters = table.lengths * fl, table.diameters * fd
    if table.shape == "spherocylinder":
        lengths = np.maximum(lengths, diameters)
    out = RodTable(centers=table.centers.copy(), axes=table.axes.copy(), lengths=lengths, diameters=diameters,
                   shape=table.shape, units=table.units, container_radius=table.container_radius,
                   container_height=table.container_height, source=table.source, ids=table.ids.copy(),
                   columns={k: v.copy() for k, v in table.columns.items()}, meta=dict(table.meta))
    return out.with_meta(length_spread=float(length_spread), diameter_spread=float(diameter_spread),
                         spread_seed=int(seed))


def bend_rods(table: RodTable, *, sagitta: tuple[float, float] = (0.02, 0.05), seed: int = 0,
              tries: int = 32, points: int = 9) -> RodTable:
    """The rods of `table` bent into circular arcs, where they have room.

    Every rod, in a random order, is given a sagitta drawn uniformly from
    `sagitta` (fractions of its length) and a random direction across its
    axis, its centroid kept; the bend is kept when the bent rod comes no
    closer to any other rod (as it stands then), to the wall or to the floor
    than before and than touching; otherwise up to `tries` other draws are
    made, and a rod with no room stays straight. Distances are those of the
    centre lines (polylines of `points` points) less the radii: exact for
    spherocylinders, conservative for flat ends.

    Parameters
    ----------
    table : RodTable
        Rods in the container frame (``bend``, ``bend_ux/uy/uz`` columns are replaced).
    sagitta : (lo, hi)
        Range of the sagittas, fractions of the rod length.
    seed, tries, points : int

    Returns
    -------
    RodTable
        With the columns ``bend`` (sagitta, table units; 0 for a straight rod)
        and ``bend_ux``, ``bend_uy``, ``bend_uz``, and the metadata
        ``bent_rods`` (how many were bent) and ``bend_sagitta``.

    Raises
    ------
    InputError
        `sagitta` not within 0 to 0.3.
    """
    from scipy.spatial import cKDTree

    from .rasterise import bend_geometry

    lo, hi = (float(v) for v in sagitta)
    if not (0 <= lo <= hi < 0.3):
        raise InputError(f"sagitta: expected 0 <= lo <= hi < 0.3 (fractions of the length), got {sagitta!r}")
    rng = np.random.default_rng(seed)
    n = table.n
    a = 0.5 * table.diameters
    sag = np.zeros(n)
    dirs = np.zeros((n, 3))
    cols = {k: v for k, v in table.columns.items() if k not in ("bend", "bend_ux", "bend_uy", "bend_uz")}

    def lines(idx, s, d):
        t = table.subset(np.asarray(idx))
        t.columns.update({"bend": s, "bend_ux": d[:, 0], "bend_uy": d[:, 1], "bend_uz": d[:, 2]})
        g = bend_geometry(t)
        tt = np.linspace(-1.0, 1.0, points)
        if g is None:
            h = t.segment_half_lengths()
            return t.centers[:, None, :] + (h[:, None] * tt[None, :])[..., None] * t.axes[:, None, :]
        return g.centre_line(t, tt)

    # the polyline's chord error (arc against its chords) counts against the room
    reach = 0.5 * table.lengths + a + hi * table.lengths
    tree = cKDTree(table.centers)
    pairs = tree.query_pairs(2 * float(reach.max()), output_type="ndarray")
    near = [[] for _ in range(n)]
    for i, j in pairs:
        near[i].append(j)
        near[j].append(i)
    cur = lines(np.arange(n), sag, dirs)
    periodic = table.is_periodic
    R = table.container_radius
    for i in rng.permutation(n):
        nb = np.array(near[i], dtype=np.int64)
        before = [_polyline_distance(cur[i], cur[j]) for j in nb]
        r0 = float(np.hypot(cur[i][:, 0], cur[i][:, 1]).max())
        z0 = float(cur[i][:, 2].min())
        u = table.axes[i]
        e1 = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        for _ in range(tries):
            s = rng.uniform(lo, hi) * table.lengths[i]
            ang = rng.uniform(0.0, 2 * np.pi)
            d = np.cos(ang) * e1 + np.sin(ang) * e2
            line = lines([i], np.array([s]), d[None])[0]
            err = (2 * s / (points - 1)) ** 2   # a generous bound of the chords' sagitta
            ok = True
            if not periodic:
                r1 = float(np.hypot(line[:, 0], line[:, 1]).max())
                ok = r1 + a[i] <= max(R, r0 + a[i]) - err and float(line[:, 2].min()) - a[i] >= min(0.0, z0 - a[i]) + err
            for j, b in zip(nb, before):
                if not ok:
                    break
                ok = _polyline_distance(line, cur[j]) - err >= min(b, a[i] + a[j])
            if ok:
                sag[i], dirs[i], cur[i] = s, d, line
                break
    cols.update({"bend": sag, "bend_ux": dirs[:, 0], "bend_uy": dirs[:, 1], "bend_uz": dirs[:, 2]})
    out = RodTable(centers=table.centers.copy(), axes=table.axes.copy(), lengths=table.lengths.copy(),
                   diameters=table.diameters.copy(), shape=table.shape, units=table.units,
                   container_radius=table.container_radius, container_height=table.container_height,
                   source=table.source, ids=table.ids.copy(), columns=cols, meta=dict(table.meta))
    return out.with_meta(bent_rods=int(np.count_nonzero(sag)), bend_sagitta=f"{lo:g}-{hi:g} of the length")
