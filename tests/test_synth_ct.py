"""CT realism: wall and floor, blur, noise, rings, cupping, drift, dtypes, slabs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import ndtr

from xraypack.errors import InputError
from xraypack.rodtable import RodTable
from xraypack.synth import ct, default_grid, render_ct, render_volume
from xraypack.volume import read_volume, write_volume


def table(centers, axes, lengths, diameters, radius=4.0, height=8.0, shape="cylinder"):
    n = len(centers)
    return RodTable(centers=centers, axes=axes, lengths=np.broadcast_to(lengths, n),
                    diameters=np.broadcast_to(diameters, n), shape=shape, container_radius=radius,
                    container_height=height, source="synthetic")


@pytest.fixture(scope="module")
def fat_rod():
    """One fat vertical rod: a big uniform interior and a big uniform air region."""
    return table([[-1.5, 0.0, 4.0]], [[0, 0, 1.0]], 6.0, 3.0, radius=4.0, height=8.0)


@pytest.fixture(scope="module")
def few_rods():
    return table([[0.5, -0.4, 2.0], [-1.0, 1.0, 3.0], [1.2, 1.3, 1.0]],
                 [[1, 0.2, 0.1], [0.1, 0.3, 1.0], [0.5, -0.8, 0.2]], 3.0, 0.8, radius=2.5, height=5.0)


def interior_and_air(t, vs):
    g = default_grid(t, vs)
    z, y, x = np.meshgrid(g.centres(0), g.centres(1), g.centres(2), indexing="ij", sparse=True)
    r = np.hypot(x + 1.5, y)
    inside = (r < 1.5 - 0.5) & (np.abs(z - 4.0) < 2.0)
    air = (r > 1.5 + 0.5) & (np.abs(z - 4.0) < 2.0) & (np.hypot(x, y) < 3.8)
    return np.broadcast_to(inside, g.shape), np.broadcast_to(air, g.shape)


def test_clean_float_output_is_the_fraction(few_rods):
    vol = render_ct(few_rods, voxel_size=0.1, dtype="float32")
    frac = render_volume(few_rods, voxel_size=0.1)
    assert vol.data.dtype == np.float32
    assert np.array_equal(vol.data, frac.data)


def test_uint_output_is_rounded_scaled_fraction(few_rods):
    frac = render_volume(few_rods, voxel_size=0.1).data.astype(np.float64)
    for dtype, top in (("uint16", 30000), ("uint8", 150)):
        vol = render_ct(few_rods, voxel_size=0.1, dtype=dtype)
        assert vol.data.dtype == np.dtype(dtype)
        assert np.max(np.abs(vol.data - frac * top)) <= 0.5 + 1e-3 * top / 1000


def test_air_and_levels(few_rods):
    vol = render_ct(few_rods, voxel_size=0.1, dtype="float32", air=0.2, rod_level=0.9)
    frac = render_volume(few_rods, voxel_size=0.1).data
    assert np.allclose(vol.data, 0.2 + 0.7 * frac, atol=1e-6)
    assert vol.data.min() == pytest.approx(0.2)


@pytest.mark.parametrize("model", ["gaussian", "poisson"])
def test_noise_sigma_as_requested(fat_rod, model):
    vs = 0.1
    inside, air = interior_and_air(fat_rod, vs)
    vol = render_ct(fat_rod, voxel_size=vs, dtype="float32", air=0.25, noise=0.08, noise_model=model, seed=1)
    s_rod = float(np.std(vol.data[inside]))
    s_air = float(np.std(vol.data[air]))
    assert s_rod == pytest.approx(0.08, rel=0.05)
    expect_air = 0.08 if model == "gaussian" else 0.08 * math.sqrt(0.25 / 1.0)
    assert s_air == pytest.approx(expect_air, rel=0.05)
    assert float(np.mean(vol.data[inside])) == pytest.approx(1.0, abs=2e-3)


def test_cnr_sets_sigma_in_output_units(fat_rod):
    vs = 0.1
    inside, air = interior_and_air(fat_rod, vs)
    vol = render_ct(fat_rod, voxel_size=vs, air=0.6, cnr=4.0, seed=2)  # uint16, no clipping at 0
    d = vol.data.astype(np.float64)
    contrast = d[inside].mean() - d[air].mean()
    assert contrast / d[air].std() == pytest.approx(4.0, rel=0.05)
    assert contrast == pytest.approx(0.4 * 30000, rel=2e-3)


def test_seed_reproducible_and_slab_independent(few_rods, monkeypatch):
    kw = dict(voxel_size=(0.12, 0.1, 0.1), blur=1.5, noise=0.05, air=0.1, rings=0.05, cupping=0.2,
              drift=0.1, wall=0.5, seed=7, dtype="float32")
    a = render_ct(few_rods, **kw)
    monkeypatch.setattr(ct, "SLAB", 5)
    b = render_ct(few_rods, **kw)
    assert np.allclose(a.data, b.data, atol=1e-5)
    c = render_ct(few_rods, **{**kw, "seed": 8})
    assert not np.allclose(a.data, c.data, atol=1e-3)


def test_blur_keeps_total_material(few_rods):
    clean = render_ct(few_rods, voxel_size=0.1, dtype="float32")
    for blur in (0.7, 2.0):
        blurred = render_ct(few_rods, voxel_size=0.1, dtype="float32", blur=blur)
        assert blurred.data.sum(dtype=np.float64) == pytest.approx(clean.data.sum(dtype=np.float64), rel=1e-5)
        assert blurred.data.max() < clean.data.max()


def test_blur_profile_of_floor_is_gaussian_edge():
    """Across a floor of thickness f the blurred profile is Phi(-z/s) - Phi(-(z+f)/s), s in mm."""
    t = table([[2.0, 0.0, 1.0]], [[0, 0, 1.0]], 1.0, 0.3, radius=3.0, height=2.0)
    vs = (0.05, 0.1, 0.1)  # anisotropic: blur is in units of the smallest edge (dz here)
    f, blur = 0.6, 2.0
    vol = render_ct(t, voxel_size=vs, dtype="float32", floor=f, blur=blur, margin=0.4)
    g = default_grid(t, vs, floor=f, margin=0.4)
    jc, ic = g.shape[1] // 2, g.shape[2] // 2
    z = g.centres(0)
    s = blur * 0.05
    expect = ndtr(-z / s) - ndtr(-(z + f) / s)
    got = vol.data[:, jc, ic]
    sel = z < 0.5
    assert np.max(np.abs(got[sel] - expect[sel])) < 0.02


def test_wall_and_floor_volume():
    """Rods invisible (rod_level = air): the material is the wall annulus and the floor disk."""
    t = table([[0.0, 0.0, 1.0]], [[0, 0, 1.0]], 1.0, 0.5, radius=3.0, height=4.0)
    vs = 0.1
    w, f = 0.4, 0.3
    vol = render_ct(t, voxel_size=vs, dtype="float32", wall=w, floor=f, rod_level=0.0, wall_level=1.0)
    g = default_grid(t, vs, wall=w, floor=f)
    z_top = g.upper[2]
    expect = math.pi * ((3.0 + w) ** 2 - 9.0) * z_top + math.pi * (3.0 + w) ** 2 * f
    assert vol.data.sum(dtype=np.float64) * vs**3 == pytest.approx(expect, rel=1e-3)
    # with visible rods the rod adds its own volume, the wall unchanged
    vol2 = render_ct(t, voxel_size=vs, dtype="float32", wall=w, floor=f)
    assert vol2.data.sum(dtype=np.float64) * vs**3 == pytest.approx(expect + math.pi * 0.0625, rel=1e-3)


def test_cupping_brightens_towards_the_wall():
    t = table([[0.0, 0.0, 2.0], [3.0, 0.0, 2.0]], [[0, 0, 1.0]] * 2, 2.0, 1.0, radius=4.0, height=4.0)
    vs, c = 0.1, 0.3
    vol = render_ct(t, voxel_size=vs, dtype="float32", cupping=c, wall=1.0, rod_level=1.0, wall_level=0.5)
    g = default_grid(t, vs, wall=1.0)
    k = int((2.0 - g.origin[0]) / vs)
    j = int((0.0 - g.origin[1]) / vs)
    yc = g.centres(1)[j]
    for x in (0.0, 3.0):
        i = int((x - g.origin[2]) / vs)
        r = math.hypot(g.centres(2)[i], yc)
        assert vol.data[k, j, i] == pytest.approx(1 + c * (r / 5.0) ** 2, rel=1e-5)


def test_drift_along_z(few_rods):
    vol = render_ct(few_rods, voxel_size=0.1, dtype="float32", air=0.2, drift=0.2)
    nz = vol.shape[0]
    for k in (0, nz // 2, nz - 1):
        assert vol.data[k, 0, 0] == pytest.approx(0.2 * (1 + 0.2 * ((k + 0.5) / nz - 0.5)), rel=1e-6)


def test_rings_are_round_and_the_same_in_every_slice(few_rods):
    t = few_rods
    vol = render_ct(t, voxel_size=0.1, dtype="float32", air=0.3, rod_level=0.3, rings=0.1, seed=4)
    ring = vol.data - 0.3
    assert np.allclose(ring, ring[0], atol=1e-6)
    assert np.abs(ring).max() > 0.02
    g = default_grid(t, 0.1)
    r = np.hypot(*np.meshgrid(g.centres(2), g.centres(1)))
    # azimuthal spread at fixed radius (bins of a tenth of a voxel) is small against the rings
    bins = np.round(r.ravel() / 0.01).astype(int)
    vals = ring[0].ravel()
    spread = [vals[bins == b].std() for b in np.unique(bins) if np.sum(bins == b) > 3]
    assert np.max(spread) < 0.1 * np.abs(vals).max()


def test_labels_match_render_volume(few_rods):
    _, lab_a = render_volume(few_rods, voxel_size=0.1, labels=True)
    _, lab_b = render_ct(few_rods, voxel_size=0.1, labels=True, blur=1.0)
    assert np.array_equal(lab_a, lab_b)
    assert set(np.unique(lab_a)) == {0, 1, 2, 3}


def test_written_volume_reads_back_its_voxel_size(few_rods, tmp_path):
    vs = (0.2, 0.1, 0.1)
    vol = render_ct(few_rods, voxel_size=vs, dtype="uint16", blur=1.0)
    path = write_volume(tmp_path / "v.tif", vol.data, voxel_size=vol.voxel_size, compress=True)
    back = read_volume(path)
    assert back.voxel_size == pytest.approx(vs, rel=1e-6)
    assert np.array_equal(np.asarray(back.data), vol.data)


def test_bad_options(few_rods):
    for kw, word in [({"dtype": "int8"}, "dtype"), ({"noise_model": "speckle"}, "noise_model"),
                     ({"blur": -1}, "blur"), ({"cnr": 0}, "cnr"), ({"seed": -3}, "seed"),
                     ({"wall": float("nan")}, "wall"), ({"voxel_size": 0}, "voxel")]:
        args = {"voxel_size": 0.1, **kw}
        with pytest.raises(InputError, match=word):
            render_ct(few_rods, **args)


def test_periodic_box_has_no_wall():
    t = RodTable(centers=[[0.0, 0.0, 1.0]], axes=[[1, 0, 0]], lengths=[1.0], diameters=[0.3],
                 shape="spherocylinder", container_radius=1.0, container_height=2.0, source="simulation",
                 meta={"geometry": "periodic_box", "box_size": 2.0})
    assert render_ct(t, voxel_size=0.1).shape == (20, 20, 20)
    with pytest.raises(InputError, match="periodic"):
        render_ct(t, voxel_size=0.1, wall=0.5)


def test_rods_outside_the_container_frame(few_rods):
    shifted = RodTable(centers=few_rods.centers + [5.0, 5.0, 0.0], axes=few_rods.axes,
                       lengths=few_rods.lengths, diameters=few_rods.diameters, shape="cylinder",
                       container_radius=2.5, container_height=5.0, source="synthetic")
    with pytest.raises(InputError, match="outside the container"):
        render_ct(shifted, voxel_size=0.1)
