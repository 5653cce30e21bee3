"""Matching two rod tables (xraypack.compare) against constructed truths."""

import numpy as np
import pytest

from xraypack.compare import format_summary, match_rods
from xraypack.errors import InputError
from xraypack.rodtable import RodTable


def _table(centers, axes=None, lengths=10.0, diameters=1.0):
    centers = np.asarray(centers, float)
    n = len(centers)
    axes = np.tile([0, 0, 1.0], (n, 1)) if axes is None else axes
    return RodTable(centers=centers, axes=axes, lengths=np.full(n, lengths) if np.isscalar(lengths) else lengths,
                    diameters=np.full(n, diameters), shape="cylinder", container_radius=50,
                    container_height=50, source="synthetic")


def test_identical_tables_match_perfectly(rng):
    t = _table(rng.uniform(-20, 20, (30, 3)) + [0, 0, 25], rng.normal(size=(30, 3)))
    s = match_rods(t, t).summary()
    assert s["recall"] == 1 and s["precision"] == 1
    assert s["center_p95"] == 0 and s["axis_p95_deg"] < 1e-5 and s["length_median_rel"] == 0


def test_known_shift_angle_and_length():
    truth = _table([[0, 0, 10], [20, 0, 10]])
    ang = np.radians(3.0)
    # second rod's axis tilted by 3 degrees and given with the opposite sign
    found = _table([[0.5, 0, 10], [20, 0.2, 10]], axes=[[0, 0, 1], [-np.sin(ang), 0, -np.cos(ang)]],
                   lengths=np.array([11.0, 9.0]))
    m = match_rods(truth, found)
    order = np.argsort(m.truth_index)
    assert np.allclose(m.center_error[order], [0.5, 0.2])
    assert np.allclose(m.axis_error_deg[order], [0.0, 3.0], atol=1e-6)
    assert np.allclose(m.length_error[order], [0.1, -0.1])


def test_gate_and_one_to_one():
    truth = _table([[0, 0, 10], [30, 0, 10]])
    # two candidates near the first rod, one too far from the second (gate L/4 = 2.5)
    found = _table([[0.3, 0, 10], [0.1, 0, 10], [33.0, 0, 10]])
    m = match_rods(truth, found)
    assert m.n_matched == 1 and m.recall == 0.5 and m.precision == pytest.approx(1 / 3)
    assert m.center_error[0] == pytest.approx(0.1)  # the nearer candidate wins
    assert match_rods(truth, found, gate=4.0).n_matched == 2


def test_assignment_is_global_not_greedy():
    # Greedy nearest matching would pair t0-f0 (0.9) and leave t1 unmatched (f1 is 2.6 from t1 > gate);
    # the optimal one-to-one assignment pairs t0-f1 and t1-f0.
    truth = _table([[0, 0, 10], [1.8, 0, 10]])
    found = _table([[0.9, 0, 10], [-1.0, 0, 10]])
    m = match_rods(truth, found, gate=2.0)
    assert m.n_matched == 2


def test_empty_and_bad_gate():
    t = _table([[0, 0, 10]])
    empty = t.subset(np.zeros(1, bool))
    assert match_rods(t, empty).recall == 0
    with pytest.raises(InputError):
        match_rods(t, t, gate=0)
    assert "recall" in format_summary(match_rods(t, t).summary(0.1))


def test_matching_is_the_global_assignment_and_scales_with_the_rods():
    # The pairs are solved group by group (rods linked by pairs within the gate); the result
    # must be the dense global assignment's: as many pairs, the same summed distance.
    from scipy.optimize import linear_sum_assignment

    from xraypack.compare import _assign

    rng = np.random.default_rng(3)
    for _ in range(50):
        n, m = rng.integers(1, 40, size=2)
        tc, fc, gate = rng.uniform(0, 4, (n, 3)), rng.uniform(0, 4, (m, 3)), rng.uniform(0.3, 1.5)
        d = np.linalg.norm(tc[:, None] - fc[None], axis=2)
        cost = np.where(d <= gate, d, 1e6 * gate)
        r, c = linear_sum_assignment(cost)
        ok = cost[r, c] <= gate
        ti, fi = _assign(tc, fc, gate)
        assert len(ti) == ok.sum() and len(set(ti)) == len(ti) and len(set(fi)) == len(fi)
        assert d[ti, fi].sum() == pytest.approx(d[r[ok], c[ok]].sum(), abs=1e-9)
    # 60 000 rods: a dense cost matrix would take 80 GiB
    tc = rng.uniform(0, 100, (60_000, 3))
    ti, fi = _assign(tc, tc + rng.normal(0, 0.02, tc.shape), 0.5)
    o = np.argsort(ti)
    assert len(ti) == 60_000 and np.array_equal(ti[o], fi[o])   # each rod with its own perturbed copy
