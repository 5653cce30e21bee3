"""Objects that tile shells (hollow tubes cut into wedges) against solid rods: :mod:`xraypack.segment.shells`."""

import numpy as np
import pytest
from scipy import ndimage

from conftest import NERVE_TUBES, SAMPLE_VOLUMES
from xraypack.errors import InputError
from xraypack.rodtable import read_rod_table
from xraypack.segment import segment_volume
from xraypack.segment.shells import shell_voids
from xraypack.volume import read_volume

VS = 0.1


def _tiled_tubes(shape, centres, *, r_out, r_in, wedges):
    """Labels of upright tubes (voxels) each cut into `wedges` sectors; ``r_in = 0``: solid rods."""
    _, ny, nx = shape
    y, x = np.mgrid[:ny, :nx] + 0.5
    lab = np.zeros(shape[1:], np.int32)
    for i, (cy, cx) in enumerate(centres):
        r = np.hypot(y - cy, x - cx)
        sector = ((np.arctan2(y - cy, x - cx) + np.pi) / (2 * np.pi) * wedges).astype(int) % wedges
        wall = (r <= r_out) & (r >= r_in)
        lab[wall] = 1 + i * wedges + sector[wall]
    return np.broadcast_to(lab, shape).copy()


def _tube_scan(shape, tubes, *, r_out, r_in, seed=0):
    """A CT-like uint8 scan (blur 0.8 voxel, CNR 6) of hollow cylinders, bright walls: tubes = [(point, axis)] in voxels (z, y, x)."""
    g = [(np.arange(2 * n) + 0.5) / 2 - 0.5 for n in shape]   # 2 x 2 x 2 sub-voxels
    z, y, x = np.meshgrid(*g, indexing="ij")
    wall = np.zeros(z.shape, bool)
    for p, u in tubes:
        u = np.asarray(u, float) / np.linalg.norm(u)
        d = (z - p[0], y - p[1], x - p[2])
        r2 = sum(c * c for c in d) - sum(c * w for c, w in zip(d, u)) ** 2
        wall |= (r2 <= r_out**2) & (r2 >= r_in**2)
    f = ndimage.gaussian_filter(wall.reshape(shape[0], 2, shape[1], 2, shape[2], 2).mean(axis=(1, 3, 5)), 0.8)
    grey = 20 + 130 * f + np.random.default_rng(seed).normal(0, 130 / 6, f.shape)
    return np.clip(np.rint(grey), 0, 255).astype(np.uint8)


