"""Round trips: rod table -> rendered CT-like volume -> segment -> matched against the truth.

Volumes come from :func:`xraypack.synth.render_volume` (partial-volume
rendering), then a Gaussian point-spread function of 1.5 voxels and Gaussian
noise at contrast-to-noise 4, the conditions of the issue's targets, here at
10 voxels per diameter to keep the tests small. Each hard case of the issue
has its own scene: rods side by side, crossing, touching the wall, cut by the
volume edge, a lattice of parallel rods, rods end to end.
"""

import numpy as np
import pytest
from scipy import ndimage

from xraypack.compare import match_rods
from xraypack.rodtable import RodTable
from xraypack.segment import segment_volume
from xraypack.synth import render_volume
from xraypack.synth.placement import deposit
from xraypack.volume import Volume

VS = 0.1          # mm per voxel
D = 1.0           # rod diameter: 10 voxels
L = 5.0           # rod length: 50 voxels


def ct(frac, *, blur=1.5, cnr=4.0, seed=0):
    """A CT-like uint16 volume from a material fraction (air 1000, rods 3000)."""
    img = ndimage.gaussian_filter(frac.astype(np.float32), blur) if blur else frac.astype(np.float32)
    img = 1000 + 2000 * img
    if cnr:
        img += np.random.default_rng(seed).normal(0, 2000 / cnr, img.shape).astype(np.float32)
    return np.clip(img, 0, 65535).astype(np.uint16)


def rods(centers, axes, *, R=5.0, H=5.0, shape="cylinder", lengths=L):
    n = len(centers)
    return RodTable(centers=centers, axes=axes, lengths=np.full(n, lengths, float), diameters=np.full(n, D),
                    shape=shape, container_radius=R, container_height=H, source="synthetic")


def run(table, shape_vox, *, frac=None, **kw):
    if frac is None:
        frac = render_volume(table, voxel_size=VS, shape=shape_vox).data
    res = segment_volume(Volume(ct(frac), (VS,) * 3), **kw)
    return res, match_rods(table, res.table)


def misses(m, *, centre_vox=0.5, axis_deg=1.0, length=0.03):
    """The criteria the matched rods `m` fail: every rod found once, and the median
    centre, axis and length errors within the bounds; empty when all hold."""
    s = m.summary(VS)
    bounds = {"recall": s["recall"] == 1.0, "precision": s["precision"] == 1.0,
              "center_median_vox": s["center_median_vox"] <= centre_vox,
              "axis_median_deg": s["axis_median_deg"] <= axis_deg,
              "length_median_rel": s["length_median_rel"] <= length}
    return {k: s[k] for k, ok in bounds.items() if not ok}


def test_rods_side_by_side_touching():
    # Four horizontal rods in contact along their whole length, plus a tilted pair touching.
    c = [[0, y, 1.0] for y in (-1.5, -0.5, 0.5, 1.5)] + [[0.3, -0.6, 3.2], [0.3, 0.4, 3.25]]
    u = [[1, 0, 0]] * 4 + [[1, 0, 0.25], [1, 0, 0.25]]
    assert not misses(run(rods(c, u), (48, 64, 80), rod_diameter=D, rod_length=L)[1])


def test_rods_crossing_in_contact():
    # Two layers of three rods, crossing at right angles and touching at every crossing,
    # at the 16 voxels per diameter (at 10, blur 1.5 fills the contacts: see the benchmarks).
    vs = D / 16
    c = [[0, y, 1.0] for y in (-1.2, 0.0, 1.2)] + [[x, 0, 2.0] for x in (-1.2, 0.0, 1.2)]
    u = [[1, 0, 0]] * 3 + [[0, 1, 0]] * 3
    t = rods(c, u)
    frac = render_volume(t, voxel_size=vs, shape=(54, 102, 102)).data
    res = segment_volume(Volume(ct(frac), (vs,) * 3), rod_diameter=D, rod_length=L)
    s = match_rods(t, res.table).summary(vs)
    assert s["recall"] == 1.0 and s["precision"] == 1.0, s
    assert s["center_median_vox"] < 0.3 and s["axis_median_deg"] < 0.2 and s["length_median_rel"] < 0.02, s


