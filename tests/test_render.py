"""3D rendering: the glyph mesh (exact geometry) and rendered PNGs of known scenes.

Off-screen OpenGL is probed in a subprocess first (a missing libEGL or Mesa DRI
driver can kill the process); without it ``test_offscreen_rendering_works``
fails with the reason and the other rendering tests are skipped.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from xraypack import render
from xraypack.errors import InputError
from xraypack.rodtable import RodTable

pytestmark = pytest.mark.render


@pytest.fixture(scope="session")
def gl():
    ok, message = render.probe_rendering()
    if not ok:
        pytest.skip(f"off-screen rendering unavailable: {message}")
    return message


def test_offscreen_rendering_works():
    ok, message = render.probe_rendering()
    assert ok, message


def _table(centers, axes, *, lengths=12.0, diameters=2.0, shape="cylinder", radius=10.0,
           height=40.0, **kw):
    n = len(centers)
    return RodTable(centers=centers, axes=axes, lengths=np.broadcast_to(lengths, n),
                    diameters=np.broadcast_to(diameters, n), shape=shape, container_radius=radius,
                    container_height=height, source="synthetic", **kw)


def _random_table(rng, n, shape):
    lengths = rng.uniform(3, 9, n)
    diam = rng.uniform(0.5, 1.5, n) if shape == "cylinder" else rng.uniform(0.5, 1.0, n) * np.minimum(lengths, 1.5)
    return _table(rng.uniform(-5, 5, (n, 3)) + [0, 0, 20], rng.normal(size=(n, 3)), lengths=lengths,
                  diameters=diam, shape=shape)


# ------------------------------------------------------------ glyph mesh
@pytest.mark.parametrize("shape, res, per_rod", [
    ("cylinder", 16, 16 + 2),            # side quads + two flat caps
    ("cylinder", 5, 5 + 2),
    ("spherocylinder", 16, 16 * (1 + 2 * 3 + 2)),  # side + 4 rings - 1 of quads + a triangle fan, per cap
    ("spherocylinder", 8, 8 * (1 + 2 * 1 + 2)),
])
def test_glyph_mesh_cell_count(rng, shape, res, per_rod):
    table = _random_table(rng, 37, shape)
    mesh = render.rods_mesh(table, resolution=res)
    assert mesh.n_cells == 37 * per_rod
    assert np.array_equal(np.bincount(mesh.cell_data["rod"]), np.full(37, per_rod))


def test_cylinder_glyph_geometry_is_exact(rng):
    """Every point is on the rim of an end disc: radius a from the axis, at +-L/2."""
    table = _random_table(rng, 50, "cylinder")
    mesh = render.rods_mesh(table, resolution=12)
    pts = np.asarray(mesh.points, dtype=float).reshape(50, -1, 3)
    d = pts - table.centers[:, None]
    along = np.einsum("npk,nk->np", d, table.axes)
    radial = np.linalg.norm(d - along[..., None] * table.axes[:, None], axis=2)
    half = table.lengths[:, None] / 2
    a = table.diameters[:, None] / 2
    np.testing.assert_allclose(np.abs(along), np.broadcast_to(half, along.shape), atol=2e-5 * 40)
    np.testing.assert_allclose(radial, np.broadcast_to(a, radial.shape), rtol=1e-5, atol=1e-5)


def test_cylinder_mesh_volume_is_the_inscribed_prism():
    # A closed n-gon prism of circumradius a and length L has volume (n/2) a^2 sin(2 pi / n) L.
    table = _table([[0, 0, 20.0], [3, -2, 5.0]], [[1, 2, 3], [0, 0, 1]], lengths=[12.0, 7.0],
                   diameters=[2.0, 3.0])
    for n in (6, 32):
        mesh = render.rods_mesh(table, resolution=n).triangulate()
        expected = sum(n / 2 * (d / 2) ** 2 * np.sin(2 * np.pi / n) * L for d, L in ((2.0, 12.0), (3.0, 7.0)))
        assert mesh.volume == pytest.approx(expected, rel=1e-5)


def test_capsule_points_lie_at_radius_a_from_the_segment(rng):
    table = _random_table(rng, 40, "spherocylinder")
    mesh = render.rods_mesh(table, resolution=16)
    pts = np.asarray(mesh.points, dtype=float).reshape(40, -1, 3)
    h = table.segment_half_lengths()
    d = pts - table.centers[:, None]
    s = np.clip(np.einsum("npk,nk->np", d, table.axes), -h[:, None], h[:, None])
    dist = np.linalg.norm(d - s[..., None] * table.axes[:, None], axis=2)
    np.testing.assert_allclose(dist, np.broadcast_to(table.diameters[:, None] / 2, dist.shape),
                               rtol=1e-5, atol=1e-5)
    # the tips reach exactly L/2 along the axis (the caps are included in the length)
    along = np.einsum("npk,nk->np", d, table.axes)
    np.testing.assert_allclose(along.max(axis=1), table.lengths / 2, rtol=1e-5)
    np.testing.assert_allclose(along.min(axis=1), -table.lengths / 2, rtol=1e-5)


def test_capsule_mesh_volume_converges_to_spherocylinder_volume():
    table = _table([[0, 0, 20.0]], [[0.3, 0.1, 1]], lengths=[10.0], diameters=[2.0], shape="spherocylinder")
    mesh = render.rods_mesh(table, resolution=64).triangulate()
    assert mesh.volume == pytest.approx(table.volumes()[0], rel=5e-3)
    assert mesh.volume < table.volumes()[0]  # inscribed


def test_outward_normals(rng):
    """Point normals point away from the axis segment (outward)."""
    for shape in ("cylinder", "spherocylinder"):
        table = _random_table(rng, 10, shape)
        mesh = render.rods_mesh(table, resolution=12)
        pts = np.asarray(mesh.points, dtype=float).reshape(10, -1, 3)
        nrm = np.asarray(mesh.point_data["Normals"], dtype=float).reshape(10, -1, 3)
        out = pts - table.centers[:, None]
        np.testing.assert_allclose(np.linalg.norm(nrm, axis=2), 1.0, rtol=1e-5)
        assert np.all(np.einsum("npk,npk->np", nrm, out) > 0)
        # cell winding agrees with the normals (VTK's own cell normals)
        cn = mesh.compute_normals(cell_normals=True, point_normals=False, auto_orient_normals=False,
                                  consistent_normals=False, split_vertices=False)
        centres = np.asarray(cn.cell_centers().points, dtype=float)
        rod = cn.cell_data["rod"]
        outward = np.einsum("ck,ck->c", cn.cell_data["Normals"], centres - table.centers[rod])
        assert np.all(outward > 0)


def test_colors_per_rod():
    table = _table([[0, 0, 5.0], [1, 1, 30.0]], [[1, 0, 0], [0, 0.6, 0.8]])
    uz = render.rods_mesh(table, color_by="uz").cell_data["color"]
    p = len(uz) // 2
    np.testing.assert_allclose(uz[:p], 0.0)
    np.testing.assert_allclose(uz[p:], 0.8)
    rgb = render.rods_mesh(table, color_by="direction").cell_data["color"]
    assert rgb.shape == (2 * p, 3) and rgb.dtype == np.uint8
    assert tuple(rgb[0]) == (255, 0, 0) and tuple(rgb[-1]) == (0, 153, 204)
    z = render.rods_mesh(table, color_by="height").cell_data["color"]
    np.testing.assert_allclose(z[[0, -1]], [5.0, 30.0])
    lab = render.rods_mesh(table, color_by="label").cell_data["color"]
    assert tuple(lab[0]) != tuple(lab[-1])


def test_bad_options_raise_input_error(rng):
    table = _random_table(rng, 3, "cylinder")
    with pytest.raises(InputError, match="color_by"):
        render.rods_mesh(table, color_by="bogus")
    with pytest.raises(InputError, match="resolution"):
        render.rods_mesh(table, resolution=2)
    with pytest.raises(InputError, match="camera"):
        render.plot_rods(table, camera="fisheye")
    with pytest.raises(InputError, match="window_size"):
        render.plot_rods(table, window_size=(0, 10))


def test_empty_table_mesh():
    table = _table(np.zeros((0, 3)), np.zeros((0, 3)))
    mesh = render.rods_mesh(table)
    assert mesh.n_points == 0 and mesh.n_cells == 0


# -------------------------------------------------------- rendered scenes
def _project(plotter, points):
    """Pixel (row, col) of world points, from the camera's position, focus, up and view angle."""
    cam = plotter.camera
    w, h = plotter.window_size
    pos, focal = np.array(cam.position), np.array(cam.focal_point)
    fwd = (focal - pos) / np.linalg.norm(focal - pos)
    right = np.cross(fwd, cam.up)
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    d = np.asarray(points, dtype=float) - pos
    depth = d @ fwd
    t = np.tan(np.radians(cam.view_angle) / 2)
    ndc_x = (d @ right) / (depth * t * (w / h))
    ndc_y = (d @ up) / (depth * t)
    return (1 - ndc_y) / 2 * h, (ndc_x + 1) / 2 * w


