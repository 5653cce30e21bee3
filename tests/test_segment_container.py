"""The container frame against the truth: wall and floor surfaces, thin walls, no wall, a tilted container."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from xraypack.segment.binarise import midpoint_threshold
from xraypack.segment.container import VERTICAL, find_container
from xraypack.segment.surfaces import refine_container
from xraypack.synth import render_ct
from xraypack.synth.ct import FULL_SCALE
from xraypack.synth.grid import default_grid
from xraypack.synth.placement import deposit

R, D = 4.0, 0.8


def _bed(n=220, seed=2):
    return deposit(alpha=2, diameter=D, radius=R, height=3.2, n=n, seed=seed)


def _frame(table, vs, **kw):
    """Rendered volume, the found-and-fitted container, and the true floor height (mm from the volume's bottom)."""
    wall = kw.pop("wall", 1.0)
    vol = render_ct(table, voxel_size=vs, wall=wall, air=0.1, dtype="uint8", seed=5, **kw)
    data = np.asarray(vol.data)
    thr = midpoint_threshold(data)
    c = find_container(data, (vs,) * 3, thr)
    c = refine_container(data, (vs,) * 3, c, threshold=thr, sigma_vox=kw.get("blur", 0.8))
    return c, -default_grid(table, vs, wall=wall).origin[0]


@pytest.mark.parametrize("blur,cnr,cupping", [(0.5, 8, 0.0), (1.5, 3, 0.15), (2.0, 5, 0.15)])
def test_wall_and_floor_within_a_quarter_voxel(blur, cnr, cupping):
    vs = D / 8  # 8 voxels per diameter
    table = _bed()
    c, floor = _frame(table, vs, blur=blur, cnr=cnr, cupping=cupping)
    assert c.wall_found and c.floor_found
    assert abs(c.radius - R) < 0.25 * vs
    assert abs(c.floor - floor) < 0.25 * vs
    # the axis in the middle of the volume, and the frame upright (a tilt within its error is none)
    origin = default_grid(table, vs, wall=1.0).origin
    assert math.hypot(c.center[0] + origin[1], c.center[1] + origin[2]) < 0.25 * vs
    assert c.axis == VERTICAL
    # the scatter of the single sector fits about the surfaces: recorded, below a voxel
    assert 0 < c.fits["wall_fit_residual"] < vs and 0 <= c.fits["floor_fit_residual"] < vs
    if cupping == 0:
        # the container's contrast as its faces' steps give it: the rendered one (material 1, air 0.1, uint8 at 150)
        contrast = (1.0 - 0.1) * FULL_SCALE["uint8"]
        assert c.fits["wall_contrast"] == pytest.approx(contrast, rel=0.02)
        assert c.fits["floor_contrast"] == pytest.approx(contrast, rel=0.02)


def test_thin_wall_is_found_and_fitted():
    # a wall 2.5 voxels thick (1.0 mm at 0.4 mm voxels in the sample's scale)
    vs = D / 8
    c, floor = _frame(_bed(), vs, wall=2.5 * vs, blur=0.8, cnr=5, cupping=0.15)
    assert c.wall_found and c.floor_found
    assert abs(c.radius - R) < 0.25 * vs
    assert abs(c.floor - floor) < 0.25 * vs


def test_no_wall_in_view_gives_no_invented_cylinder():
    # An interior crop: the floor in view, no wall.
    from xraypack.analyse.analysis import NO_SIDE_WALL, analyse
    from xraypack.segment import segment_volume

    vs = D / 8
    table = _bed()
    vol = render_ct(table, voxel_size=vs, wall=1.0, air=0.1, blur=0.8, cnr=6, dtype="uint8", seed=5)
    floor = -default_grid(table, vs, wall=1.0).origin[0]
    data = np.asarray(vol.data)
    ny, nx = data.shape[1:]
    h = int(0.55 * R / vs)  # a square well inside the wall
    crop = np.ascontiguousarray(data[:, ny // 2 - h:ny // 2 + h, nx // 2 - h:nx // 2 + h])
    res = segment_volume(crop, voxel_size=vs, rod_diameter=D, grey_check=True)
    t = res.table
    assert t.meta["container"] == "not seen"
    assert t.meta["container_radius_from"] == "field of view (no wall seen)"
    assert t.container_radius == pytest.approx(h * vs, abs=1e-9)  # the inscribed cylinder
    assert res.report["container"]["status"] == "not seen"
    c = res.report["container"]
    assert c["floor_found"] and abs(c["floor"] - floor) < 0.25 * vs
    assert res.report["grey_check"] == {"skipped": "no container wall seen"}
    a = analyse(t, n_boot=0)
    assert "side" not in a.layers and "nearest" not in a.layers and "bottom" in a.layers
    assert a.summary()["note"] == NO_SIDE_WALL


def _rotate(data, deg, cval):
    """`data` turned by `deg` about the x axis through its centre (trilinear), and the rotation (z, y, x)."""
    a = math.radians(deg)
    rot = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    c = (np.array(data.shape) - 1) / 2.0
    # output voxel o samples the input at rot^T (o - c) + c: the content turns by rot
    out = ndimage.affine_transform(data, rot.T, offset=c - rot.T @ c, order=1, cval=cval)
    return out, rot


@pytest.fixture(scope="module")
def tilted_scan():
    """A bed of rods in a container turned by 3 degrees in the scanner, and the untilted truth."""
    vs = D / 8
    table = deposit(alpha=3, diameter=D, radius=R, height=4.0, n=90, seed=3)
    vol = render_ct(table, voxel_size=vs, wall=1.0, margin=0.6, air=0.1, blur=0.8, cnr=8, dtype="float32", seed=5)
    data = np.pad(np.asarray(vol.data), ((0, 0), (8, 8), (8, 8)), constant_values=0.1)
    # the top slices lose part of the wall to the turn: left out
    return table, np.ascontiguousarray(_rotate(data, 3.0, 0.1)[0][:-6]), vs


def test_tilted_container_gives_rods_in_its_frame(tilted_scan):
    from xraypack.compare import match_rods
    from xraypack.frame import grid_meta, voxel_grid
    from xraypack.segment import segment_volume

    table, tilted, vs = tilted_scan
    res = segment_volume(tilted, voxel_size=vs, rod_diameter=D, rod_length=3 * D)
    t = res.table
    # (3.01 on an empty container; the rods against the wall leave a bias of about -0.15 degrees)
    assert float(t.meta["axis_tilt_deg"]) == pytest.approx(3.0, abs=0.2)
    assert t.container_radius == pytest.approx(R, abs=0.25 * vs)
    m = match_rods(table, t).summary(vs)
    assert m["recall"] == 1.0 and m["precision"] == 1.0
    # the frame is the untilted container's: centres to a fraction of a voxel, not 3 voxels off
    assert m["center_median"] < 0.5
    # and the axes are the container's, not the scanner's (3 degrees off)
    assert m["axis_median_deg"] < 1.0
    # the voxel grid carries the rotation: a rod's label centroid maps onto its centre
    grid = voxel_grid(res)
    assert grid.rotated
    k = int(np.argmax(t.columns["n_voxels"]))
    idx = np.argwhere(res.labels == t.columns["label"][k]).mean(axis=0)
    assert np.linalg.norm(grid.to_mm(idx) - t.centers[k]) < 0.5 * vs
    meta = grid_meta(grid)
    assert len(meta["volume_rotation"]) == 9
    back = voxel_grid(t.with_meta(**meta, voxel_size=vs))
    np.testing.assert_allclose(back.to_index(t.centers), grid.to_index(t.centers), atol=1e-9)


@pytest.mark.slow
def test_tilted_container_chunked_run_is_the_same(tilted_scan):
    from xraypack.segment import segment_volume

    table, tilted, vs = tilted_scan
    one = segment_volume(tilted, voxel_size=vs, rod_diameter=D, rod_length=3 * D).table
    ch = segment_volume(tilted, voxel_size=vs, rod_diameter=D, rod_length=3 * D, chunk_size=48).table
    assert ch.n == one.n and ch.meta["axis_tilt_deg"] == one.meta["axis_tilt_deg"]

    def rows(tab):
        return tab.centers[np.lexsort(tab.centers.T[::-1])]

    np.testing.assert_allclose(rows(ch), rows(one), atol=1e-9)


def test_rods_lying_on_the_floor_are_not_pulled_into_it():
    # The PSF spreads the floor and the wall into the interior; their blurred image is taken out
    # before binarising (segment/containerblur.py). Rods lying flat on the floor came out a third
    # of a voxel low (their labels took the blur-filled wedge under them).
    from xraypack.compare import match_rods
    from xraypack.rodtable import RodTable
    from xraypack.segment import segment_volume

    a, L, R = 1.6, 12.8, 12.0
    # three lying flat on the floor, two standing against the wall, one in the bulk above
    centres = [(0.0, -5.0, a), (0.0, 0.0, a), (0.0, 5.0, a)]
    axes = [(1.0, 0.0, 0.0)] * 3
    for phi in (0.3, 2.4):
        centres.append(((R - a) * math.cos(phi), (R - a) * math.sin(phi), 10.0))
        axes.append((0.0, 0.0, 1.0))
    centres.append((0.0, -2.0, 12.0))
    axes.append((1.0, 0.0, 0.0))
    n = len(centres)
    truth = RodTable(centers=np.array(centres), axes=np.array(axes), lengths=np.full(n, L), diameters=np.full(n, 2 * a),
                     shape="cylinder", container_radius=R, container_height=18.0, source="synthetic")
    vs = 2 * a / 8
    vol = render_ct(truth, voxel_size=vs, wall=1.6, blur=0.8, cnr=8.0, air=0.1, dtype="uint8", seed=3)
    res = segment_volume(vol, shape="cylinder")
    assert res.report["container_image"]["taken_out"]
    m = match_rods(truth, res.table)
    assert m.n_matched == n
    found = res.table.centers[m.found_index]
    on_floor = np.arange(3)
    dz = (found[on_floor, 2] - truth.centers[m.truth_index[on_floor], 2]) / vs
    assert np.abs(dz).max() < 0.2, dz   # without the container's image taken out: 0.34 to 0.79 voxel low


def _jammed_spheres():
    """sim.jam spheres (D 1 mm) in a container 6 diameters wide and 3 high: 97 of them."""
    import sim
    from xraypack.rodtable import RodTable

    t = sim.jam(1.0, 97, radius=3.0, height=3.0, seed=5).table
    s = 1.0 / float(np.median(t.diameters))
    return RodTable(centers=t.centers * s, axes=t.axes, lengths=t.lengths * s, diameters=t.diameters * s,
                    shape="spherocylinder", container_radius=t.container_radius * s,
                    container_height=t.container_height * s, source="synthetic", units="mm")


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_dense_spheres_in_a_small_container_do_not_hide_its_wall():
    """Spheres as wide as a slab of slices is thick fill most of its pixel columns.

    The wall ring is then looked for in thicker slabs, its inner edge from the
    dip the spheres leave against it; found, the spheres are all found too.
    """
    from xraypack.compare import match_rods
    from xraypack.segment import segment_volume

    truth = _jammed_spheres()
    vs = 0.125  # 8 voxels per diameter; a wall of 2.4 voxels
    vol = render_ct(truth, voxel_size=vs, wall=0.3, blur=0.8, cnr=6.0, air=0.1, dtype="uint8", seed=2)
    res = segment_volume(vol, voxel_size=vs, shape="spherocylinder")
    assert res.report["container"]["status"] == "wall"
    assert abs(res.table.container_radius - truth.container_radius) < 0.25 * vs
    s = match_rods(truth, res.table).summary(vs)
    assert s["recall"] == 1.0 and s["precision"] == 1.0, s


def test_spheres_sample_at_8_voxels_per_diameter_finds_its_wall():
    """The bundled spheres' table through a thick wall at 8 voxels per diameter (the sample has 12.8).

    Found, all of them; too small, and warned of (no voxel of the interior is pure air).
    """
    from xraypack.compare import match_rods
    from xraypack.rodtable import read_rod_table
    from xraypack.samples import DATA
    from xraypack.segment import segment_volume

    truth = read_rod_table(DATA / "spheres.csv")
    vs = float(np.median(truth.diameters)) / 8
    vol = render_ct(truth, voxel_size=vs, wall=1.5, blur=0.8, cnr=5.0, air=0.1, dtype="uint8", seed=1)
    res = segment_volume(vol, voxel_size=vs, shape=truth.shape)
    assert res.report["container"]["status"] == "wall"
    assert abs(res.table.container_radius - truth.container_radius) < 0.25 * vs
    s = match_rods(truth, res.table).summary(vs)
    assert s["recall"] >= 0.99 and s["precision"] >= 0.99, s
    # its pores are narrower than the blur: no pure air inside, the sizes come out small, and that is said
    assert np.median(res.table.diameters) < 0.95 * np.median(truth.diameters)
    assert res.report["binarise"]["material_ratio"] < 0.7
    assert any("do not hold the material" in w for w in res.report["warnings"])


@pytest.mark.parametrize("blur", [1.5, 2.0])
def test_container_faces_fitted_at_the_rods_width_recover_their_contrast_and_place(blur):
    """A wall and floor (2 mm, of the rod material: contrast 0.9 over air 0.1) rendered with exact partial volumes
    through a PSF of `blur` voxels, handed to the fit with the radius 0.3 voxel too large, the floor 0.2 voxel too
    low and the contrasts 8 % low (as the surface fits give them at a blur of 2 voxels): the contrasts come back
    within 2 % of 0.9, and the faces move by the errors made to within 0.05 voxel of the fit handed the true
    faces (whose own shifts, within 0.1 voxel, hold the wall's curvature); the rod inside, under its own image,
    is left out, and the image is the container's grey above the air."""
    from xraypack.rodtable import RodTable
    from xraypack.segment.container import ContainerMask
    from xraypack.segment.containerblur import fit_container_image
    from xraypack.segment.forward import rods_model
    from xraypack.synth.grid import default_grid

    vs, R, wall = 0.25, 10.0, 2.0
    truth = RodTable(centers=[[0.0, 0.0, 2.5]], axes=[[1.0, 0.0, 0.0]], lengths=[4.0], diameters=[2.0],
                     shape="cylinder", container_radius=R, container_height=4.0, source="synthetic")
    corner = np.asarray(default_grid(truth, vs, wall=wall).origin, dtype=float)   # table frame -> corner at 0
    raw = render_ct(truth, voxel_size=vs, wall=wall, blur=blur, cnr=20.0, air=0.1, dtype="float32",
                    seed=4).data.astype(np.float64)
    rods = rods_model(np.array([[2.5, 0.0, 0.0]]) - corner, np.array([[0.0, 0.0, 1.0]]), np.array([4.0]),
                      np.array([2.0]), shape=raw.shape, spacing=(vs,) * 3, capsule=False, sigma=blur)
    sigma = math.hypot(blur, math.sqrt(1 / 12)) * vs                 # the partial volumes add a voxel's box

    def fit(d_radius, d_floor):
        mask = ContainerMask("full", raw.shape, (vs,) * 3, floor=-corner[0] + d_floor * vs,
                             center=(-corner[1], -corner[2]), radius=R + d_radius * vs)
        return fit_container_image(raw, rods, mask, (slice(None),) * 3, sigma=sigma, wall=True, floor=True,
                                   levels=(0.83, 0.83))

    _, right = fit(0.0, 0.0)
    image, info = fit(0.3, -0.2)
    assert info["floor_fitted"] and info["wall_fitted"]
    assert info["air"] == pytest.approx(0.1, abs=0.005)
    assert abs(right["wall_shift_vox"]) < 0.1 and abs(right["floor_shift_vox"]) < 0.1
    assert info["wall_contrast"] == pytest.approx(0.9, rel=0.02)
    assert info["floor_contrast"] == pytest.approx(0.9, rel=0.02)
    assert info["wall_shift_vox"] - right["wall_shift_vox"] == pytest.approx(-0.3, abs=0.05)
    assert info["floor_shift_vox"] - right["floor_shift_vox"] == pytest.approx(0.2, abs=0.05)
    # at mid height, deep in the wall: its contrast; on the axis: none
    k = int(round((2.0 - corner[0]) / vs))
    j = int(round(-corner[1] / vs))
    i = int(round((R + 1.0 - corner[2]) / vs))
    assert image[k, j, i] == pytest.approx(info["wall_contrast"], rel=0.02)
    assert image[k, j, j] == pytest.approx(0.0, abs=1e-3)


def test_container_image_of_a_block_is_the_half_spaces_through_the_psf():
    """The container's blurred image over a block of a volume (a tilted axis, the block off the volume's corner) is
    0.5 erfc of each voxel centre's height above the floor plane and of its depth into the wall, in mm over
    sqrt(2) sigma, the wall's share weighted and less the floor's: within 1e-6 of that sum made with numpy."""
    from scipy import special

    from xraypack.segment.container import ContainerMask
    from xraypack.segment.containerblur import container_image

    u = np.array([0.96, 0.2, -0.195])
    u /= np.linalg.norm(u)
    mask = ContainerMask("full", (40, 50, 60), (0.3, 0.25, 0.25), floor=2.0, center=(6.1, 7.4), radius=5.0,
                         axis=tuple(u))
    box = (slice(3, 31), slice(5, 45), slice(10, 52))
    sigma, weight = 0.4, 1.3
    img = container_image(mask, box, sigma=sigma, wall=True, floor=True, wall_weight=weight)
    k, j, i = np.meshgrid(*(np.arange(b.start, b.stop) for b in box), indexing="ij")
    w = np.stack([(k + 0.5) * 0.3 - 2.0, (j + 0.5) * 0.25 - 6.1, (i + 0.5) * 0.25 - 7.4], axis=-1)
    t = w @ u
    d = np.linalg.norm(w - t[..., None] * u, axis=-1)
    s = 1.0 / (np.sqrt(2.0) * sigma)
    f = 0.5 * special.erfc(t * s)
    expected = f + weight * 0.5 * special.erfc((5.0 - d) * s) * (1.0 - f)
    assert img.shape == expected.shape
    assert np.abs(img - expected).max() < 1e-6
    assert expected.min() < 1e-3 and expected.max() > 1.0   # interior, floor and wall all in the block
