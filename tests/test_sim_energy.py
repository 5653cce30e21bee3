"""Contact energy: analytic cases, finite-difference gradients, neighbour lists."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sim.energy import rod_energy, sphere_energy
from sim.minimise import Tolerances, cg, fire
from sim.scene import Scene


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _scene(n, alpha, a, **geom):
    sc = Scene(n, alpha, **geom)
    sc.set_radius(a)
    return sc


def _fd_check(sc, x, u, eps=1e-6):
    """Largest relative error of the analytic gradient against central differences."""
    e, gx, gq = sc.energy(x.copy(), u.copy())
    assert e > 0
    scale = max(np.abs(gx).max(), np.abs(gq).max() if gq is not None else 0.0)
    worst = 0.0
    for i, c in itertools.product(range(len(x)), range(3)):
        xp, xm = x.copy(), x.copy()
        xp[i, c] += eps
        xm[i, c] -= eps
        fd = (sc.energy(xp, u.copy())[0] - sc.energy(xm, u.copy())[0]) / (2 * eps)
        worst = max(worst, abs(fd - gx[i, c]) / scale)
    if gq is not None:
        for i in range(len(x)):
            t1 = _unit(np.cross(u[i], [0.3, -0.5, 0.8]))
            for t in (t1, np.cross(u[i], t1)):
                def en(s):
                    uu = u.copy()
                    uu[i] = _unit(u[i] + s / sc.lever * t)  # turn the axis: the lever arm moves by s along t
                    return sc.energy(x.copy(), uu)[0]
                fd = (en(eps) - en(-eps)) / (2 * eps)
                worst = max(worst, abs(fd - gq[i] @ t) / scale)
    return worst


def _random_rods(rng, n, alpha, a, box):
    x = rng.uniform(-0.5 * box, 0.5 * box, size=(n, 3))
    x[:, 2] += 0.5 * box
    return x, _unit(rng.normal(size=(n, 3)))


@pytest.mark.parametrize("alpha", [1.0, 1.25, 4.0, 64.0])
def test_pair_gradient_periodic_box(rng, alpha):
    n, box = 12, 6.0
    a = 0.9 if alpha < 10 else 0.08
    sc = _scene(n, alpha, a, box=box)
    x, u = _random_rods(rng, n, alpha, a, box)
    assert _fd_check(sc, x, u) < 1e-6


@pytest.mark.parametrize("alpha", [1.0, 3.0, 64.0])
def test_wall_gradient_cylinder(rng, alpha):
    # rods pushed through the side wall, the floor and the lid
    n, radius, height = 8, 2.0, 3.0
    a = 0.3 if alpha < 10 else 0.02
    sc = _scene(n, alpha, a, radius=radius, height=height)
    r = rng.uniform(1.6, 2.2, n)
    th = rng.uniform(0, 2 * np.pi, n)
    z = rng.choice([0.1, 1.5, 2.9], n)
    x = np.column_stack([r * np.cos(th), r * np.sin(th), z])
    u = _unit(rng.normal(size=(n, 3)))
    assert _fd_check(sc, x, u) < 1e-6


def test_two_parallel_rods_analytic():
    sigma, h, gap = 1.0, 3.0, 0.8
    sc = _scene(2, 1 + h / 0.5, 0.5, box=50.0)
    u = np.array([[1.0, 0, 0], [1.0, 0, 0]])
    x = np.array([[0.0, 0, 10], [1.0, gap, 10]])  # side by side, shifted along the axis
    e, gx, gq = sc.energy(x, u)
    assert e == pytest.approx(0.5 * (1 - gap / sigma) ** 2, rel=1e-14)
    force = (1 - gap / sigma) / sigma
    np.testing.assert_allclose(gx, [[0, force, 0], [0, -force, 0]], atol=1e-15)
    # the contact is at the middle of the overlap [-2, 3], s = 0.5 on rod 1 and
    # t = -0.5 on rod 2: torques (gradient per tip displacement) s F / h
    np.testing.assert_allclose(gq, [[0, 0.5 * force / h, 0], [0, 0.5 * force / h, 0]], atol=1e-15)
    x[1, 0] = 0.0  # not shifted: no torque at all
    e, gx, gq = sc.energy(x, u)
    assert e == pytest.approx(0.5 * (1 - gap / sigma) ** 2, rel=1e-14)
    np.testing.assert_allclose(gq, 0.0, atol=1e-15)
    # exactly touching: no energy, no force
    x[1, 1] = sigma
    e, gx, gq = sc.energy(x, u)
    assert e == 0.0 and not gx.any() and not gq.any()


def test_crossing_rods_and_wall_analytic():
    sc = _scene(2, 5.0, 0.5, radius=10.0, height=20.0)
    x = np.array([[0.0, 0, 5], [0.0, 0.4, 5]])
    u = np.array([[1.0, 0, 0], [0, 0, 1.0]])
    e, gx, gq = sc.energy(x, u)  # d = 0.4 between crossing axes
    assert e == pytest.approx(0.5 * 0.6**2, rel=1e-14)
    np.testing.assert_allclose(gq, 0.0, atol=1e-15)  # contact at both centres
    # rod standing on the floor, its lower tip 0.2 into the floor: w = -0.2 + a ... here a = 0.5
    x = np.array([[0.0, 0, 2.0 - 0.2], [5.0, 0, 10]])
    u = np.array([[0, 0, 1.0], [0, 0, 1.0]])  # h = 2
    e, gx, gq = sc.energy(x, u)
    w = x[0, 2] - 2.0
    assert e == pytest.approx(0.5 * (1 - w / 0.5) ** 2, rel=1e-14)
    assert gx[0, 2] == pytest.approx(-(1 - w / 0.5) / 0.5, rel=1e-14)


def test_sphere_kernel_matches_segment_kernel_at_zero_length(rng):
    n, box = 30, 5.0
    x = rng.uniform(0, box, size=(n, 3))
    spheres = _scene(n, 1.0, 0.6, radius=2.0, height=5.0)
    segments = Scene(n, 1.0, radius=2.0, height=5.0, sphere_kernel=False)
    segments.set_radius(0.6)
    u = _unit(rng.normal(size=(n, 3)))
    x[:, :2] -= 2.5
    e1, g1, _ = spheres.energy(x.copy(), u)
    e2, g2, _ = segments.energy(x.copy(), u)
    assert e1 > 0 and e1 == pytest.approx(e2, rel=1e-13)
    np.testing.assert_allclose(g1, g2, rtol=0, atol=1e-13 * np.abs(g1).max())


@pytest.mark.parametrize("periodic", [True, False])
def test_neighbour_list_equals_all_pairs(rng, periodic):
    # long rods in a small box: several images of one pair interact
    n, alpha = 40, 8.0
    if periodic:
        sc = Scene(n, alpha, box=4.0)
    else:
        sc = Scene(n, alpha, radius=2.0, height=4.0)
    sc.set_radius(0.2)  # L = 3.2 > box / 2
    x = rng.uniform(0, 4.0, size=(n, 3))
    x[:, :2] -= 2.0
    u = _unit(rng.normal(size=(n, 3)))
    e, gx, gq = sc.energy(x.copy(), u)
    # brute force over every pair and every image shift in {-1, 0, 1}^3
    shifts = [np.zeros(3)] if not periodic else [4.0 * np.array(s) for s in itertools.product((-1, 0, 1), repeat=3)]
    pi, pj, sh = [], [], []
    for i in range(n):
        for j in range(i + 1, n):
            for s in shifts:
                pi.append(i), pj.append(j), sh.append(s)
    pi, pj, sh = np.array(pi), np.array(pj), np.array(sh)
    gx2, gq2, c = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, dtype=np.int64)
    e2, _ = rod_energy(x, u, sc.h, sc.sigma, pi, pj, sh, len(pi), not periodic, 2.0, 4.0, gx2, gq2, c)
    assert e > 1.0
    assert e == pytest.approx(e2, rel=1e-12)
    np.testing.assert_allclose(gx, gx2, atol=1e-12 * np.abs(gx2).max())
    if periodic:
        assert sc.neighbours.shift[: sc.neighbours.npairs].any()  # images were used


@pytest.mark.parametrize("method", [cg, fire])
def test_coincident_rods_are_pushed_apart_to_contact(method):
    sc = _scene(2, 4.0, 0.5, box=20.0)
    x = np.array([[0.0, 0, 10], [0.0, 0, 10]])
    u = np.array([[0.0, 0, 1.0], [0.0, 0, 1.0]])
    e, gx, gq = sc.energy(x.copy(), u)
    assert e == pytest.approx(0.5) and np.isfinite(gx).all() and np.abs(gx).max() > 0
    res = method(sc, x, u, Tolerances(e_stop=1e-30, max_iter=5000))
    assert res.energy < 1e-28
    sep = np.linalg.norm(res.x[1] - res.x[0])
    assert sep >= 1.0 - 1e-6  # no overlap left
    if method is cg:
        assert sep == pytest.approx(1.0, abs=1e-6)  # and no farther than needed
    assert abs(res.u[0] @ res.u[1]) == pytest.approx(1.0, abs=1e-12)  # still parallel


def test_pressed_parallel_rods_separate_without_turning():
    sc = _scene(2, 8.0, 0.5, box=30.0)
    x = np.array([[0.0, 0, 10], [0.0, 0.5, 10]])
    u = np.array([[1.0, 0, 0], [1.0, 0, 0]])
    res = cg(sc, x, u, Tolerances(e_stop=1e-30))
    assert res.energy < 1e-28
    np.testing.assert_allclose(res.u, u, atol=1e-14)
    assert res.x[1, 1] - res.x[0, 1] == pytest.approx(1.0, abs=1e-7)


def test_sphere_energy_analytic():
    x = np.array([[0.0, 0, 0.3], [0.7, 0, 0.3]])
    gx, c = np.zeros((2, 3)), np.zeros(2, dtype=np.int64)
    pi, pj, sh = np.array([0]), np.array([1]), np.zeros((1, 3))
    e, worst = sphere_energy(x, 1.0, pi, pj, sh, 1, True, 5.0, 5.0, gx, c)
    # pair: d = 0.7; floor: both centres at z = 0.3 < a = 0.5
    expect = 0.5 * 0.3**2 + 2 * 0.5 * (1 - 0.3 / 0.5) ** 2
    assert e == pytest.approx(expect, rel=1e-14)
    assert list(c) == [2, 2]


def _build(x, u, h, cut, periodic, lo, ext):
    from sim.neighbours import build_pairs

    cap = 64 * len(x)
    pi, pj, sh = np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64), np.empty((cap, 3))
    m = build_pairs(x, u, h, cut, periodic, np.asarray(lo, float), np.asarray(ext, float), pi, pj, sh)
    assert m <= cap
    return pi[:m], pj[:m], sh[:m]


def _energy_of(x, u, h, pairs):
    pi, pj, sh = pairs
    n = len(x)
    gx, gq, c = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, dtype=np.int64)
    e, worst = rod_energy(x, u, h, 0.5, pi, pj, sh, len(pi), False, 0.0, 0.0, gx, gq, c)
    return np.array([e, worst]), gx, gq, c


def test_pair_list_is_every_pair_within_reach_and_independent_of_threads(rng):
    # crowded rods (up to ~30 partners j > i each: the rows of 16 overflow) in a
    # periodic box smaller than 3 cells per side
    import numba

    from sim.geometry import segment_distance

    n, box, h, cut = 120, 3.0, 0.5, 0.6
    x = rng.uniform(-0.5 * box, 0.5 * box, size=(n, 3))
    u = _unit(rng.normal(size=(n, 3)))
    lo, ext = (-0.5 * box,) * 3, (box,) * 3
    want = set()
    for i in range(n):
        for j in range(i + 1, n):
            for s in itertools.product((-1, 0, 1), repeat=3):
                s = box * np.array(s, dtype=float)
                if segment_distance(x[i], u[i], h, x[j] + s, u[j], h)[0] < cut:
                    want.add((i, j, *s))
    partners = np.bincount([w[0] for w in want], minlength=n)
    assert partners.max() > 16  # the second search runs
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = _build(x, u, h, cut, True, lo, ext)
        numba.set_num_threads(threads)
        many = _build(x, u, h, cut, True, lo, ext)
        numba.set_num_threads(1)
        e_one = _energy_of(x, u, h, one)
        numba.set_num_threads(threads)
        e_many = _energy_of(x, u, h, one)
    finally:
        numba.set_num_threads(threads)
    for a, b in zip(e_one, e_many):  # the sums run in list order on any number of threads
        np.testing.assert_array_equal(a, b)
    assert e_one[0][0] > 0
    pi, pj, sh = one
    assert {(i, j, *s) for i, j, s in zip(pi, pj, sh)} == want and len(pi) == len(want)
    assert np.all(np.diff(pi) >= 0)  # grouped by rod, as the serial search stores them
    for a, b in zip(one, many):
        np.testing.assert_array_equal(a, b)