# Three rods along x (red), y (green) and z (blue) when coloured by direction.
THREE = dict(centers=[[0.0, 6.0, 30.0], [-6.0, -2.0, 20.0], [6.0, -4.0, 20.0]],
             axes=[[1, 0, 0], [0, 1, 0], [0, 0, 1]])
CHANNEL = {0: "red", 1: "green", 2: "blue"}


def _dominant(img, row, col, channel, r=2):
    patch = img[int(row) - r:int(row) + r + 1, int(col) - r:int(col) + r + 1].astype(float)
    other = np.delete(patch, channel, axis=2).max(axis=2)
    return float(np.mean((patch[..., channel] > 1.5 * other + 20)))


@pytest.mark.parametrize("camera", ["side", "top", "oblique"])
def test_three_rods_appear_where_the_camera_puts_them(gl, camera):
    table = _table(**THREE)
    plotter = render.plot_rods(table, color_by="direction", camera=camera, container=False,
                               window_size=(400, 300))
    img = plotter.screenshot(None, return_img=True)
    assert img.shape == (300, 400, 3)
    # not blank: the corners are background, and there is enough of each colour
    assert np.all(img[:3, :3] == 255) and np.all(img[-3:, -3:] == 255)
    for k in range(3):
        row, col = _project(plotter, table.centers[k] + np.outer([-0.3, 0, 0.3], table.axes[k]) * 12)
        for rr, cc in zip(row, col):
            assert 5 < rr < 295 and 5 < cc < 395
            frac = _dominant(img, rr, cc, k)
            assert frac > 0.8, f"{camera}: rod along {'xyz'[k]} not {CHANNEL[k]} at pixel ({rr:.0f}, {cc:.0f})"
    # and nothing of a rod's colour far from where its rod is projected
    rows, cols = np.mgrid[0:300, 0:400]
    for k in range(3):
        seg = table.centers[k] + np.outer(np.linspace(-0.5, 0.5, 41), table.axes[k]) * 12
        pr, pc = _project(plotter, seg)
        near = np.min(np.hypot(rows[..., None] - pr, cols[..., None] - pc), axis=2)
        other = np.delete(img.astype(float), k, axis=2).max(axis=2)
        hit = img[..., k] > 1.5 * other + 20
        assert hit.sum() > 30
        assert near[hit].max() < 30, f"{camera}: {CHANNEL[k]} pixels {near[hit].max():.0f} px from the rod"
    plotter.close()


