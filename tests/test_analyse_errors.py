"""Standard errors of the analyser's numbers against independent truths.

- the variance of phi in a region over draws of N independent rods is
  N var(c), c the rods' shares (checked here by drawing many tables);
- the bootstrap over rods reproduces that analytic error, and shrinks as
  1/sqrt(N) at a fixed density;
- a resample counts a rod drawn k times k times (a table with the rod
  repeated k times gives the same volumes);
- S errors are the bin statistics: 0 for parallel rods.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from xraypack.analyse import analyse
from xraypack.analyse.boundary import bulk_phi
from xraypack.analyse.geometry import RodSlicer, WeightedSlicer
from xraypack.analyse.uncertainty import bootstrap, resample_weights, standard_errors
from xraypack.errors import InputError
from xraypack.rodtable import RodTable


def random_rods(rng, n, *, R=10.0, H=24.0, length=2.0, diameter=0.4, axes=None):
    """`n` independent rods, centres uniform in the container (kept a rod's reach from every wall)."""
    reach = 0.5 * length + diameter
    r = (R - reach) * np.sqrt(rng.uniform(0, 1, n))
    t = rng.uniform(0, 2 * np.pi, n)
    c = np.column_stack([r * np.cos(t), r * np.sin(t), rng.uniform(reach, H - reach, n)])
    u = rng.normal(size=(n, 3)) if axes is None else np.asarray(axes, float) * np.ones((n, 1))
    return RodTable(centers=c, axes=u, lengths=np.full(n, length), diameters=np.full(n, diameter),
                    shape="cylinder", container_radius=R, container_height=H, source="synthetic")


def bulk_region(table, margin):
    R, H = table.container_radius, table.container_height
    m = min(margin, 0.5 * R, 0.25 * H)
    return R - m, m, H - m


def analytic_phi_inf_error(table, margin):
    """sqrt(N var(c)): c_i the share of rod i in the bulk region's phi (population variance)."""
    rho, z0, z1 = bulk_region(table, margin)
    c = RodSlicer(table).per_rod(rho, z0, z1) / (math.pi * rho**2 * (z1 - z0))
    return math.sqrt(table.n * np.var(c))


def test_variance_over_independent_tables_is_n_times_the_share_variance():
    # The truth the bootstrap is measured against, checked by brute force: many
    # tables of N independent rods, the scatter of their phi_inf.
    rng = np.random.default_rng(3)
    n, margin = 300, 2.0
    values, predicted = [], []
    for _ in range(150):
        t = random_rods(rng, n)
        values.append(bulk_phi(t, RodSlicer(t), margin)[0])
        predicted.append(analytic_phi_inf_error(t, margin))
    # sd of 150 draws is known to about 6 %
    assert np.std(values, ddof=1) == pytest.approx(np.sqrt(np.mean(np.square(predicted))), rel=0.2)


@pytest.fixture(scope="module")
def iid_analysis():
    rng = np.random.default_rng(11)
    t = random_rods(rng, 1200)
    return t, analyse(t, bulk_margin=2.0)


def test_bootstrap_phi_inf_error_matches_the_analytic_one(iid_analysis):
    t, a = iid_analysis
    assert a.n_boot == 200 and a.seed == 0
    analytic = analytic_phi_inf_error(t, 2.0)
    # 200 resamples know an error to about 5 %
    assert a.phi_inf_err_bootstrap == pytest.approx(analytic, rel=0.2)
    assert a.summary()["phi_inf_err_bootstrap"] == a.phi_inf_err_bootstrap
    # the headline error is the slab estimate where there are three slabs or more
    assert a.summary()["phi_inf_err"] == (a.phi_inf_err_slabs if a.phi_inf_err_slabs is not None
                                          else a.phi_inf_err_bootstrap)


def test_bootstrap_bin_errors_match_the_analytic_ones(iid_analysis):
    t, a = iid_analysis
    p = a.profiles["phi_z"]
    rmax = a.options["r_max"]
    s = RodSlicer(t)
    analytic = np.array([math.sqrt(t.n * np.var(s.per_rod(rmax, lo, hi) / vol))
                         for lo, hi, vol in zip(p.edges[:-1], p.edges[1:], p.volume)])
    ok = analytic > 0
    ratio = p.err[ok] / analytic[ok]
    assert np.median(ratio) == pytest.approx(1.0, abs=0.1)
    assert np.all(np.abs(ratio - 1) < 0.35)  # each bin's error itself known to ~5 %
    # every profile and layer value has an error
    assert a.profiles["phi_r"].err.shape == a.profiles["phi_r"].value.shape
    for layer in a.layers.values():
        assert np.all(np.isfinite(layer.profile.err))
        assert set(layer.errors) == {"delta_L", "delta_phi_over_phi_inf", "C", "C_excess"}
        assert all(np.isfinite(v) and v >= 0 for v in layer.errors.values())


def test_error_shrinks_as_one_over_sqrt_n():
    # the same density in a container four times as tall (bulk volume x 4): 4x the rods, half the error
    rng = np.random.default_rng(5)
    margin, X, n1 = 1.0, 10.0, 700
    H1, H2 = 2 * margin + X, 2 * margin + 4 * X
    n2 = round(n1 * (H2 - 2.8) / (H1 - 2.8))  # centres fill z in (reach, H - reach), reach = 1.4
    errs, s_errs = [], []
    for n, H in ((n1, H1), (n2, H2)):
        t = random_rods(rng, n, H=H)
        a = analyse(t, bulk_margin=margin, n_boot=100)
        errs.append(a.phi_inf_err_bootstrap)
        s_errs.append(a.S_err)
    assert errs[0] / errs[1] == pytest.approx(2.0, rel=0.2)
    assert s_errs[0] / s_errs[1] == pytest.approx(math.sqrt(n2 / n1), rel=0.1)


def test_parallel_rods_have_S_1_with_zero_error(tmp_path):
    rng = np.random.default_rng(2)
    t = random_rods(rng, 300, axes=[0, 0, 1])
    a = analyse(t, n_boot=20)
    assert a.S == 1.0 and a.S_err == 0.0
    for name in ("S_z", "S_r"):
        p = a.profiles[name]
        assert np.all(p.value[p.n > 0] == 1.0)
        assert np.all(p.err[p.n > 1] == 0.0) and np.all(np.isnan(p.err[p.n < 2]))
    # equal rods, a fixed count: the global phi has no sampling error either
    assert a.phi_err == 0.0
    a.write(tmp_path / "out", plots=False)
    sz = np.genfromtxt(tmp_path / "out" / "S_z.csv", delimiter=",", names=True)
    assert np.all(sz["S_err"][sz["n"] > 1] == 0.0)
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["S"] == 1.0 and s["S_err"] == 0.0


def test_a_resample_counts_a_rod_as_often_as_it_is_drawn():
    # the weighted slicer of a resample == the slicer of the table with the drawn rods repeated
    rng = np.random.default_rng(4)
    t = random_rods(rng, 150)
    s = RodSlicer(t)
    w = next(resample_weights(t.n, 1, seed=9))
    assert w.sum() == t.n and w.max() > 1 and (w == 0).any()
    repeated = t.subset(np.repeat(np.arange(t.n), w.astype(int)))
    e = np.linspace(0, t.container_height, 13)
    rho = np.full(12, 6.0)
    ws = WeightedSlicer(s, w)
    np.testing.assert_allclose(ws.total(rho, e[:-1], e[1:]), RodSlicer(repeated).total(rho, e[:-1], e[1:]),
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s.matrix(rho, e[:-1], e[1:]) @ np.ones(t.n), s.total(rho, e[:-1], e[1:]),
                               rtol=1e-12)
    # the cached matrix answers the next resample
    ws.weights = np.ones(t.n)
    np.testing.assert_allclose(ws.total(rho, e[:-1], e[1:]), s.total(rho, e[:-1], e[1:]), rtol=1e-12)


def test_the_resamples_are_seeded():
    rng = np.random.default_rng(6)
    t = random_rods(rng, 200)
    a, b, c = (analyse(t, n_boot=10, seed=s) for s in (3, 3, 4))
    assert a.phi_inf_err_bootstrap == b.phi_inf_err_bootstrap
    np.testing.assert_array_equal(a.profiles["phi_z"].err, b.profiles["phi_z"].err)
    assert a.phi_inf_err_bootstrap != c.phi_inf_err_bootstrap
    # the point estimates do not depend on the resamples
    assert a.phi_inf == c.phi_inf == analyse(t, n_boot=0).phi_inf


def test_without_bootstrap_only_the_exact_errors():
    rng = np.random.default_rng(7)
    t = random_rods(rng, 200, H=40.0, length=4.0)
    a = analyse(t, n_boot=0)
    assert a.profiles["phi_z"].err is None and not a.layers["side"].errors
    assert a.phi_inf_err == a.phi_inf_err_slabs is not None  # the slab estimate, as before
    assert np.isfinite(a.S_err) and a.profiles["S_z"].err is not None
    s = a.summary()
    assert s["bootstrap_resamples"] == 0 and "side_C_err" not in s
    with pytest.raises(InputError, match="one resample gives no spread"):
        analyse(t, n_boot=1)
    with pytest.raises(InputError, match="whole number"):
        analyse(t, n_boot=-3)


def test_standard_errors_leave_out_undefined_resamples():
    values = {"x": np.array([1.0, 2.0, np.nan, 3.0]), "v": np.array([[1.0, 5.0], [3.0, np.nan], [5.0, 5.0],
                                                                      [7.0, np.nan]])}
    err = standard_errors(values)
    assert err["x"] == pytest.approx(1.0)
    assert err["v"][0] == pytest.approx(np.std([1, 3, 5, 7], ddof=1)) and err["v"][1] == 0.0
    assert np.isnan(standard_errors({"y": np.array([1.0, np.nan])})["y"])
    # a statistic with no value on a resample is skipped
    got = bootstrap(lambda w: None if w[0] == 0 else {"w0": w[0]}, 5, 50, seed=1)
    assert 0 < len(got["w0"]) < 50 and np.all(got["w0"] > 0)


@pytest.mark.slow
def test_layer_and_phi_inf_errors_match_the_scatter_over_independent_tables():
    # the whole chain (profiles, fits, delta_L, C) on independent tables: the mean
    # bootstrap error against the scatter of the values themselves
    rng = np.random.default_rng(21)
    vals, errs = [], []
    for _ in range(40):
        t = random_rods(rng, 800, length=3.0)
        a = analyse(t, n_boot=100)
        s = a.summary()
        keys = ("phi_inf", "side_C_excess", "nearest_C_excess", "side_delta_phi_over_phi_inf")
        vals.append([s[k] for k in keys])
        errs.append([s[f"{k}_err"] for k in keys])
    vals, errs = np.array(vals), np.array(errs)
    # 40 tables know a standard deviation to about 11 %
    np.testing.assert_allclose(np.sqrt(np.mean(errs**2, axis=0)), vals.std(0, ddof=1), rtol=0.3)
