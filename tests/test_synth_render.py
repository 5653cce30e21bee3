"""The core renderer: partial-volume fractions, the grid mapping, labels, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from xraypack.errors import InputError
from xraypack.rodtable import RodTable
from xraypack.synth import Grid, default_grid, render_volume
from xraypack.synth._kernels import box_halfspace_fraction
from xraypack.synth.placement import deposit


def one_rod(center, axis, length=8.0, diameter=1.0, shape="cylinder", radius=5.0, height=10.0):
    return RodTable(centers=[center], axes=[axis], lengths=[length], diameters=[diameter], shape=shape,
                    container_radius=radius, container_height=height, source="synthetic")


def random_axes(rng, n):
    u = rng.normal(size=(n, 3))
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def numpy_sdf(points, c, u, h, a, capsule):
    """Signed distance to a rod, written independently of the kernel (numpy)."""
    d = points - c
    t = d @ u
    if capsule:
        tc = np.clip(t, -h, h)
        return np.linalg.norm(d - tc[:, None] * u, axis=1) - a
    r = np.linalg.norm(d - t[:, None] * u, axis=1)
    dr, dl = r - a, np.abs(t) - h
    outside = np.hypot(np.maximum(dr, 0), np.maximum(dl, 0))
    return outside + np.minimum(np.maximum(dr, dl), 0)


# ------------------------------------------------------------------ box / plane
def test_box_halfspace_axis_aligned_is_linear():
    # normal along x: the fraction is the part of the edge below the plane
    for s in np.linspace(-0.6, 0.6, 13):
        expect = min(max(0.5 - s / 1.0, 0.0), 1.0)
        assert box_halfspace_fraction(s, 1.0, 0.0, 0.0, 1.0, 2.0, 3.0) == pytest.approx(expect, abs=1e-12)


def test_box_halfspace_matches_monte_carlo(rng):
    pts = rng.uniform(-0.5, 0.5, size=(200_000, 3)) * np.array([1.0, 0.7, 1.3])
    for _ in range(12):
        n = random_axes(rng, 1)[0]
        s = rng.uniform(-0.6, 0.6)
        expect = np.mean(pts @ n <= -s)
        got = box_halfspace_fraction(s, n[0], n[1], n[2], 1.0, 0.7, 1.3)
        assert got == pytest.approx(expect, abs=4e-3)
        # complementary half-spaces fill the box
        assert got + box_halfspace_fraction(-s, -n[0], -n[1], -n[2], 1.0, 0.7, 1.3) == pytest.approx(1.0, abs=1e-12)


def test_box_halfspace_diagonal_plane_through_centre_is_half():
    n = np.ones(3) / math.sqrt(3)
    assert box_halfspace_fraction(0.0, *n, 1.0, 1.0, 1.0) == pytest.approx(0.5, abs=1e-14)
    # plane cutting off one corner: tetrahedron of volume c^3/6
    c = 0.3 / math.sqrt(3)  # distance of the plane from the corner along the normal
    s = math.sqrt(3) / 2 - c  # centre's distance outside that plane
    assert box_halfspace_fraction(s, *n, 1.0, 1.0, 1.0) == pytest.approx(0.3**3 / 6, rel=1e-9)


# ------------------------------------------------------------- single rods
@pytest.mark.parametrize("shape", ["cylinder", "spherocylinder"])
def test_single_rod_volume_every_orientation(shape, rng):
    """6 voxels per diameter: rendered volume == pi a^2 L (or the spherocylinder's) within 1%."""
    vs = 1.0 / 6.0
    axes = np.vstack([[0, 0, 1], [1, 0, 0], [0, 1, 0], [1, 1, 0], [1, 1, 1], random_axes(rng, 10)])
    for u in axes:
        t = one_rod(rng.uniform(-0.5, 0.5, 3) + [0, 0, 5], u, shape=shape)
        expect = math.pi * 0.25 * 8.0 if shape == "cylinder" else math.pi * 0.25 * 7.0 + math.pi / 6
        got = render_volume(t, voxel_size=vs).data.sum(dtype=np.float64) * vs**3
        assert got == pytest.approx(expect, rel=1e-2)
        # the method's own accuracy is much better than the 1% asked for
        assert got == pytest.approx(expect, rel=3e-3)


def test_single_rod_anisotropic_voxels(rng):
    vs = (0.25, 0.15, 0.1)
    for u in random_axes(rng, 5):
        t = one_rod([0.1, -0.2, 5.0], u, length=6.0, diameter=1.2)
        vol = render_volume(t, voxel_size=vs)
        assert vol.voxel_size == vs
        got = vol.data.sum(dtype=np.float64) * np.prod(vs)
        assert got == pytest.approx(math.pi * 0.36 * 6.0, rel=3e-3)


def test_sphere_volume():
    t = one_rod([0.0, 0.0, 2.0], [0, 0, 1], length=2.0, diameter=2.0, shape="spherocylinder",
                radius=2.0, height=4.0)
    vs = 0.2  # 10 voxels per diameter
    got = render_volume(t, voxel_size=vs).data.sum(dtype=np.float64) * vs**3
    assert got == pytest.approx(4 / 3 * math.pi, rel=3e-3)


def test_interior_is_one_and_far_outside_is_zero():
    t = one_rod([0.0, 0.0, 5.0], [0, 0, 1], length=6.0, diameter=2.0)
    vol = render_volume(t, voxel_size=0.1)
    g = default_grid(t, 0.1)
    z, y, x = np.meshgrid(g.centres(0), g.centres(1), g.centres(2), indexing="ij")
    r = np.hypot(x, y)
    inner = (r < 1.0 - 0.1) & (np.abs(z - 5) < 3.0 - 0.1)
    outer = (r > 1.0 + 0.1) | (np.abs(z - 5) > 3.0 + 0.1)
    assert np.all(vol.data[inner] == 1.0)
    assert np.all(vol.data[outer] == 0.0)
    assert vol.data.dtype == np.float32 and vol.data.min() >= 0 and vol.data.max() <= 1


def test_partial_voxels_near_flat_end_are_exact():
    """A vertical rod whose end is in mid-voxel: that plane holds exactly the cut fraction."""
    vs = 0.1
    t = one_rod([0.0, 0.0, 2.5], [0, 0, 1], length=3.03, diameter=2.0, radius=2, height=5)
    vol = render_volume(t, voxel_size=vs)
    g = default_grid(t, vs)
    # top end at z = 4.015: plane k covering [4.0, 4.1) is cut at 15% of its height
    k = int(np.floor((4.015 - g.origin[0]) / vs))
    plane, below = vol.data[k].sum(dtype=np.float64), vol.data[k - 1].sum(dtype=np.float64)
    assert plane / below == pytest.approx(0.15, abs=1e-4)
    assert below * vs**2 == pytest.approx(math.pi, rel=2e-3)


# ------------------------------------------------------------- the mapping
def test_grid_mapping_round_trip():
    g = Grid((10, 20, 30), (0.5, 0.2, 0.1), (-1.0, -2.0, -1.5))
    idx = np.array([[0, 0, 0], [9, 19, 29], [3.5, 2.25, 7.0]])
    pts = g.to_mm(idx)
    assert np.allclose(pts[0], [-1.5 + 0.05, -2.0 + 0.1, -1.0 + 0.25])
    assert np.allclose(g.to_index(pts), idx)
    assert np.allclose(g.centres(0)[[0, -1]], [-0.75, 3.75])


def test_rendered_centroid_is_the_rod_centre(rng):
    """The material's centre of mass, mapped to mm through the grid, is the rod centre."""
    for u in random_axes(rng, 3):
        c = np.array([0.7, -1.3, 4.9])
        t = one_rod(c, u, length=5.0, diameter=1.0)
        vs = (0.2, 0.1, 0.15)
        vol = render_volume(t, voxel_size=vs)
        g = default_grid(t, vs)
        w = vol.data.astype(np.float64)
        k, j, i = (np.sum(w * idx) / w.sum() for idx in np.indices(w.shape))
        assert np.allclose(g.to_mm([k, j, i]), c, atol=2e-3)


def test_default_grid_conventions():
    t = one_rod([0.0, 0.0, 5.0], [0, 0, 1], radius=3.0, height=10.0)
    g = default_grid(t, 0.25)
    # axis at the x-y centre, floor at the bottom face of slice 0, container inside
    assert g.origin[0] == 0.0
    assert g.origin[1] == pytest.approx(-0.5 * g.shape[1] * 0.25)
    assert g.origin[2] == pytest.approx(-0.5 * g.shape[2] * 0.25)
    assert g.upper[0] >= 3.0 and g.upper[2] >= 10.0
    gw = default_grid(t, 0.25, wall=1.0)
    assert gw.origin[0] <= -1.0 and gw.upper[0] >= 4.0
    assert (gw.origin[0] / 0.25) == pytest.approx(round(gw.origin[0] / 0.25))
    # a rod through the floor: less than half a voxel is cut, more extends the grid
    low = one_rod([0.0, 0.0, 4.0 - 0.3 * 0.25], [0, 0, 1], radius=3.0, height=10.0)
    assert default_grid(low, 0.25).origin[0] == 0.0
    render_volume(low, voxel_size=0.25)
    lower = one_rod([0.0, 0.0, 4.0 - 0.7 * 0.25], [0, 0, 1], radius=3.0, height=10.0)
    assert default_grid(lower, 0.25).origin[0] == -0.25


# ------------------------------------------------------------- packings
def rsa_vertical_and_flat(rng, n_try, radius, height, length, diameter):
    """Non-overlapping rods by rejection (test's own placement, brute force)."""
    a = diameter / 2
    cs, us = [], []
    for _ in range(n_try):
        u = random_axes(rng, 1)[0]
        if u[2] < 0:
            u = -u
        h = length / 2
        c = rng.uniform([-radius, -radius, 0], [radius, radius, height])
        p, q = c - h * u, c + h * u
        if max(np.hypot(*p[:2]), np.hypot(*q[:2])) + a > radius or min(p[2], q[2]) - a < 0 \
                or max(p[2], q[2]) + a > height:
            continue
        ok = True
        for c2, u2 in zip(cs, us):
            # sample both axes densely: conservative segment distance
            s = np.linspace(-h, h, 41)
            d = np.min(np.linalg.norm((c + s[:, None] * u)[:, None] - (c2 + s[:, None] * u2)[None], axis=2))
            if d < 2 * a + length / 40:
                ok = False
                break
        if ok:
            cs.append(c)
            us.append(u)
    return np.array(cs), np.array(us)


def test_packing_fraction_of_rendered_packing():
    """Mean rod material over the container == the table's phi within 0.5%, 6 voxels per diameter."""
    for shape in ("cylinder", "spherocylinder"):
        t = deposit(alpha=4, diameter=1.0, radius=5.0, height=8.0, shape=shape, seed=3)
        assert t.n > 20
        vs = 1.0 / 6.0
        vol = render_volume(t, voxel_size=vs)
        g = default_grid(t, vs)
        z, y, x = np.meshgrid(g.centres(0), g.centres(1), g.centres(2), indexing="ij", sparse=True)
        outside = (np.hypot(x, y) > 5.0 + vs) | (z > 8.0 + vs)
        assert vol.data[np.broadcast_to(outside, vol.shape)].max() == 0.0
        phi = vol.data.sum(dtype=np.float64) * vs**3 / (math.pi * 25 * 8)
        assert phi == pytest.approx(t.packing_fraction(), rel=5e-3)


def test_slab_volumes_of_vertical_rods_are_exact(rng):
    """phi per z-plane == pi a^2 x (overlap of each rod with the plane) / plane area, to 1e-3."""
    n = 12
    cs = np.column_stack([np.linspace(-3, 3, n), rng.uniform(-1, 1, n), rng.uniform(2.0, 4.0, n)])
    lengths = rng.uniform(1.0, 3.0, n)
    t = RodTable(centers=cs, axes=np.tile([0, 0, 1.0], (n, 1)), lengths=lengths, diameters=np.full(n, 0.5),
                 shape="cylinder", container_radius=4.0, container_height=6.0, source="synthetic")
    vs = (0.1, 1 / 12, 1 / 12)
    vol = render_volume(t, voxel_size=vs)
    g = default_grid(t, vs)
    area = g.shape[1] * vs[1] * g.shape[2] * vs[2]
    zlo = g.origin[0] + np.arange(g.shape[0]) * vs[0]
    zhi = zlo + vs[0]
    bot, top = cs[:, 2] - lengths / 2, cs[:, 2] + lengths / 2
    overlap = np.clip(np.minimum(zhi[:, None], top) - np.maximum(zlo[:, None], bot), 0, None)
    expect = (math.pi * 0.25**2 * overlap).sum(axis=1) / (area * vs[0])
    got = vol.data.sum(axis=(1, 2), dtype=np.float64) * vs[1] * vs[2] / area
    assert np.max(np.abs(got - expect)) < 1e-3 * expect.max()


def test_periodic_box_wraps_rods():
    size = 4.0
    t = RodTable(centers=[[1.8, 0.0, 2.0], [0.0, 0.0, 0.1]], axes=[[1, 0, 0], [0.3, 0.2, 0.9]],
                 lengths=[2.0, 1.5], diameters=[0.5, 0.5], shape="spherocylinder",
                 container_radius=size / 2, container_height=size, source="simulation",
                 meta={"geometry": "periodic_box", "box_size": size})
    vs = 0.1
    vol = render_volume(t, voxel_size=vs)
    assert vol.shape == (40, 40, 40)
    assert vol.data.sum(dtype=np.float64) * vs**3 == pytest.approx(t.volumes().sum(), rel=3e-3)
    # the first rod crosses x = +2: part of it appears at the -x face
    assert vol.data[20, 20, 0] > 0.9


# ------------------------------------------------------------- labels
def test_labels_are_rod_containing_voxel_centre(rng):
    cs, us = rsa_vertical_and_flat(rng, 60, radius=3.0, height=5.0, length=2.5, diameter=0.8)
    t = RodTable(centers=cs, axes=us, lengths=np.full(len(cs), 2.5), diameters=np.full(len(cs), 0.8),
                 shape="cylinder", container_radius=3.0, container_height=5.0, source="synthetic")
    vs = 0.1
    vol, lab = render_volume(t, voxel_size=vs, labels=True)
    assert lab.dtype == np.uint16 and lab.shape == vol.shape
    g = default_grid(t, vs)
    pts = g.to_mm(np.indices(g.shape).reshape(3, -1).T)
    expect = np.zeros(len(pts), dtype=np.int64)
    for r in range(t.n):
        s = numpy_sdf(pts, t.centers[r], t.axes[r], t.lengths[r] / 2, 0.4, capsule=False)
        expect[s < 0] = r + 1
    assert np.array_equal(lab.reshape(-1), expect)
    # and labelled voxels carry material
    assert vol.data[lab > 0].min() > 0.2  # a centre just inside a rim corner: about 1/4


def test_units_are_converted_to_mm():
    mm = one_rod([0.1, 0.2, 5.0], [0.3, 0.5, 0.8], length=8.0, diameter=1.0)
    um = RodTable(centers=mm.centers * 1000, axes=mm.axes, lengths=mm.lengths * 1000,
                  diameters=mm.diameters * 1000, shape="cylinder", container_radius=5000.0,
                  container_height=10000.0, source="synthetic", units="um")
    a = render_volume(mm, voxel_size=0.25).data
    assert np.array_equal(render_volume(um, voxel_size=0.25).data, a)
    arbitrary = RodTable(centers=mm.centers, axes=mm.axes, lengths=mm.lengths, diameters=mm.diameters,
                         shape="cylinder", container_radius=5.0, container_height=10.0, source="simulation",
                         units="arbitrary")
    with pytest.warns(UserWarning, match="taken as mm"):
        assert np.array_equal(render_volume(arbitrary, voxel_size=0.25).data, a)


# ------------------------------------------------------------- bad input
def test_bad_input():
    t = one_rod([0.0, 0.0, 5.0], [0, 0, 1])
    with pytest.raises(InputError, match="voxel"):
        render_volume(t, voxel_size=0)
    with pytest.raises(InputError, match="voxel"):
        render_volume(t, voxel_size=(0.1, -0.1, 0.1))
    with pytest.raises(InputError, match="outside the volume"):
        render_volume(t, voxel_size=0.5, shape=(10, 10, 10))  # 5 mm tall volume, rod reaches 9 mm
    empty = t.subset(np.zeros(1, dtype=bool))
    with pytest.raises(InputError, match="no rods"):
        render_volume(empty, voxel_size=0.1)
    with pytest.raises(InputError, match="shape"):
        render_volume(t, voxel_size=0.1, shape=(0, 10, 10))
