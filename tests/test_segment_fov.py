"""Scans whose field of view does not hold the whole packing: a region of interest, rods cut by the
volume's faces, a container partly outside the view."""

from __future__ import annotations

import math

import numpy as np
import pytest

from xraypack.synth import render_ct
from xraypack.synth.grid import default_grid
from xraypack.synth.placement import deposit

R, D, VS = 4.0, 0.8, 0.1      # 8 voxels per diameter
H_CROP = 22                   # half side (voxels) of the interior crop: no wall in it
BOX = (-1.6, 1.4, -1.2, 1.8, 1.0, 3.0)


@pytest.fixture(scope="module")
def bed():
    """A deposited bed of alpha = 2 rods in a 1 mm wall, rendered; its true table; the axis voxel (y, x)."""
    table = deposit(alpha=2, diameter=D, radius=R, height=4.0, n=400, seed=2)
    vol = render_ct(table, voxel_size=VS, wall=1.0, air=0.1, blur=0.8, cnr=6, dtype="uint8", seed=5)
    origin = default_grid(table, VS, wall=1.0).origin
    return table, np.asarray(vol.data), (-origin[1] / VS, -origin[2] / VS)


def _inside(table, points):
    """Which points lie in any rod of `table` (flat cylinders), by their distance to each axis."""
    hit = np.zeros(len(points), bool)
    for c, u, L, d in zip(table.centers, table.axes, table.lengths, table.diameters):
        w = points - c
        s = w @ u
        hit |= (np.abs(s) <= 0.5 * L) & (np.linalg.norm(w - np.outer(s, u), axis=1) <= 0.5 * d)
    return hit


def _interior(bed):
    table, data, (cy, cx) = bed
    ny, nx = data.shape[1:]
    j, i = int(round(cy)), int(round(cx))
    return np.ascontiguousarray(data[:, j - H_CROP:j + H_CROP, i - H_CROP:i + H_CROP])


@pytest.fixture(scope="module")
def interior(bed):
    """The interior crop segmented with the box as the region of interest."""
    from xraypack.segment import segment_volume

    crop = _interior(bed)
    roi = "box:" + ",".join(map(str, BOX))
    return crop, segment_volume(crop, voxel_size=VS, rod_diameter=D, roi=roi)


def test_roi_box_gives_phi_of_the_box(bed, interior, tmp_path):
    from xraypack.analyse import analyse

    table = bed[0]
    crop, res = interior
    t = res.table
    assert t.meta["container"] == "not seen" and t.meta["roi"] == "box:" + ",".join(repr(v) for v in BOX)
    # the container: the upright cylinder about the axis holding the box
    assert t.container_radius == pytest.approx(math.hypot(1.6, 1.8), abs=1e-6)
    assert t.meta["container_radius_from"] == "region of interest (no wall seen)"
    a = analyse(t, n_boot=0)
    assert not a.layers and a.phi_inf == pytest.approx(a.phi) and a.bulk_margin == 0
    assert a.summary()["region_walls"] == "none" and not any("outside the container" in w for w in a.warnings)
    a.write(tmp_path / "profiles")   # the plots without any layer
    assert (tmp_path / "profiles" / "phi_wall.png").exists()
    # the truth: Monte Carlo points in the box against the true rods (sigma 0.0011)
    rng = np.random.default_rng(1)
    lo, hi = np.array(BOX[0::2]), np.array(BOX[1::2])
    phi_true = _inside(table, rng.uniform(lo, hi, size=(200_000, 3))).mean()
    assert abs(a.phi_inf - phi_true) < 0.01