def _centroid(img, k):
    other = np.delete(img.astype(float), k, axis=2).max(axis=2)
    rows, cols = np.nonzero(img[..., k] > 1.5 * other + 20)
    return rows.mean(), cols.mean()


def test_camera_presets_look_the_documented_way(gl):
    """side: along +y with z up (x to the right); top: down -z with y up (x to the right)."""
    table = _table(**THREE)
    side = render.plot_rods(table, color_by="direction", camera="side", container=False, window_size=(400, 300))
    img = side.screenshot(None, return_img=True)
    (rx, cx), (ry, cy), (rz, cz) = (_centroid(img, k) for k in range(3))
    assert rx < min(ry, rz) - 40  # the x rod (z = 30) above the others (z = 20)
    assert cy < 200 < cz  # the y rod (x = -6) left of the middle, the z rod (x = +6) right
    assert abs(ry - rz) < 5  # both centred at z = 20
    top = render.plot_rods(table, color_by="direction", camera="top", container=False, window_size=(400, 300))
    img = top.screenshot(None, return_img=True)
    (rx, cx), (ry, cy), (rz, cz) = (_centroid(img, k) for k in range(3))
    assert rx < 150 < rz  # x rod at y = +6 in the upper half, z rod at y = -4 in the lower
    assert cy < 200 < cz and abs(cx - 200) < 5  # y rod at x = -6 left, z rod at x = +6 right, x rod centred
    side.close()
    top.close()


def test_cutaway_hides_rods_with_negative_y(gl):
    # rod 0 at y = +6 (kept), rods 1 and 2 at y < 0 (hidden)
    table = _table(**THREE)
    plotter = render.plot_rods(table, color_by="direction", camera="side", cutaway=True,
                               window_size=(400, 300))
    img = plotter.screenshot(None, return_img=True)
    for k in range(3):
        other = np.delete(img.astype(float), k, axis=2).max(axis=2)
        n_hit = int(np.sum(img[..., k] > 1.5 * other + 20))
        assert (n_hit > 100) if k == 0 else (n_hit == 0), (k, n_hit)
    plotter.close()


