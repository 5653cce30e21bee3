"""Stages of the scan pipeline, each against an exact or independent truth."""

import numpy as np
import pytest
from scipy import ndimage

from xraypack.rodtable import RodTable
from xraypack.segment import apply_top_cut, rod_tops
from xraypack.segment.binarise import binarise, measure_noise
from xraypack.segment.container import find_container, fit_circle
from xraypack.segment.flood import flood
from xraypack.segment.geometry import label_moments, length_from_variance, rod_geometry
from xraypack.synth import render_volume


def _rods(centers, axes, L, D, shape="cylinder", R=20.0, H=20.0):
    n = len(centers)
    return RodTable(centers=centers, axes=axes, lengths=np.full(n, L), diameters=np.full(n, D), shape=shape,
                    container_radius=R, container_height=H, source="synthetic")


def test_label_moments_of_boxes_are_exact():
    lab = np.zeros((10, 12, 14), np.int32)
    lab[1:4, 2:10, 3:5] = 1
    lab[6:9, 0:2, 7:14] = 2
    m = label_moments(lab, spacing=(0.5, 1.0, 2.0))
    assert np.allclose(m.count, [3 * 8 * 2, 3 * 2 * 7])
    # centre of box 1: z (1..4) -> 2.5 voxels * 0.5, y 6, x 4 * 2
    assert np.allclose(m.centroid[0], [1.25, 6.0, 8.0])
    # variance of n equally spaced points with step h: h^2 (n^2 - 1) / 12
    assert np.isclose(m.cov[0, 1, 1], (8**2 - 1) / 12)
    assert np.isclose(m.cov[1, 2, 2], 4 * (7**2 - 1) / 12)
    assert np.allclose(m.cov[:, 0, 1], 0)


def test_length_from_variance_inverts_the_solid_moments(rng):
    # Axial variance of finely sampled solids of known length.
    for shape, L, a in (("cylinder", 9.0, 0.7), ("spherocylinder", 9.0, 0.7), ("spherocylinder", 2.0, 1.0)):
        pts = rng.uniform(-L / 2, L / 2, (400_000, 3)) * [1, 2 * a / L, 2 * a / L]
        r2 = pts[:, 1] ** 2 + pts[:, 2] ** 2
        if shape == "cylinder":
            keep = r2 <= a * a
        else:
            s = np.clip(pts[:, 0], -(L / 2 - a), L / 2 - a)
            keep = (pts[:, 0] - s) ** 2 + r2 <= a * a
        var = pts[keep, 0].var()
        assert length_from_variance(var, a, shape) == pytest.approx(L, rel=2e-3)


