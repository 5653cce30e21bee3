"""Profiles, order parameters and boundary layers against exact configurations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from xraypack.analyse import analyse
from xraypack.analyse.boundary import fit_stretched_exp, stretched_exp
from xraypack.analyse.profiles import S_wall, S_z, bin_edges, phi_r, phi_wall, phi_z
from xraypack.errors import InputError
from xraypack.rodtable import RodTable

R, H, LEN, D = 20.0, 24.0, 8.0, 1.0


def rods(centers, axes, *, shape="cylinder", length=LEN, diameter=D, R=R, H=H, meta=None):
    centers = np.atleast_2d(np.asarray(centers, float))
    n = len(centers)
    axes = np.asarray(axes, float) * np.ones((n, 1))
    return RodTable(centers=centers, axes=axes, lengths=np.full(n, length), diameters=np.full(n, diameter),
                    shape=shape, container_radius=R, container_height=H, source="synthetic", meta=meta or {})


def test_bin_edges_start_at_zero_and_cut_the_last_bin():
    np.testing.assert_allclose(bin_edges(10.0, 3.0), [0, 3, 6, 9, 10])
    np.testing.assert_allclose(bin_edges(9.0, 3.0), [0, 3, 6, 9])
    with pytest.raises(InputError, match="bin width"):
        bin_edges(9.0, 0.0)


def test_one_vertical_rod_on_the_axis():
    t = rods([0, 0, 10.3], [0, 0, 1])  # z from 6.3 to 14.3
    p = phi_z(t)  # bins of L/10 = 0.8, r < R - 0.3 L
    rmax = R - 0.3 * LEN
    full = (D / 2) ** 2 / rmax**2
    cover = np.clip(np.minimum(p.edges[1:], 14.3) - np.maximum(p.edges[:-1], 6.3), 0, None) / np.diff(p.edges)
    np.testing.assert_allclose(p.value, full * cover, rtol=1e-12, atol=1e-15)
    assert np.count_nonzero(cover == 1) >= 8 and p.value[0] == 0 and p.value[-1] == 0
    # phi(r): all of it in the first annulus, over L/2 < z < H - L/2 (4 .. 20)
    q = phi_r(t)
    b = LEN / 10
    assert q.value[0] == pytest.approx(math.pi * 0.25 * 8.0 / (math.pi * b * b * 16.0), rel=1e-12)
    assert np.all(q.value[1:] == 0)


def test_square_lattice_of_vertical_rods_is_flat():
    spacing = 2.0
    g = np.arange(-8, 9) * spacing
    x, y = np.meshgrid(g, g)
    rmax = R - 0.3 * H  # the rods are H long, so L = H
    keep = np.hypot(x, y) + D / 2 <= rmax  # every rod wholly inside the phi(z) region
    n = int(keep.sum())
    t = rods(np.column_stack([x[keep], y[keep], np.full(n, H / 2)]), [0, 0, 1], length=H)
    p = phi_z(t)
    expect = n * math.pi * (D / 2) ** 2 / (math.pi * rmax**2)
    np.testing.assert_allclose(p.value, expect, rtol=1e-12)


@pytest.mark.parametrize("axis,S", [([0, 0, 1], 1.0), ([1, 0, 0], -0.5), ([0.6, -0.8, 0], -0.5)])
def test_aligned_rods_order(axis, S, rng):
    c = np.column_stack([rng.uniform(-10, 10, 200), rng.uniform(-10, 10, 200), rng.uniform(1, 23, 200)])
    t = rods(c, axis)
    p = S_z(t)
    occupied = p.n > 0
    np.testing.assert_allclose(p.value[occupied], S, atol=1e-12)
    assert np.all(np.isnan(p.value[~occupied]))
    assert p.n.sum() == 200
    # one orientation: no scatter, so the bin statistics give a zero error (nan for a lone rod)
    assert np.all(p.err[p.n > 1] == 0) and np.all(np.isnan(p.err[p.n < 2]))
    a = analyse(t, n_boot=0)
    assert a.S == pytest.approx(S, abs=1e-12) and a.S_err == 0.0


def test_isotropic_axes_have_no_order(rng):
    n = 4000
    u = rng.normal(size=(n, 3))
    c = np.column_stack([rng.uniform(-10, 10, n), rng.uniform(-10, 10, n), rng.uniform(1, 23, n)])
    a = analyse(rods(c, u), n_boot=0)
    assert abs(a.S) < 3 / math.sqrt(n)
    # isotropic: var((3 c^2 - 1)/2) = 1/5, so the standard error of S is sqrt(1/(5 n))
    assert a.S_err == pytest.approx(math.sqrt(0.2 / n), rel=0.1)


def test_order_against_the_nearest_wall():
    # vertical rods near the side wall, radial rods near the side wall, flat rods on the floor
    side_vertical = rods([[19.5, 0, 12.0], [0, -19.2, 11.0]], [0, 0, 1])
    assert np.nanmax(np.abs(S_wall(side_vertical).value + 0.5)) < 1e-12
    side_radial = rods([[19.5, 0, 12.0], [0, -19.2, 11.0]], [[1, 0, 0], [0, 1, 0]])
    assert np.nanmax(np.abs(S_wall(side_radial).value - 1.0)) < 1e-12
    floor_flat = rods([[1.0, 2.0, 0.5], [-3.0, 0.0, 0.6]], [[1, 1, 0], [0, 1, 0]])
    s = S_wall(floor_flat)
    assert s.n[0] == 2 and s.value[0] == pytest.approx(-0.5, abs=1e-12)


def test_phi_profiles_cover_the_whole_rod_volume(rng):
    # rods wholly inside the region: phi(z) slabs x region volume add up to the total
    n = 300
    c = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(6, 18, n)])
    t = rods(c, rng.normal(size=(n, 3)), shape="spherocylinder")
    p = phi_z(t, r_max=R)
    assert (p.value * p.volume).sum() == pytest.approx(t.volumes().sum(), rel=1e-4)
    q = phi_r(t, z_range=(0, H))
    assert (q.value * q.volume).sum() == pytest.approx(t.volumes().sum(), rel=1e-4)


def test_periodic_box_has_only_global_values(rng, tmp_path):
    n = 50
    t = rods(rng.uniform(0, 10, (n, 3)), rng.normal(size=(n, 3)), R=5.0, H=10.0,
             meta={"geometry": "periodic_box", "box_size": 10.0})
    a = analyse(t)
    assert a.phi == pytest.approx(t.volumes().sum() / 1000.0)
    assert not a.profiles and not a.layers
    assert "periodic" in a.summary()["note"]
    with pytest.raises(InputError, match="periodic box has no walls"):
        phi_z(t)
    a.write(tmp_path / "out")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["summary.json"]


def test_stretched_exponential_fit_recovers_its_parameters(rng):
    L = 8.0
    d = (np.arange(15) + 0.5) * 0.8
    y = stretched_exp(d, 0.45, 0.15 * L, 1.3) + rng.normal(0, 0.005, d.size)
    fit, msg = fit_stretched_exp(d, y, L=L)
    assert msg == ""
    for got, err, true in ((fit.A, fit.A_err, 0.45), (fit.lam, fit.lam_err, 1.2), (fit.beta, fit.beta_err, 1.3)):
        assert abs(got - true) < 4 * err
    assert fit.length(0.05) == pytest.approx(fit.lam * math.log(20) ** (1 / fit.beta))


def test_depleted_side_layer_is_found(rng):
    # vertical full-height rods on a fine lattice, none within 2 of the side wall:
    # phi(r)/phi_inf drops to 0 next to the wall, and C < 0
    g = np.arange(-19.5, 20, 1.25)
    x, y = np.meshgrid(g, g)
    keep = np.hypot(x, y) < R - 2.0
    t = rods(np.column_stack([x[keep], y[keep], np.full(keep.sum(), H / 2)]), [0, 0, 1], length=H, diameter=0.5)
    a = analyse(t, z_range=(0.0, H), bin=0.5, n_boot=0)  # L = H here: the default z range would be empty
    side = a.layers["side"]
    assert side.profile.value[0] == 0.0
    assert side.delta_phi_rel < -0.3 and side.C < 0 and side.C_excess < 0
    # the excess is the missing 2 mm shell: (1/L) * integral of (phi/phi_inf - 1) = about -2/L
    assert side.C_excess == pytest.approx(-2.0 / a.L, rel=0.15)
    # vertical rods: no z dependence at all
    np.testing.assert_allclose(a.profiles["phi_z"].value, a.profiles["phi_z"].value[0], rtol=1e-12)


def test_write_is_all_or_nothing(rng, tmp_path, monkeypatch):
    n = 200
    c = np.column_stack([rng.uniform(-10, 10, n), rng.uniform(-10, 10, n), rng.uniform(1, 23, n)])
    a = analyse(rods(c, rng.normal(size=(n, 3))), n_boot=0)
    import xraypack.figures.profiles as fp

    def broken(*args, **kw):
        raise RuntimeError("plotting failed")

    monkeypatch.setattr(fp, "plot_analysis", broken)
    with pytest.raises(RuntimeError):
        a.write(tmp_path / "out")
    assert not (tmp_path / "out").exists() and list(tmp_path.iterdir()) == []


def test_top_layer_is_the_mirror_of_the_bottom(rng):
    # mirror a packing in z: its top-layer profile is the original's bottom-layer profile
    n = 400
    c = np.column_stack([rng.uniform(-12, 12, n), rng.uniform(-12, 12, n), rng.uniform(0.5, 23.5, n)])
    u = rng.normal(size=(n, 3))
    t = rods(c, u)
    m = rods(c * [1, 1, -1] + [0, 0, H], u * [1, 1, -1])
    np.testing.assert_allclose(phi_wall(m, "top").value, phi_wall(t, "bottom").value, atol=1e-6)
    np.testing.assert_allclose(phi_wall(m, "bottom").value, phi_wall(t, "top").value, atol=1e-6)