def test_container_is_drawn_translucent(gl):
    table = _table(**THREE)
    with_c = render.plot_rods(table, color_by="direction", camera="side", window_size=(400, 300))
    img = with_c.screenshot(None, return_img=True).astype(float)
    without = render.plot_rods(table, color_by="direction", camera="side", container=False,
                               window_size=(400, 300))
    img0 = without.screenshot(None, return_img=True).astype(float)
    # the tube spans x in [-10, 10] at mid height: tinted, not white, outside the rods
    row, col = _project(with_c, [[-9.0, 0.0, 38.0]])
    patch = img[int(row[0]) - 2:int(row[0]) + 3, int(col[0]) - 2:int(col[0]) + 3]
    assert np.all(patch < 253) and np.all(img0[int(row[0]), int(col[0])] == 255)
    # the rods still show through its front wall (translucent)
    r, c = _project(with_c, [THREE["centers"][2]])
    assert _dominant(img.astype(np.uint8), r[0], c[0], 2) > 0.8
    with_c.close()
    without.close()


def test_render_png_writes_the_file(gl, tmp_path):
    from PIL import Image

    table = _table(**THREE, shape="spherocylinder")
    out = render.render_png(table, tmp_path / "rods.png", window_size=(320, 240), color_by="height")
    with Image.open(out) as im:
        assert im.size == (320, 240)
        arr = np.asarray(im.convert("RGB"))
    assert (arr < 250).any(axis=2).mean() > 0.01
    with pytest.raises(InputError, match="png"):
        render.render_png(table, tmp_path / "rods.jpg")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rods.png"]