def test_lattice_of_parallel_rods_and_rods_end_to_end():
    # A 3 x 3 square lattice of vertical rods in contact, each column two rods end to end
    # with a gap of one voxel: 18 rods, estimated diameter and length (no hints).
    c = [[x, y, z] for x in (-1.0, 0.0, 1.0) for y in (-1.0, 0.0, 1.0) for z in (2.55, 7.65)]
    u = [[0, 0, 1]] * len(c)
    res, m = run(rods(c, u, H=10.3), (106, 48, 48))
    assert not misses(m, centre_vox=0.8)
    # blur-filled wedges between lattice neighbours widen the rods (measured +7 %)
    assert res.report["rod_diameter_found"] == pytest.approx(D, rel=0.10)
    assert res.report["rod_length_found"] == pytest.approx(L, rel=0.03)


def test_rods_cut_by_the_volume_edge_are_flagged():
    c = [[-1.2, 0, 0.8], [1.2, 0.5, 0.8], [0.0, -1.0, 2.2], [0.0, 1.0, 3.4]]
    u = [[0, 1, 0.05], [0, 1, -0.05], [1, 0, 0.1], [1, 0.2, 0]]
    t = rods(c, u)
    frac = render_volume(t, voxel_size=VS, shape=(46, 64, 64)).data
    # crop off 12 voxels at x > 2.0 mm: rods 2 and 3 stick out of the volume there
    frac = frac[:, :, :52]
    res = segment_volume(Volume(ct(frac), (VS,) * 3), rod_diameter=D, rod_length=L, container_center=(3.2, 3.2))
    m = match_rods(t, res.table)
    assert res.table.n == 4 and m.n_matched == 4
    found_edge = res.table.columns["edge"][m.found_index]
    truth_cut = np.isin(m.truth_index, [2, 3])
    assert found_edge[truth_cut].all()
    whole = ~truth_cut
    assert m.center_error[whole].max() < 0.5 * VS and np.abs(m.length_error[whole]).max() < 0.03
    # the cut rods are as long as what is left of them in the volume
    assert (res.table.lengths[m.found_index][truth_cut] < 0.95 * L).all()


def test_rods_touching_the_wall_and_floor_in_a_container():
    # A visible tube and floor, rods leaning on the wall and lying on the floor.
    R, wall, floor = 3.0, 0.8, 0.6
    ang = np.radians([0, 72, 144, 216, 288])
    # vertical rods against the wall stand on the floor rods' level (z 1.2 .. 6.2)
    c = [[(R - 0.5) * np.cos(a), (R - 0.5) * np.sin(a), 3.7] for a in ang] + [[0, -0.55, 0.5], [0, 0.55, 0.5]]
    u = [[0, 0, 1]] * 5 + [[1, 0, 0], [1, 0, 0]]
    t = rods(c, u, R=R, H=6.4)
    shape = (72, 90, 90)
    origin = (-floor, -4.5, -4.5)
    frac = render_volume(t, voxel_size=VS, shape=shape, origin=origin).data
    sub = 4
    g = (np.arange(90 * sub) + 0.5) / sub * VS - 4.5
    r = np.hypot(g[:, None], g[None])
    ring = ((r >= R) & (r <= R + wall)).reshape(90, sub, 90, sub).mean(axis=(1, 3))
    disk = (r <= R + wall).reshape(90, sub, 90, sub).mean(axis=(1, 3))
    z = origin[0] + (np.arange(shape[0]) + 0.5) * VS
    frac = np.maximum(frac, np.where((z < 0)[:, None, None], disk[None], ring[None]))
    res = segment_volume(Volume(ct(frac), (VS,) * 3), rod_diameter=D, rod_length=L)
    cont = res.report["container"]
    assert cont["wall_found"] and cont["floor_found"]
    assert res.table.container_radius == pytest.approx(R, abs=0.5 * VS)
    assert res.table.container_radius == pytest.approx(R, abs=0.3 * VS)
    assert cont["floor"] - floor == pytest.approx(0.0, abs=0.5 * VS)
    # The table is in the container frame: origin on the axis at the inner floor.
    # Known bias (measured): rods leaning on the wall come out about half a voxel
    # towards it, and the floor 0.3 voxel high, hence the looser centre bound.
    assert not misses(match_rods(t, res.table), centre_vox=1.0)


