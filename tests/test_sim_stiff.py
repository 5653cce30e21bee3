"""The simulator's stiff corners: nearly spherical rods, the rigid core in containers, doubtful results."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import sim
from sim.contacts import _witnesses, balanced_core
from sim.energy import lever_arm
from sim.minimise import Tolerances, cg
from sim.protocol import jam_status
from sim.scene import Scene

_NO_PAIRS = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros((0, 3)), 0)


def _pairs(pi, pj):
    pi = np.asarray(pi, dtype=np.int64)
    return pi, np.asarray(pj, dtype=np.int64), np.zeros((len(pi), 3)), len(pi)


def _tilted(z_lo, z_hi, h):
    """Centre and axis of a rod in the x-z plane whose axis ends are at heights z_lo and z_hi."""
    dz = 0.5 * (z_hi - z_lo)
    u = np.array([math.sqrt(h * h - dz * dz), 0.0, dz]) / h
    return np.array([[0.0, 0.0, 0.5 * (z_lo + z_hi)]]), u[None, :]


def test_the_lever_arm_is_the_half_length_but_never_less_than_the_radius():
    assert lever_arm(3.0, 2.0) == 3.0  # alpha = 4: the axis end
    assert lever_arm(1e-4, 2.0) == 1.0  # a near sphere: the radius
    sc = Scene(4, 1.0001, box=5.0)
    sc.set_radius(0.5)
    assert sc.lever == 0.5 and sc.h == pytest.approx(5e-5)


def test_a_sphere_between_floor_and_lid_is_held_and_one_on_the_floor_rattles():
    x = np.array([[0.0, 0.0, 0.475]])
    u = np.array([[0.0, 0.0, 1.0]])
    core, z = balanced_core(x, u, 0.0, 1.0, _NO_PAIRS, walls=(2.0, 0.95))
    assert core.tolist() == [True] and z == 2.0  # floor and lid
    core, z = balanced_core(x, u, 0.0, 1.0, _NO_PAIRS, walls=(2.0, 4.0))
    assert core.tolist() == [False] and math.isnan(z)


def test_a_flat_rod_in_a_sandwich_is_held_and_a_tilted_one_is_turned_by_a_couple():
    h = 1.0  # alpha = 2, diameter 1
    x = np.array([[0.0, 0.0, 0.475]])
    flat = np.array([[1.0, 0.0, 0.0]])
    core, z = balanced_core(x, flat, h, 1.0, _NO_PAIRS, walls=(3.0, 0.95), lever=lever_arm(h, 1.0))
    assert core.tolist() == [True] and z == 4.0  # both ends on the floor and the lid
    # low end on the floor only, high end on the lid only: the two forces balance, their torques do not
    x, u = _tilted(0.3, 0.6, h)
    core, _ = balanced_core(x, u, h, 1.0, _NO_PAIRS, walls=(3.0, 0.95), lever=lever_arm(h, 1.0))
    assert core.tolist() == [False]


def test_a_near_sphere_is_held_by_a_couple_its_torque_cannot_feel():
    # the same tilted sandwich for a rod of alpha 1.0001: the couple's arm is 1e-4 of the radius
    h = 1e-4 * 0.5
    x, u = _tilted(0.5 - 1e-5, 0.5 + 1e-5, h)  # low end on the floor only, high end on the lid only
    core, z = balanced_core(x, u, h, 1.0, _NO_PAIRS, walls=(3.0, 1.0 - 5e-6), lever=lever_arm(h, 1.0))
    assert core.tolist() == [True] and z == 2.0


def test_parallel_rods_side_by_side_touch_along_a_line():
    h = 1.5
    x = np.array([[0.0, 0.0, 0.0], [0.0, 0.9, 0.0]])
    u = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    rows, normals = _witnesses(x, u, h, 1.0, *_pairs([0], [1]), False, 0.0, 0.0)
    # the closest approach and all four axis ends, every one 0.9 apart, pushing along y
    assert len(rows) == 5 and rows[:, 5].sum() == 1
    np.testing.assert_allclose(normals, np.tile([0.0, 1.0, 0.0], (5, 1)), atol=1e-15)
    crossed = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    rows, _ = _witnesses(x, crossed, h, 1.0, *_pairs([0], [1]), False, 0.0, 0.0)
    assert len(rows) == 1  # a point contact


def test_jam_status_names_each_doubt():
    assert jam_status("ok", 0.93) == "ok"
    assert jam_status("ok (check series: the final one failed: ...)", 1.0) == "ok"
    failed = jam_status("failed: 1 relaxed jammed over-compressed states (3 needed)", 0.95)
    assert failed.startswith("doubtful: the phi_J fit failed")
    empty = jam_status("ok", 0.0)
    assert empty.startswith("doubtful: only 0 % of the rods are held in force balance")
    both = jam_status("unreliable: delta at its bound", float("nan"))
    assert both.startswith("doubtful: the phi_J fit is unreliable") and both.count(";") == 1
    assert "only none of the rods" in both
    assert jam_status("ok", 1.0, unjams=True).startswith("doubtful: the state written loses its energy")


def _core_share(table, scale: float = 1.0) -> float:
    """Rigid-core share of the rods of a cylinder table, with every rod scaled by `scale` about its centre."""
    alpha = table.lengths[0] / table.diameters[0]
    sc = Scene(table.n, alpha, radius=table.container_radius, height=table.container_height)
    sc.set_radius(0.5 * scale * table.diameters[0])
    x, u = table.centers.copy(), table.axes.copy()
    sc.energy(x, u)
    nl = sc.neighbours
    core, _ = balanced_core(x, u, sc.h, sc.sigma, (nl.pi, nl.pj, nl.shift, nl.npairs),
                            walls=(sc.radius, sc.height), lever=sc.lever)
    return float(core.mean())


def test_a_quick_jam_in_a_cylinder_is_held_and_the_same_rods_shrunk_by_1_percent_are_not():
    # The quick verdicts end on a state balanced to about 1 % of each rod's load (median 0.9 %), and a
    # lightly loaded rod (3 % of the mean load) to 22 % of its own. Judged against its own load it was a
    # rattler, and its removal emptied the core by the cascade: 0 %, doubtful, for a jammed packing
    # (strict verdicts: the same phi_J, 98 %). At the state's force scale it is balanced.
    r = sim.jam(4.0, 60, radius=2.0, height=4.0, seed=0)
    m = r.table.meta
    assert m["verdicts"] == "quick" and m["minimiser"] == "cg"
    assert m["rigid_core"] > 0.7 and m["jam_status"] == "ok"
    assert m["rigid_core"] == pytest.approx(_core_share(r.table))
    # relaxed again by CG to force balance, it stays jammed
    assert m["e_per_n_recheck"] >= sim.Options().e_jam
    # shrunk by 1 %, every contact opens (the overlaps were ~1e-6 diameters): nothing is held
    shrunk = _core_share(r.table, 0.99)
    assert shrunk == 0.0
    assert jam_status(m["fit_status"], shrunk).startswith("doubtful: only 0 % of the rods")


def test_a_run_cut_short_says_it_is_doubtful():
    # relaxations of 20 iterations cannot converge (conjugate gradients relax these
    # 8 spheres in about 60): no over-compressed state counts for the fit
    with pytest.warns(UserWarning, match="doubtful: the phi_J fit failed"):
        r = sim.jam(1.0, 8, radius=1.0, height=2.0, seed=0, max_iter=20, extend=0)
    m = r.table.meta
    assert m["jam_status"].startswith("doubtful") and m["fit_status"].startswith("failed")
    assert r.phi_j == r.phi_j_bisection


def test_near_spheres_jam_at_the_sphere_fraction():
    # In the same container phi_J must leave the sphere value continuously: rods of alpha 1.0001
    # are spheres to 1e-4 of their radius. With the axis end as the lever of the rotations they
    # jammed at 0.39 against 0.54 (150 rods, R 3, H 6).
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        spheres = sim.jam(1.0, 40, radius=2.0, height=3.0, seed=0)
        rods = sim.jam(1.0001, 40, radius=2.0, height=3.0, seed=0)
    assert abs(rods.phi_j - spheres.phi_j) < 0.01
    # both are jammed: nearly every rod is held in force balance
    assert spheres.table.meta["rigid_core"] > 0.7 and rods.table.meta["rigid_core"] > 0.7


@pytest.mark.slow
@pytest.mark.parametrize("alpha", [1.0001, 1.001, 1.01])
def test_near_spheres_jam_at_the_sphere_fraction_in_the_audited_container(alpha):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        spheres = sim.jam(1.0, 150, radius=3.0, height=6.0, seed=0)
        rods = sim.jam(alpha, 150, radius=3.0, height=6.0, seed=0)
    assert abs(rods.phi_j - spheres.phi_j) < 0.01
    assert rods.table.meta["rigid_core"] > 0.8


@pytest.mark.slow
def test_a_stalled_fire_jam_loses_its_energy_when_relaxed_again():
    # FIRE stalls on this start before force balance and calls the state jammed; conjugate
    # gradients at the same phi take its energy below e_jam: it was not jammed
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = sim.jam(4.0, 60, radius=3.0, height=6.0, seed=0, minimiser="fire")
    m, t = r.table.meta, r.table
    e_jam = sim.Options().e_jam
    assert m["e_per_n"] >= e_jam and m["e_per_n_recheck"] < e_jam
    assert m["jam_status"].startswith("doubtful") and "loses its energy when relaxed again" in m["jam_status"]
    sc = Scene(60, 4.0, radius=3.0, height=6.0)
    sc.set_radius(0.5 * t.diameters[0])
    res = cg(sc, t.centers, t.axes, Tolerances(e_stop=e_jam, jam_test=False, max_iter=20000))
    assert res.e_per_n < e_jam