@pytest.mark.parametrize("shape", ["cylinder", "spherocylinder"])
def test_rod_geometry_of_rendered_rods(shape, rng):
    # Three rods at awkward angles, partial-volume rendered and thresholded at one half.
    u = rng.normal(size=(3, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    t = _rods([[-4.5, -2, 6], [4.5, 1.0, 6.5], [0.0, 5.0, 7]], u, 6.0, 1.6, shape=shape, R=10, H=14)
    vol, truth_lab = render_volume(t, voxel_size=0.1, shape=(140, 200, 200), origin=(0, -10, -10), labels=True)
    lab = np.where(vol.data > 0.5, truth_lab, 0)
    g = rod_geometry(lab, 3, spacing=(0.1,) * 3, shape=shape)
    centers = g.center[:, ::-1] + [-10, -10, 0]
    assert np.abs(centers - t.centers).max() < 0.01  # 0.1 voxel
    ang = np.degrees(np.arccos(np.minimum(np.abs(np.sum(g.axis[:, ::-1] * t.axes, 1)), 1)))
    assert ang.max() < 0.2
    assert np.allclose(g.length, 6.0, rtol=0.01)
    assert np.allclose(g.diameter, 1.6, rtol=0.015)
    assert np.allclose(g.fill, 1.0, atol=0.03)
    assert not g.edge.any()


def test_flood_equals_scikit_image_watershed(rng):
    from skimage.segmentation import watershed

    img = ndimage.gaussian_filter(rng.random((40, 40, 40)), 3)
    mask = img > np.percentile(img, 40)
    dist = ndimage.distance_transform_edt(mask).astype(np.float32)
    markers, _ = ndimage.label(dist > 0.7 * dist.max() * 0.5, structure=ndimage.generate_binary_structure(3, 1))
    ours = flood(markers, mask, dist, levels=4096)
    ref = watershed(-dist, markers, mask=mask, connectivity=1)
    assert np.array_equal(ours > 0, ref > 0)
    assert (ours == ref).mean() > 0.995  # only ties may be broken differently


def test_noise_measurement_and_denoise_decision(rng):
    t = _rods([[0, 0, 4.0]], [[1, 0, 0.2]], 8.0, 2.0, R=6, H=8)
    frac = render_volume(t, voxel_size=0.1, shape=(80, 60, 120), origin=(0, -3, -6)).data
    clean = ndimage.gaussian_filter(frac, 1.5) * 1000 + 200
    noisy = clean + rng.normal(0, 250, clean.shape)  # CNR 4
    est = measure_noise(noisy)
    assert est.sigma == pytest.approx(250, rel=0.08)
    _, rep = binarise(noisy)
    assert rep.denoise_sigma > 0 and "denoised" in rep.decision
    b_clean, rep_clean = binarise(clean)
    assert rep_clean.denoise_sigma == 0 and rep_clean.decision.startswith("not denoised")
    # the midpoint threshold is half way between air (200) and rod (1200)
    assert rep_clean.threshold == pytest.approx(700, abs=20)
    # so the volume matches the rendering up to the blur's rounding of the rod (-3 %)
    assert b_clean.sum() == pytest.approx(frac.sum(), rel=0.05)


def test_circle_fit_exact():
    th = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    cy, cx, r, rms = fit_circle(3 + 7 * np.sin(th), -2 + 7 * np.cos(th))
    assert (cy, cx, r) == pytest.approx((3, -2, 7)) and rms < 1e-9


def test_container_wall_and_floor_found():
    # An acrylic tube (inner radius 4.3 mm, wall 0.6 mm) on a 1.0 mm floor, axis off centre, rods inside.
    vs = 0.1
    nz, ny, nx = 120, 110, 110
    cy, cx, R, floor = 5.6, 5.3, 4.3, 1.0
    sub = 4
    yy = (np.arange(ny * sub) + 0.5) / sub * vs - cy
    xx = (np.arange(nx * sub) + 0.5) / sub * vs - cx
    r = np.hypot(yy[:, None], xx[None])
    ring = ((r >= R) & (r <= R + 0.6)).reshape(ny, sub, nx, sub).mean(axis=(1, 3))
    disk = (r < R + 0.6).reshape(ny, sub, nx, sub).mean(axis=(1, 3))
    z = (np.arange(nz) + 0.5) * vs
    vol = np.where((z < floor)[:, None, None], disk[None], ring[None]).astype(np.float32)
    t = _rods([[0, 0, 2.0], [1.5, -1.0, 4.5]], [[1, 0, 0.1], [0, 1, 0.3]], 5.0, 1.0, R=R, H=10)
    rods = render_volume(t.with_meta(), voxel_size=vs, shape=(nz, ny, nx),
                         origin=(-floor, -cy, -cx)).data
    vol = ndimage.gaussian_filter(np.maximum(vol, rods), 1.0)
    c = find_container(vol, (vs,) * 3, 0.5)
    assert c.wall_found and c.floor_found
    assert c.radius == pytest.approx(R, abs=0.05)
    assert c.center == pytest.approx((cy, cx), abs=0.05)
    assert c.floor == pytest.approx(floor, abs=0.05)
    assert c.residual < 0.05 and c.tilt < 0.5


def test_top_cut_is_exact_for_shape_and_tilt(rng):
    n = 200
    u = rng.normal(size=(n, 3))
    for shape in ("cylinder", "spherocylinder"):
        t = _rods(rng.uniform(-5, 5, (n, 3)) + [0, 0, 10], u, 4.0, 1.0, shape=shape)
        # Independent: the highest of many points on the rod's surface.
        h = t.segment_half_lengths()[:, None, None]
        s = np.linspace(-1, 1, 201)[None, :, None] * h
        phi = np.linspace(0, 2 * np.pi, 721)[None, None, :]
        ax = t.axes
        e1 = np.cross(ax, [0.0, 0.0, 1.0])
        e1 /= np.linalg.norm(e1, axis=1)[:, None]
        e2 = np.cross(ax, e1)
        if shape == "cylinder":
            zmax = (t.centers[:, 2, None, None] + s * ax[:, 2, None, None]
                    + 0.5 * (np.cos(phi) * e1[:, 2, None, None] + np.sin(phi) * e2[:, 2, None, None])).max(axis=(1, 2))
        else:
            zmax = (t.centers[:, 2, None] + s[:, :, 0] * ax[:, 2, None]).max(axis=1) + 0.5
        assert np.allclose(rod_tops(t), zmax, atol=1e-4)
        cut = apply_top_cut(t, 11.0)
        assert cut.n == int((zmax <= 11.0).sum()) and cut.container_height == 11.0
        assert cut.meta["top_cut"] == 11.0


def test_rod_length_only_from_cores_whose_two_ends_are_seen():
    from xraypack.segment.geometry import label_sums
    from xraypack.segment.survey import ends_seen, length_seen

    a = 2.5 / 0.4   # core radius 2.5 voxels: ridge radius a with the core at 0.6 a
    lab = np.zeros((60, 40, 40), np.int32)
    for k, (y, x) in enumerate([(8, 8), (8, 30), (30, 8), (30, 30)]):   # whole cores, 20 voxels long
        lab[20:40, y - 1:y + 2, x - 1:x + 2] = k + 1
    for k, y in enumerate((8, 19, 30)):                                 # cut by the bottom face, 12 long
        lab[0:12, y - 1:y + 2, 18:21] = 5 + k
    sums = label_sums(lab, 7)
    seen = ends_seen(sums, a, (1.0, 1.0, 1.0), lab.shape)
    assert seen.tolist() == [True] * 4 + [False] * 3
    L, why = length_seen(sums, seen, a, 1.0)
    assert why is None and L == pytest.approx(20.0 + 2 * 0.6 * a, abs=0.5)   # the core's moment length + its ends
    # cut cores three times longer than the whole ones: these are pieces, the rods are longer than the view
    lab[0:58, :, 18:21] = np.where(lab[0:58, :, 18:21] > 4, 0, lab[0:58, :, 18:21])
    for k, y in enumerate((8, 19, 30)):
        lab[0:58, y - 1:y + 2, 18:21] = 5 + k
    sums = label_sums(lab, 7)
    L, why = length_seen(sums, ends_seen(sums, a, (1.0, 1.0, 1.0), lab.shape), a, 1.0)
    assert L == np.inf and why.startswith("no rod end seen: 3 of the 3 rod cores cut by the faces")
    L, why = length_seen(sums, np.zeros(7, bool), a, 1.0)
    assert L == np.inf and why == "no rod end seen: each of the 7 rod cores is cut by a face of the volume"