def test_tubes_cut_into_wedges_enclose_their_lumens_and_solid_rods_do_not(tmp_path):
    shape, centres = (32, 64, 64), [(16, 16), (16, 36), (44, 26)]   # the first two touch
    lab = _tiled_tubes(shape, centres, r_out=10, r_in=5, wedges=12)
    out = shell_voids(lab, voxel_size=VS, rod_radius=2.5 * VS)   # the wall's half thickness
    assert out["voids"] == 3 and out["hollow_bodies"] == 3   # one lumen per tube, along z only
    assert out["objects"] == 36 and out["labels_per_void"] == 12 and out["material_share"] == 1.0
    assert out["void_radius"] == pytest.approx(5 * VS, abs=VS)
    assert out["void_length"] == pytest.approx(32 * VS)
    # read from a memory map, every second slice: the same voids
    mm = np.lib.format.open_memmap(tmp_path / "lab.npy", mode="w+", dtype=np.int32, shape=shape)
    mm[:] = lab
    half = shell_voids(mm, voxel_size=VS, rod_radius=2.5 * VS, max_voxels=lab.size // 2)
    assert half["steps"] == [2, 2, 2] and half["voids"] == 3 and half["objects"] == 36
    solid = _tiled_tubes(shape, centres, r_out=10, r_in=0, wedges=12)
    assert shell_voids(solid, voxel_size=VS, rod_radius=10 * VS)["voids"] == 0
    with pytest.raises(InputError, match="rod_radius"):
        shell_voids(lab, voxel_size=VS, rod_radius=0.0)


def test_a_void_must_run_further_the_wider_the_blur():
    # lumens 6 slices (0.6 mm) long; the unit 0.25 mm: 0.75 rod radii (0.19 mm) plus 1.5 PSF widths
    lab = _tiled_tubes((6, 64, 64), [(16, 16), (16, 40), (44, 26)], r_out=10, r_in=5, wedges=12)
    assert shell_voids(lab, voxel_size=VS, rod_radius=2.5 * VS)["voids"] == 3
    kept = shell_voids(lab, voxel_size=VS, rod_radius=2.5 * VS, blur=0.25)   # 0.5625 mm at least
    assert kept["voids"] == 3 and kept["min_length_mm"] == pytest.approx(0.75 * 0.25 + 1.5 * 0.25)
    assert shell_voids(lab, voxel_size=VS, rod_radius=2.5 * VS, blur=0.3)["voids"] == 0   # 0.6375 mm
    with pytest.raises(InputError, match="blur"):
        shell_voids(lab, voxel_size=VS, rod_radius=2.5 * VS, blur=-0.1)


@pytest.mark.slow
def test_solid_rods_blurred_by_two_voxels_give_no_shell_warning():
    # at 8 voxels per diameter a PSF of 2 voxels closed rings of touching rods over 1.2-1.6 mm (0.8-1.2 rod radii)
    from xraypack.synth.ct import render_ct

    truth = read_rod_table(SAMPLE_VOLUMES / "alpha8_narrow.csv")
    vs = float(np.median(truth.diameters)) / 8
    vol = render_ct(truth, blur=2.0, cnr=5, dtype="uint8", voxel_size=vs, wall=3.0, cupping=0.1, air=0.1, seed=1)
    res = segment_volume(vol.data, voxel_size=vs, shape=truth.shape)
    assert res.report["shells"]["voids"] == 0
    assert not [w for w in res.report["warnings"] if "shells" in w]
    # the blur that did it is warned of: 2 voxels of 8 per diameter, above 0.21 (read 0.23-0.25)
    assert 0.21 < res.report["blur_limit"]["blur_per_diameter"] <= 0.25 + 0.01


@pytest.mark.parametrize("name", ["alpha4", "alpha8_narrow", "alpha16_long", "spheres"])
def test_the_true_rods_of_the_sample_packings_enclose_no_void(name):
    import tifffile

    truth = read_rod_table(SAMPLE_VOLUMES / f"{name}.csv")
    lab = tifffile.imread(SAMPLE_VOLUMES / f"{name}_labels.tif")
    out = shell_voids(lab, voxel_size=float(truth.meta["voxel_size"]), rod_radius=0.5 * float(np.median(truth.diameters)))
    assert out["voids"] == 0 and out["material_share"] == 0.0


@pytest.mark.parametrize("name, shape", [("alpha4", "cylinder"),
                                         pytest.param("spheres", "spherocylinder", marks=pytest.mark.slow)])
def test_segmented_sample_packings_give_no_shell_warning(name, shape):
    res = segment_volume(read_volume(SAMPLE_VOLUMES / f"{name}.tif"), shape=shape)
    assert res.report["shells"]["voids"] == 0 and res.table.meta["material_on_shells"] == 0.0
    assert not [w for w in res.report["warnings"] if "shells" in w]


@pytest.mark.parametrize("centres", [[(16, 16), (16, 46), (46, 30)], [(20, 14), (20, 35), (39, 24)]],
                         ids=["apart", "touching"])
def test_segmented_tube_walls_warn(centres):
    # tube walls 4.5 voxels thick about lumens 5.5 voxels in radius, one tube tilted
    tubes = [((0, *c), (1.0, 0.15 * (i == 2), 0.1 * (i == 2))) for i, c in enumerate(centres)]
    res = segment_volume(_tube_scan((40, 64, 64), tubes, r_out=10, r_in=5.5), voxel_size=VS)
    sh = res.report["shells"]
    assert sh["hollow_bodies"] == 3 and sh["material_share"] > 0.9 and sh["labels_per_void"] >= 10
    assert res.table.meta["material_on_shells"] == sh["material_share"]
    assert [w for w in res.report["warnings"] if "tile the shells of 3 hollow bodies" in w and "--phase dark" in w]


def test_real_nerve_tubes_warn_in_the_phase_that_gives_wedges():
    vol = read_volume(NERVE_TUBES, voxel_size=0.01)
    walls = segment_volume(vol, phase="dark")   # the dark tube walls, cut into wedges about the lumen
    sh = walls.report["shells"]
    assert sh["hollow_bodies"] == 1 and sh["objects"] >= 8 and sh["material_share"] >= 0.1
    assert [w for w in walls.report["warnings"] if "hollow body" in w and "--phase bright" in w]
    matrix = segment_volume(vol, phase="bright")
    assert matrix.report["shells"]["voids"] == 0