def test_truncated_rods_are_no_longer_than_their_part_seen(bed, interior):
    from xraypack.compare import match_rods

    table = bed[0]
    crop, res = interior
    t = res.table
    z0, y0, x0 = (float(v) for v in t.meta["volume_origin"])
    lo = np.array([x0, y0, z0])
    hi = lo + VS * np.array(crop.shape[::-1])
    m = match_rods(table, t)
    cut = t.columns["edge"][m.found_index] == 1
    assert cut.sum() >= 8
    rng = np.random.default_rng(2)
    for i, j in zip(m.truth_index[cut], m.found_index[cut]):
        # the true rod's body inside the scanned box: its extent along the axis
        c, u, L, a = table.centers[i], table.axes[i], table.lengths[i], 0.5 * table.diameters[i]
        s = rng.uniform(-0.5 * L, 0.5 * L, 20_000)
        e1 = np.cross(u, [0.0, 0.0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        r, th = a * np.sqrt(rng.uniform(0, 1, s.size)), rng.uniform(0, 2 * np.pi, s.size)
        p = c + np.outer(s, u) + np.outer(r * np.cos(th), e1) + np.outer(r * np.sin(th), e2)
        seen = ((p > lo) & (p < hi)).all(axis=1)
        extent = s[seen].max() - s[seen].min()
        assert t.lengths[j] <= extent + VS, (t.lengths[j], extent)
        assert t.lengths[j] <= t.columns["length_geometric"][j] + 1e-12


def test_nominal_length_is_not_given_to_cut_rods(interior):
    from xraypack.segment.table import apply_nominal

    t = interior[1].table
    n = apply_nominal(t, diameter=D, length=2 * D)
    cut = t.columns["edge"] == 1
    assert cut.any() and (~cut).any()
    np.testing.assert_array_equal(n.lengths[cut], t.lengths[cut])
    assert np.all(n.lengths[~cut] == 2 * D)


def test_container_partly_outside_the_view(bed):
    from xraypack.analyse import analyse
    from xraypack.segment import segment_volume

    table, data, (cy, cx) = bed
    # the volume's x face 0.7 R from the axis: a quarter of the inner circle outside the view
    i0 = int(round(cx - 0.7 * R / VS))
    crop = np.ascontiguousarray(data[:, :, i0:])
    res = segment_volume(crop, voxel_size=VS, rod_diameter=D, grey_check=True)
    c = res.report["container"]
    assert c["wall_found"]
    # the grey-value check of the whole container cannot be made from part of it
    assert res.report["grey_check"] == {"skipped": "the container reaches beyond the scanned volume"}
    assert abs(c["radius"] - R) < 0.5 * VS
    assert math.hypot(c["center_y"] - cy * VS, c["center_x"] - (cx - i0) * VS) < 0.5 * VS
    # phi refers to the container's part in the view: the side layer is measured over the arc seen
    a = analyse(res.table, n_boot=0)
    assert a.window is not None and a.walls["side"] and "side" in a.layers
    assert a.window.volume([R], [0.0], [res.table.container_height])[0] < 0.95 * math.pi * R**2 * res.table.container_height


def test_a_cut_label_longer_than_a_rod_is_flagged_merged():
    from types import SimpleNamespace

    from xraypack.segment.container import Container
    from xraypack.segment.table import QUALITY_FLAGS, to_table

    L = 2.0
    geo = SimpleNamespace(center=np.array([[1.0, 1.0, 1.0]] * 3), axis=np.array([[0.0, 0.0, 1.0]] * 3),
                          length=np.array([2.0, 5.0, 5.0]), diameter=np.full(3, 0.5), n_voxels=np.full(3, 100),
                          fill=np.ones(3), residual=np.zeros(3), edge=np.array([True, True, False]),
                          material=None, material_length=None, bend=None, bend_dir=None)
    cont = Container(center=(1.0, 1.0), radius=3.0, floor=0.0)
    q = to_table(geo, cont, (0.1,) * 3, "cylinder", 4.0, {}, rod_length=L).columns["quality"]
    merged = (q & QUALITY_FLAGS["merged"]) > 0
    # only the label cut by a face and longer than 1.3 rods
    assert merged.tolist() == [False, True, False]


@pytest.mark.parametrize("roi,says", [("box:1,2,3", "6 numbers"), ("sphere:0,0,1", "is not box:"),
                                      ("box:1,0,-1,1,1,2", "empty"), ("cylinder:0,0,0,1,2", "empty"),
                                      ("box:0,1,0,1,nan,2", "not finite"),
                                      ("box:-9,9,-1,1,1,2", "beyond the scanned volume")])
def test_bad_roi_exits_2_and_writes_nothing(bed, tmp_path, capsys, roi, says):
    from xraypack.cli import main
    from xraypack.volume import write_volume

    path = tmp_path / "crop.tif"
    write_volume(path, _interior(bed)[:30], voxel_size=VS)
    out = tmp_path / "rods.csv"
    assert main(["segment", str(path), "-o", str(out), "--voxel-size", str(VS), "--rod-diameter", str(D),
                 "-q", f"--roi={roi}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "roi" in err and says in err, err
    assert not out.exists()
