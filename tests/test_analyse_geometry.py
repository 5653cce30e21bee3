"""Rod volume inside regions (RodSlicer) against exact geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from xraypack.analyse.geometry import RodSlicer
from xraypack.errors import InputError
from xraypack.rodtable import RodTable


def table(centers, axes, length=8.0, diameter=1.0, shape="cylinder", R=20.0, H=20.0):
    centers = np.atleast_2d(centers)
    n = len(centers)
    return RodTable(centers=centers, axes=np.atleast_2d(axes) * np.ones((n, 1)), lengths=np.full(n, length),
                    diameters=np.full(n, diameter), shape=shape, container_radius=R, container_height=H,
                    source="synthetic")


def seg_area(a, t):
    """Area of the part x < t of a disc of radius a (independent closed form)."""
    t = np.clip(t, -a, a)
    return a * a * np.arccos(-t / a) + t * np.sqrt(a * a - t * t)


def circle_overlap(r1, r2, d):
    """Area of the intersection of two discs (closed form)."""
    if d >= r1 + r2:
        return 0.0
    if d <= abs(r1 - r2):
        return math.pi * min(r1, r2) ** 2
    a1 = r1 * r1 * math.acos((d * d + r1 * r1 - r2 * r2) / (2 * d * r1))
    a2 = r2 * r2 * math.acos((d * d + r2 * r2 - r1 * r1) / (2 * d * r2))
    return a1 + a2 - 0.5 * math.sqrt((-d + r1 + r2) * (d + r1 - r2) * (d - r1 + r2) * (d + r1 + r2))


def test_vertical_rod_slabs_exact():
    t = table([0, 0, 5.3], [0, 0, 1])  # spans z = 1.3 .. 9.3
    e = np.arange(0.0, 11.0, 1.0)
    v = RodSlicer(t, n_eta=3).total(np.full(10, 5.0), e[:-1], e[1:])
    inside = np.clip(np.minimum(e[1:], 9.3) - np.maximum(e[:-1], 1.3), 0, None)
    np.testing.assert_allclose(v, math.pi * 0.25 * inside, rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("shape", ["cylinder", "spherocylinder"])
def test_whole_rods_sum_to_their_volumes(shape, rng):
    n = 60
    t = table(rng.uniform(-3, 3, (n, 3)) + [0, 0, 10], rng.normal(size=(n, 3)), shape=shape)
    exact = np.pi * 0.25 * (8.0 if shape == "cylinder" else 7.0) + (0 if shape == "cylinder" else np.pi / 6)
    s = RodSlicer(t)
    np.testing.assert_allclose(s.per_rod(np.inf, -np.inf, np.inf), exact, rtol=1e-12)
    # slabs tiling all of space: the sum is the total volume, caps included
    e = np.linspace(0, 20, 37)
    tiles = s.total(np.full(36, 1e3), e[:-1], e[1:])
    # each slab has its own quadrature nodes: the sum is exact to the quadrature's accuracy
    assert tiles.sum() == pytest.approx(n * exact, rel=1e-5)
    # and annuli tiling the plane
    re = np.linspace(0, 12, 23)
    cum = s.total(re, np.zeros(23), np.full(23, 20.0))
    assert cum[-1] == pytest.approx(n * exact, rel=1e-12)


def test_sphere_slabs_are_spherical_caps():
    # a spherocylinder with L = D is a sphere: any axis, slabs cut exact caps
    for axis in ([0, 0, 1], [1, 0, 0], [0.3, 0.4, 0.8]):
        t = table([0.2, 0.1, 5.0], axis, length=1.0, shape="spherocylinder")
        s = RodSlicer(t)
        for d in (0.1, 0.3, 0.5, 0.8):
            cap = math.pi * d * d * (1.5 - d) / 3
            assert s.total([50.0], [5.5 - d], [10.0])[0] == pytest.approx(cap, abs=5e-5 * math.pi / 6)


def test_spherocylinder_cap_slab_is_a_spherical_cap():
    # vertical spherocylinder: length 8, a = 0.5, segment from z = 1.5 to 8.5, caps to 1 and 9
    t = table([0, 0, 5.0], [0, 0, 1], shape="spherocylinder")
    s = RodSlicer(t)
    for d in (0.1, 0.3, 0.5):  # slab 9 - d < z holds a spherical cap of height d
        cap = math.pi * d * d * (3 * 0.5 - d) / 3
        v = s.total([5.0], [9.0 - d], [10.0])[0]
        assert v == pytest.approx(cap, abs=2e-5 * t.volumes()[0])
        v = RodSlicer(t, n_eta=64, n_xi=8).total([5.0], [9.0 - d], [10.0])[0]
        assert v == pytest.approx(cap, rel=1e-3)
    assert s.total([5.0], [0.0], [20.0])[0] == pytest.approx(math.pi * 0.25 * 7 + math.pi / 6, rel=1e-12)


@pytest.mark.parametrize("axis", [[1, 1, 1], [0.3, -0.2, 1.0], [1, 0, 0.05]])
@pytest.mark.parametrize("shape", ["cylinder", "spherocylinder"])
def test_plane_through_centre_splits_volume_in_halves(axis, shape):
    t = table([1.0, -0.5, 6.0], axis, shape=shape)
    s = RodSlicer(t)
    below, above = s.total([1e3, 1e3], [-1e3, 6.0], [6.0, 1e3])
    v = t.volumes()[0]
    assert below == pytest.approx(v / 2, rel=2e-5) and above == pytest.approx(v / 2, rel=2e-5)
    assert below + above == pytest.approx(v, rel=1e-4)


def test_horizontal_rod_slabs_are_disc_segments():
    a, L = 0.5, 8.0
    t = table([0.0, 0.0, 0.5], [1, 0.3, 0])  # lying on the floor
    e = np.array([0, 0.17, 0.4, 0.55, 0.8, 1.0])
    v = RodSlicer(t).total(np.full(5, 100.0), e[:-1], e[1:])
    ref = L * (seg_area(a, e[1:] - 0.5) - seg_area(a, e[:-1] - 0.5))
    np.testing.assert_allclose(v, ref, atol=1e-4 * math.pi * a * a * L)
    assert v.sum() == pytest.approx(math.pi * a * a * L, rel=1e-4)


def test_vertical_rod_cut_by_a_cylinder_is_a_disc_overlap():
    # rods parallel to the container axis, partly inside r < rho
    rho = 3.0
    for x in (2.6, 2.9, 3.2, 3.45):
        t = table([x, 0.4, 5.0], [0, 0, 1])
        d = math.hypot(x, 0.4)
        v = RodSlicer(t).total([rho], [0.0], [20.0])[0]
        # to within 2e-3 of the rod's volume at the default accuracy, 2e-4 at a high one
        assert v == pytest.approx(8.0 * circle_overlap(0.5, rho, d), abs=2e-3 * t.volumes()[0])
        v = RodSlicer(t, n_eta=48).total([rho], [0.0], [20.0])[0]
        assert v == pytest.approx(8.0 * circle_overlap(0.5, rho, d), abs=2e-4 * t.volumes()[0])


@pytest.mark.parametrize("shape", ["cylinder", "spherocylinder"])
def test_tilted_rod_against_monte_carlo(shape, rng):
    # an oblique rod crossing both the radial limit and the slab: compare with 4e5 random points
    c, u, a = np.array([2.5, 1.0, 4.0]), np.array([0.5, -0.3, 0.8]), 0.5
    u = u / np.linalg.norm(u)
    t = table(c, u, shape=shape)
    h = t.segment_half_lengths()[0]
    v = RodSlicer(t).total([3.0], [3.5], [5.0])[0]
    m = 400_000
    p = c + rng.uniform(-1, 1, (m, 3)) * [4.6, 4.6, 4.6]
    d = p - c
    al = d @ u
    if shape == "cylinder":
        inside = (np.abs(al) <= h) & (np.linalg.norm(d - al[:, None] * u, axis=1) <= a)
    else:  # points within a of the axis segment
        inside = np.linalg.norm(d - np.clip(al, -h, h)[:, None] * u, axis=1) <= a
    reg = inside & (np.hypot(p[:, 0], p[:, 1]) < 3.0) & (p[:, 2] > 3.5) & (p[:, 2] < 5.0)
    box = 9.2**3
    mc = reg.mean() * box
    err = math.sqrt(reg.mean() * (1 - reg.mean()) / m) * box
    assert abs(v - mc) < 4 * err


def test_knobs_are_validated():
    t = table([0, 0, 5.0], [0, 0, 1])
    with pytest.raises(InputError, match="n_eta"):
        RodSlicer(t, n_eta=0)
    with pytest.raises(InputError, match="n_xi"):
        RodSlicer(t, n_xi=1.5)