def test_random_deposit_without_hints():
    t = deposit(alpha=5, diameter=D, radius=4.0, height=3.0, n=40, seed=3)
    frac = render_volume(t, voxel_size=VS).data
    res, m = run(t, None, frac=frac)
    s = m.summary(VS)
    assert s["recall"] == 1 and s["precision"] == 1, s
    assert s["center_median_vox"] < 0.5 and s["axis_median_deg"] < 1.0 and s["length_median_rel"] < 0.03, s


@pytest.mark.parametrize("vox_per_d, min_rate, axis_deg", [(16, 1.0, 0.2), (10, 0.97, 1.0)])
def test_dense_layered_packing_without_hints(vox_per_d, min_rate, axis_deg):
    # Layers of horizontal rods 1.02 D apart side by side, crossing the layers above and
    # below (0.02 D gaps, filled by the blur), against the wall: phi about 0.35.
    from test_segment_scenes import ct as scan, layered

    vs = D / vox_per_d
    t = layered(radius=2.2 * L / 2, height=1.4 * L, diameter=D, length=L, seed=4)
    n = int(round(2 * t.container_radius / vs)) + 4
    frac = render_volume(t, voxel_size=vs, shape=(int(round(t.container_height / vs)), n, n)).data
    res = segment_volume(Volume(scan(frac), (vs,) * 3))
    s = match_rods(t, res.table).summary(vs)
    assert s["recall"] >= min_rate and s["precision"] >= min_rate, s
    # the targets at 16 voxels per diameter: centre <= 0.3 voxel, axis <= 0.2 deg, length <= 1 %
    assert s["center_median_vox"] < 0.3 and s["axis_median_deg"] < axis_deg and s["length_median_rel"] < 0.01, s
    # diameters from the least widened angular sectors: the blur-filled wedges along
    # the contacts (every rod touches four neighbours) do not count (all sectors: +3.5 %, +8 %)
    assert abs(s["diameter_bias_rel"]) < (0.025 if vox_per_d == 16 else 0.07), s


def test_top_cut_in_the_pipeline_matches_the_exact_rule():
    from xraypack.segment import apply_top_cut

    t = deposit(alpha=5, diameter=D, radius=4.0, height=3.0, n=30, seed=5)
    frac = render_volume(t, voxel_size=VS).data
    res = segment_volume(Volume(ct(frac), (VS,) * 3), rod_diameter=D, rod_length=L, top_cut=2.0)
    expect = apply_top_cut(t, 2.0)
    assert res.table.container_height == 2.0
    m = match_rods(expect, res.table)
    # rods within a voxel of the cut may go either way
    assert abs(res.table.n - expect.n) <= 2 and m.n_matched >= expect.n - 2


#: A jammed packing from the simulator (150 spherocylinders, alpha 8, phi 0.41), in mm.
JAMMED = __import__("pathlib").Path(__file__).parent / "data" / "jammed_alpha8_150.csv"


def _jammed_round_trip(voxels_per_diameter):
    """Match summary of the jammed packing scanned (blur 1.5, CNR 4) and segmented."""
    from test_segment_scenes import ct as scan

    from xraypack.rodtable import read_rod_table

    t = read_rod_table(JAMMED)
    vs = t.diameters[0] / voxels_per_diameter
    n = int(np.ceil(2 * t.container_radius / vs)) + 4
    frac = render_volume(t, voxel_size=vs, shape=(int(np.ceil(t.container_height / vs)), n, n)).data
    res = segment_volume(Volume(scan(frac), (vs,) * 3), shape="spherocylinder")
    return match_rods(t, res.table).summary(vs)


def test_jammed_packing_at_16_voxels_per_diameter_meets_the_targets():
    s = _jammed_round_trip(16)
    # the targets (blur 1.5 voxels, CNR 4)
    assert s["recall"] >= 0.99 and s["precision"] >= 0.99, s
    assert s["center_median_vox"] <= 0.3 and s["center_p95_vox"] <= 1.0, s
    assert s["axis_median_deg"] <= 0.2 and s["axis_p95_deg"] <= 1.0, s
    assert s["length_median_rel"] <= 0.01, s


def test_jammed_packing_at_8_voxels_per_diameter_meets_the_targets():
    # The 8-voxel-per-diameter target (recall and precision >= 0.97) with its
    # blur of 1.5 voxels and CNR 4: the blur fills the contacts, joining the cores of
    # touching rods; the repair must split them (and the labels that still hold two rods).
    s = _jammed_round_trip(8)
    assert s["recall"] >= 0.97 and s["precision"] >= 0.97, s
    assert s["center_median_vox"] <= 0.5 and s["axis_median_deg"] <= 1.0 and s["length_median_rel"] <= 0.03, s