def test_cli_render(gl, tmp_path):
    from PIL import Image

    rods = tmp_path / "rods.csv"
    _table(**THREE).write(rods)
    out = tmp_path / "img.png"
    proc = subprocess.run([sys.executable, "-m", "xraypack", "render", str(rods), "-o", str(out),
                           "--size", "300,200", "--camera", "top", "--cutaway", "--color-by", "direction"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    with Image.open(out) as im:
        assert im.size == (300, 200)
    bad = subprocess.run([sys.executable, "-m", "xraypack", "render", str(rods), "-o", str(tmp_path / "b.png"),
                          "--size", "300"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--size" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "b.png").exists()


# ----------------------------------------------------------- label surfaces
def _two_blobs():
    labels = np.zeros((20, 24, 30), dtype=np.int32)
    zz, yy, xx = np.mgrid[:20, :24, :30]
    labels[(zz - 10) ** 2 + (yy - 12) ** 2 + (xx - 8) ** 2 < 25] = 3
    labels[(np.abs(zz - 10) < 4) & (np.abs(yy - 12) < 3) & (np.abs(xx - 21) < 6)] = 7
    return labels


def test_labels_mesh_sits_where_the_voxels_are():
    labels = _two_blobs()
    vs, origin = (0.5, 0.25, 0.2), (10.0, -3.0, -3.0)
    surf = render.labels_mesh(labels, vs, origin_mm=origin, smoothing=False)
    assert set(np.unique(surf.cell_data["label"])) == {3, 7}
    # box label 7: voxels z 7..13, y 10..14, x 16..26; without smoothing the staircase
    # surface runs through the midpoints between voxel centres, i.e. the voxel faces.
    box = surf.extract_cells(np.flatnonzero(surf.cell_data["label"] == 7))
    xmin, xmax, ymin, ymax, zmin, zmax = box.bounds
    k0, k1, j0, j1, i0, i1 = 7, 14, 10, 15, 16, 27  # voxel index ranges (upper exclusive)
    expected = (origin[2] + i0 * vs[2], origin[2] + i1 * vs[2], origin[1] + j0 * vs[1],
                origin[1] + j1 * vs[1], origin[0] + k0 * vs[0], origin[0] + k1 * vs[0])
    np.testing.assert_allclose((xmin, xmax, ymin, ymax, zmin, zmax), expected, atol=1e-6)


def test_labels_mesh_region_and_errors():
    labels = _two_blobs()
    surf = render.labels_mesh(labels, 1.0, region_mm=((0, 20), (0, 24), (15, 30)))
    assert set(np.unique(surf.cell_data["label"])) == {7}
    with pytest.raises(InputError, match="labels"):
        render.labels_mesh(labels[0], 1.0)
    with pytest.raises(InputError, match="region_mm"):
        render.labels_mesh(labels, 1.0, region_mm=((100, 200), (0, 1), (0, 1)))
    with pytest.raises(InputError, match="voxel"):
        render.labels_mesh(labels, -1.0)


def test_render_labels_png(gl, tmp_path):
    from PIL import Image

    out = render.render_labels_png(_two_blobs(), 0.5, tmp_path / "labels.png", window_size=(200, 160))
    with Image.open(out) as im:
        arr = np.asarray(im.convert("RGB"))
    assert arr.shape == (160, 200, 3) and (arr < 250).any(axis=2).mean() > 0.05


def test_periodic_box_is_drawn_as_its_box(gl):
    # a periodic box [-S/2, S/2]^2 x [0, S] (the simulator's frame), S = 20
    table = _table([[0.0, 0.0, 10.0]], [[0, 0, 1]], lengths=6.0, diameters=1.0, shape="spherocylinder",
                   radius=10.0, height=20.0, meta={"geometry": "periodic_box", "box_size": 20.0})
    plotter = render.plot_rods(table, camera="top", color_by="direction", window_size=(300, 300))
    img = plotter.screenshot(None, return_img=True)
    # looking down: the box top face covers |x|, |y| < 10; outside it the background
    (r_in,), (c_in,) = _project(plotter, [[-8.0, 8.0, 20.0]])
    (r_out,), (c_out,) = _project(plotter, [[-12.0, 12.0, 20.0]])
    assert np.all(img[int(r_in), int(c_in)] < 253) and np.all(img[int(r_out), int(c_out)] == 255)
    r, c = _project(plotter, [[0.0, 0.0, 13.0]])
    assert _dominant(img, r[0], c[0], 2) > 0.8  # the vertical rod seen end on, through the box top
    plotter.close()


# No EGL vendor library: what a machine without libegl1 / Mesa looks like to VTK (it segfaults).
BROKEN_GL = {"__EGL_VENDOR_LIBRARY_DIRS": "/nonexistent", "LIBGL_DRIVERS_PATH": "/nonexistent"}


def test_probe_reports_a_crashing_render_without_crashing():
    ok, message = render.probe_rendering(env=BROKEN_GL)
    assert not ok
    assert "libegl1" in message and "libgl1-mesa-dri" in message and "\n" not in message
    assert render.probe_rendering()[0] == render.probe_rendering(refresh=True)[0]  # cache unaffected


def test_cli_render_without_gl_exits_3_with_one_line(tmp_path):
    rods = tmp_path / "rods.csv"
    _table(**THREE).write(rods)
    out = tmp_path / "img.png"
    import os

    proc = subprocess.run([sys.executable, "-m", "xraypack", "render", str(rods), "-o", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120, env={**os.environ, **BROKEN_GL})
    assert proc.returncode == 3, proc.stderr
    assert proc.stderr.count("\n") == 1 and "libegl1" in proc.stderr
    assert not out.exists()


def test_show_without_display_is_an_input_error(tmp_path):
    import os

    rods = tmp_path / "rods.csv"
    _table(**THREE).write(rods)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run([sys.executable, "-m", "xraypack", "render", str(rods), "--show"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 2 and "display" in proc.stderr and proc.stderr.count("\n") == 1


def test_rods_mesh_file_carries_each_rods_data(tmp_path):
    # Written without OpenGL; read back, every cell names its rod and that rod's numbers.
    import subprocess
    import sys

    import pyvista as pv

    from conftest import ROOT
    from xraypack.render import save_rods_mesh

    t = RodTable(centers=[[0, 0, 2.0], [1.5, 0, 3.0], [-1.5, 0.5, 1.0]], axes=[[0, 0, 1], [1, 0, 0], [0, 0.6, 0.8]],
                 lengths=[2.0, 3.0, 1.0], diameters=[0.4, 0.5, 0.3], shape="cylinder", container_radius=3.0,
                 container_height=5.0, source="synthetic", columns={"quality": np.array([0, 2, 16])})
    for suffix in (".vtp", ".vtk"):
        path = save_rods_mesh(t, tmp_path / f"rods{suffix}", resolution=8)
        m = pv.read(path)
        rod = np.asarray(m.cell_data["rod"])
        assert sorted(set(rod)) == [0, 1, 2] and m.n_cells == 3 * int(m.field_data["cells_per_rod"][0])
        for name, values in (("length", t.lengths), ("diameter", t.diameters), ("quality", [0, 2, 16]),
                             ("id", t.ids)):
            np.testing.assert_array_equal(np.asarray(m.cell_data[name]), np.asarray(values)[rod])
        np.testing.assert_allclose(np.asarray(m.cell_data["axis"]), t.axes[rod])
        # the vertical rod 0 spans z = 1 .. 3 and the horizontal rod 1 x = 0 .. 3
        pts = np.asarray(m.points)
        z = pts[np.isin(np.arange(m.n_points), m.extract_cells(np.flatnonzero(rod == 0))["vtkOriginalPointIds"]), 2]
        assert z.min() == pytest.approx(1.0, abs=1e-5) and z.max() == pytest.approx(3.0, abs=1e-5)
    t.write(tmp_path / "t.csv")
    r = subprocess.run([sys.executable, "-m", "xraypack", "render", str(tmp_path / "t.csv"), "-o",
                        str(tmp_path / "cli.vtp")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert pv.read(tmp_path / "cli.vtp").n_cells > 0
    bad = subprocess.run([sys.executable, "-m", "xraypack", "render", str(tmp_path / "t.csv"), "-o",
                          str(tmp_path / "rods.obj")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "rods.obj" in bad.stderr and not (tmp_path / "rods.obj").exists()


# ------------------------------------------------------------ hostile sizes and coordinates
@pytest.mark.parametrize("shape", ["cylinder", "spherocylinder"])
@pytest.mark.parametrize("res", [3, 8, 13, 64])
def test_glyph_size_is_that_of_the_template(shape, res):
    tpl = render.glyph_template(shape, res)
    assert render.glyph_size(shape, res) == (len(tpl["points"]), len(tpl["faces"]))


def test_a_mesh_larger_than_the_memory_limit_is_refused_before_it_is_built(rng):
    table = _random_table(rng, 196, "cylinder")
    with pytest.raises(InputError, match="resolution: at most 4096 points"):
        render.rods_mesh(table, resolution=100000)
    # 196 rods x 4096 points around: 4 x 4096 points and 7 x 4096 + 2 entries per rod, at 150 and 70 bytes
    with pytest.raises(InputError, match=r"mesh of 196 rods at 4096 points around: needs about 834\.6 MiB .*"
                                         r"--max-memory of 500\.0 MiB; lower --resolution"):
        render.rods_mesh(table, resolution=4096, max_memory=500 * 2**20)


def test_cli_resolution_100000_is_one_line_before_anything_is_drawn(tmp_path):
    out = tmp_path / "a.png"
    r = subprocess.run([sys.executable, "-m", "xraypack", "render", str(ROOT / "xraypack/data/alpha4.csv"),
                        "-o", str(out), "--resolution", "100000"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "at most 4096" in r.stderr, r.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_rod_beyond_float32_is_refused_for_a_mesh(rng, tmp_path):
    table = _table([[1e300, 0, 5], [0, 0, 20]], [[0, 0, 1], [1, 0, 0]])
    with pytest.raises(InputError, match=r"1 rod\(s\) lie beyond the float32 range .*id 0 at x, y, z = 1e\+300"):
        render.save_rods_mesh(table, tmp_path / "r.vtp")
    assert list(tmp_path.iterdir()) == []


def test_a_rod_at_1e300_does_not_blank_the_picture(gl, rng, tmp_path):
    """The picture is that of the table without the far rod, with a warning naming it."""
    from PIL import Image

    good = _random_table(rng, 30, "cylinder")
    bad = RodTable(centers=np.vstack([good.centers, [[1e300, 0, 5]]]), axes=np.vstack([good.axes, [[0, 0, 1]]]),
                   lengths=np.append(good.lengths, 12.0), diameters=np.append(good.diameters, 2.0),
                   shape="cylinder", container_radius=10.0, container_height=40.0, source="synthetic")
    with pytest.warns(UserWarning, match=r"1 of 31 rods lie more than 10 container sizes .* id 30 at x, y, z = 1e\+300"):
        render.render_png(bad, tmp_path / "bad.png", window_size=(200, 200), color_by="none")
    render.render_png(good, tmp_path / "good.png", window_size=(200, 200), color_by="none")
    a = np.asarray(Image.open(tmp_path / "bad.png"), dtype=int)
    b = np.asarray(Image.open(tmp_path / "good.png"), dtype=int)
    rods = (np.abs(b - b[0, 0]).sum(axis=2) > 30).mean()  # pixels that are not background
    assert rods > 0.05 and np.abs(a - b).max() <= 2
