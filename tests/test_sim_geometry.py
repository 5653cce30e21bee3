"""Segment-segment distance against an exact rational-arithmetic reference."""

from __future__ import annotations

import numpy as np
import pytest

from test_sim_segref import exact_segment_distance
from sim.geometry import point_segment_distance, segment_distance, segment_distances

DIAMETER = 1.0
TOL = 1e-12 * DIAMETER


def _unit(v):
    return v / np.linalg.norm(v)


def _rotated(u, theta, rng):
    v = _unit(np.cross(u, rng.normal(size=3)))
    return np.cos(theta) * u + np.sin(theta) * v


def _error(c1, u1, h1, c2, u2, h2):
    """``(d, err)``: the distance and its worst error against the exact reference, counting
    the returned closest points (inf when they lie outside their segments)."""
    d, s, t = segment_distance(np.asarray(c1, float), np.asarray(u1, float), h1,
                               np.asarray(c2, float), np.asarray(u2, float), h2)
    ref = exact_segment_distance(c1, u1, h1, c2, u2, h2)
    if not (-h1 <= s <= h1 and -h2 <= t <= h2):
        return d, np.inf
    # the returned parameters name two points of the segments at that distance
    p = np.asarray(c1) + s * np.asarray(u1)
    q = np.asarray(c2) + t * np.asarray(u2)
    return d, max(abs(d - ref), abs(np.linalg.norm(q - p) - d))


def _check(c1, u1, h1, c2, u2, h2):
    d, err = _error(c1, u1, h1, c2, u2, h2)
    assert err <= TOL, (d, err)
    return d


def test_random_pairs(rng):
    worst = 0.0
    for _ in range(300):
        c1 = rng.normal(size=3) * 4
        c2 = c1 + rng.normal(size=3) * 3
        worst = max(worst, _error(c1, _unit(rng.normal(size=3)), rng.uniform(0, 16), c2, _unit(rng.normal(size=3)),
                                  rng.uniform(0, 16))[1])
    assert worst <= TOL


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_exactly_parallel_and_antiparallel(rng, sign):
    worst = 0.0
    for _ in range(60):
        u = _unit(rng.normal(size=3))
        c1 = rng.normal(size=3)
        c2 = c1 + rng.normal(size=3) * 2 + u * rng.uniform(-40, 40)
        worst = max(worst, _error(c1, u, rng.uniform(0, 16), c2, sign * u, rng.uniform(0, 16))[1])
    assert worst <= TOL


def test_parallel_side_by_side_is_the_perpendicular_gap():
    u = np.array([1.0, 0.0, 0.0])
    d, s, t = segment_distance(np.zeros(3), u, 5.0, np.array([1.0, 0.7, 0.0]), u, 5.0)
    assert d == pytest.approx(0.7, abs=1e-15)
    # the closest points are the middle of the overlap [-4, 5]: no spurious torque
    assert s == pytest.approx(0.5) and t == pytest.approx(-0.5)


@pytest.mark.parametrize("exponent", [-14, -13, -12, -10, -8, -6, -4, -2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_nearly_parallel(rng, exponent, sign):
    worst = 0.0
    for _ in range(25):
        u1 = _unit(rng.normal(size=3))
        theta = sign * 10.0**exponent * rng.uniform(1, 10)
        u2 = _rotated(u1, theta, rng) * rng.choice([-1, 1])
        h1, h2 = rng.uniform(0.5, 32, 2)
        c1 = rng.normal(size=3)
        # side by side, shifted along the axis, and crossing through each other
        c2 = c1 + rng.normal(size=3) * rng.choice([1e-9, 1e-3, 1.0]) + u1 * rng.uniform(-h1, h1)
        worst = max(worst, _error(c1, u1, h1, c2, u2, h2)[1])
        s0, t0 = rng.uniform(-h1, h1), rng.uniform(-h2, h2)
        p = c1 + s0 * u1
        worst = max(worst, _error(c1, u1, h1, p - t0 * u2, u2, h2)[1])
    assert worst <= TOL


def test_crossing_segments_touch(rng):
    for _ in range(50):
        u1, u2 = _unit(rng.normal(size=3)), _unit(rng.normal(size=3))
        h1, h2 = rng.uniform(1, 10, 2)
        p = rng.normal(size=3)
        c1 = p - rng.uniform(-h1, h1) * u1
        c2 = p - rng.uniform(-h2, h2) * u2
        d = _check(c1, u1, h1, c2, u2, h2)
        assert d < 1e-13


def test_zero_length_segments(rng):
    for _ in range(100):
        c1, c2 = rng.normal(size=3), rng.normal(size=3)
        u1, u2 = _unit(rng.normal(size=3)), _unit(rng.normal(size=3))
        _check(c1, u1, 0.0, c2, u2, rng.uniform(0, 5))
        _check(c1, u1, rng.uniform(0, 5), c2, u2, 0.0)
        d = _check(c1, u1, 0.0, c2, u2, 0.0)
        assert d == pytest.approx(np.linalg.norm(c2 - c1), rel=1e-15)


def test_coincident_segments_have_zero_distance(rng):
    u = _unit(rng.normal(size=3))
    c = rng.normal(size=3)
    assert _check(c, u, 3.0, c, u, 3.0) == 0.0
    assert _check(c, u, 3.0, c, -u, 1.0) == 0.0


def test_point_segment_and_vectorised_forms(rng):
    c, u = np.zeros(3), np.array([0.0, 0.0, 1.0])
    d, t = point_segment_distance(np.array([3.0, 4.0, 10.0]), c, u, 2.0)
    assert d == pytest.approx(np.hypot(5.0, 8.0)) and t == 2.0
    m = 50
    c1, c2 = rng.normal(size=(m, 3)), rng.normal(size=(m, 3))
    u1 = rng.normal(size=(m, 3))
    u1 /= np.linalg.norm(u1, axis=1)[:, None]
    u2 = rng.normal(size=(m, 3))
    u2 /= np.linalg.norm(u2, axis=1)[:, None]
    h1, h2 = rng.uniform(0, 3, m), rng.uniform(0, 3, m)
    ds = segment_distances(c1, u1, h1, c2, u2, h2)
    ref = [exact_segment_distance(c1[k], u1[k], h1[k], c2[k], u2[k], h2[k]) for k in range(m)]
    np.testing.assert_allclose(ds, ref, rtol=0, atol=TOL)