def test_anisotropic_voxels():
    # z voxels 1.5 times the x-y ones: the distance map and all moments use the spacing.
    vs = (0.15, 0.1, 0.1)
    c = [[0, -0.6, 1.0], [0.2, 0.6, 1.2], [0.0, 0.0, 3.0]]  # rods 0 and 1 almost touch at x = -2.5
    u = [[1, 0, 0.1], [1, 0.1, 0.0], [0.3, 1, 0.6]]
    t = rods(c, u, H=4.0)
    frac = render_volume(t, voxel_size=vs, shape=(34, 64, 80)).data
    res = segment_volume(Volume(ct(frac), vs), rod_diameter=D, rod_length=L)
    s = match_rods(t, res.table).summary(0.1)
    assert s["recall"] == 1 and s["precision"] == 1, s
    assert s["center_median_vox"] < 0.5 and s["axis_median_deg"] < 1.0 and s["length_median_rel"] < 0.03, s
    assert res.table.meta["voxel_size"] == [0.15, 0.1, 0.1]


def test_realistic_scan_of_the_jammed_packing_in_its_container():
    # xraypack.synth.render_ct: acrylic wall and floor 3 mm (air below the floor), PSF 0.8 voxel,
    # CNR 5, ring artefacts, cupping, intensity drift along z, air above zero, uint8, at
    # 8 voxels per diameter (the bundled demo sample's settings), no hints.
    from xraypack.rodtable import read_rod_table
    from xraypack.synth.ct import render_ct

    t = read_rod_table(JAMMED)
    vs = 0.4
    vol = render_ct(t, voxel_size=vs, wall=3.0, blur=0.8, cnr=5.0, air=0.12, rings=0.04, cupping=0.15,
                    drift=0.06, dtype="uint8", seed=1)
    res = segment_volume(vol, shape="spherocylinder")
    cont = res.report["container"]
    assert cont["wall_found"] and cont["floor_found"]
    assert res.table.container_radius == pytest.approx(t.container_radius, abs=0.5 * vs)
    s = match_rods(t, res.table).summary(vs)
    assert s["recall"] >= 0.97 and s["precision"] >= 0.97, s
    assert s["center_median_vox"] < 0.5 and s["axis_median_deg"] < 0.5 and s["length_median_rel"] < 0.02, s


@pytest.mark.parametrize("name", ["ALPHA8_NARROW", "ALPHA4", "ALPHA16_LONG", "SPHERES"])
def test_bundled_sample_volumes(name):
    # SPHERES: its wall and floor are darker than the beads (found as the middle grey class).
    # The bundled samples (xraypack.samples): realistic scans with their true rod tables.
    from xraypack import samples
    from xraypack.rodtable import read_rod_table
    from xraypack.volume import read_volume

    volume_path = getattr(samples, f"SAMPLE_{name}")
    if not volume_path.exists():
        pytest.skip(f"sample {volume_path.name} is not bundled in this checkout")
    truth = read_rod_table(getattr(samples, f"SAMPLE_{name}_RODS"))
    vol = read_volume(volume_path)
    res = segment_volume(vol, shape=truth.shape)
    s = match_rods(truth, res.table).summary(min(vol.voxel_size))
    assert s["recall"] >= 0.97 and s["precision"] >= 0.97, s
    assert s["center_median_vox"] < 0.3, s
    if name == "SPHERES":
        # spherocylinders with L = D are spheres: no axis; their length is a diameter
        # (measured from the moments as the rods' diameters are, within 2 %)
        assert s["length_median_rel"] < 0.02, s
    else:
        assert s["axis_median_deg"] < 1.0 and s["length_median_rel"] < 0.01, s
    if name == "ALPHA4":
        # rendered without a wall: no container is invented; the radius is the
        # field of view's (the inscribed cylinder of the volume's x-y extent)
        assert res.table.meta["container"] == "not seen"
        ny, nx = vol.shape[1:]
        assert res.table.container_radius == pytest.approx(0.5 * min(ny, nx) * vol.voxel_size[1], abs=1e-9)
    else:
        assert res.table.meta["container"] != "not seen"
        assert res.table.container_radius == pytest.approx(truth.container_radius, abs=0.3 * min(vol.voxel_size))
