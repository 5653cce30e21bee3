"""Compiled minimiser loops (sim.loops) against the Python loops they replace."""

from __future__ import annotations

import numpy as np
import pytest

from sim.minimise import Tolerances, cg, cg_py, fire, fire_py, minimise
from sim.protocol import _initial_state
from sim.scene import Scene


def _start(n, alpha, phi, seed, **geom):
    sc = Scene(n, alpha, **geom)
    x, u = _initial_state(sc, np.random.default_rng(seed))
    sc.set_phi(phi)
    return sc, x, u


@pytest.mark.parametrize("alpha, n, phi, geom", [
    (1.0, 8, 0.5, dict(radius=1.0, height=2.0)),   # over-compressed spheres: a finite minimum
    (1.0, 24, 0.5, dict(box=4.0)),                 # periodic, relaxes to zero
    (4.0, 24, 0.5, dict(box=6.0)),                 # rods, periodic
    (4.0, 12, 0.6, dict(radius=1.2, height=2.4)),  # rods against the walls, jammed
])
def test_compiled_fire_follows_the_python_loop(alpha, n, phi, geom):
    sc, x, u = _start(n, alpha, phi, 1, **geom)
    tol = Tolerances(max_iter=3000)
    ref = fire_py(sc, x, u, tol, callback=lambda it, e: None)
    ev0, builds0 = sc.evaluations, sc.neighbours.builds
    got = fire(sc, x, u, tol)
    assert got.status == ref.status
    assert got.evaluations == sc.evaluations - ev0 and sc.neighbours.builds >= builds0
    # same trajectory up to the order of summation of dot products
    assert abs(got.iterations - ref.iterations) <= max(5, ref.iterations // 50)
    assert got.energy == pytest.approx(ref.energy, rel=1e-6, abs=1e-14 * n)
    if ref.energy > 1e-10:  # a finite minimum: the same one
        np.testing.assert_allclose(got.x, ref.x, atol=1e-6)
        np.testing.assert_allclose(got.u, ref.u, atol=1e-6)
    # the list the loop left behind is the list of its final state
    e_scene, _, _ = sc.energy(got.x.copy(), got.u.copy())
    assert e_scene == pytest.approx(got.energy, rel=1e-12, abs=1e-300)


@pytest.mark.parametrize("alpha, n, phi, geom, one_end", [
    (1.0, 8, 0.5, dict(radius=1.0, height=2.0), True),    # over-compressed spheres: one (flat) minimum
    (1.0, 24, 0.5, dict(box=4.0), True),                  # periodic, relaxes to zero
    (4.0, 24, 0.5, dict(box=6.0), True),                  # rods, periodic, to zero
    (4.0, 12, 0.6, dict(radius=1.2, height=2.4), False),  # rods against the walls: many minima
])
def test_compiled_cg_follows_the_python_loop(alpha, n, phi, geom, one_end):
    sc, x, u = _start(n, alpha, phi, 1, **geom)
    # the first iterations: the same steps up to rounding
    ref = cg_py(sc, x, u, Tolerances(max_iter=10), callback=lambda it, e: None)
    got = cg(sc, x, u, Tolerances(max_iter=10))
    assert got.evaluations == ref.evaluations
    assert got.energy == pytest.approx(ref.energy, rel=1e-12, abs=1e-14 * n)
    np.testing.assert_allclose(got.x, ref.x, atol=1e-11)
    np.testing.assert_allclose(got.u, ref.u, atol=1e-11)
    if not one_end:  # rounding sends the two to different minima after a while
        return
    # the whole run: the same end (CG amplifies rounding, which differs with the
    # CPU's vector width, so after the first steps the paths part: 47 against 53
    # iterations on one machine, equal on another; minima can be flat, so only
    # the status, the energy and the iteration count within a quarter are compared)
    tol = Tolerances(max_iter=400)
    ref = cg_py(sc, x, u, tol, callback=lambda it, e: None)
    ev0 = sc.evaluations
    got = cg(sc, x, u, tol)
    assert got.status == ref.status
    assert got.evaluations == sc.evaluations - ev0
    assert abs(got.iterations - ref.iterations) <= max(5, ref.iterations // 4)
    assert got.energy == pytest.approx(ref.energy, rel=1e-6, abs=1e-14 * n)
    e_scene, _, _ = sc.energy(got.x.copy(), got.u.copy())
    assert e_scene == pytest.approx(got.energy, rel=1e-12, abs=1e-300)


def test_compiled_fire_rebuilds_the_list_when_rods_move_far():
    # start with a list built far away: the loop must rebuild before it trusts it
    sc, x, u = _start(24, 4.0, 0.5, 3, box=6.0)
    far_x = np.mod(x + 1.7, 6.0)
    sc.neighbours.update(far_x, u, sc.h, sc.sigma)
    got = fire(sc, x, u, Tolerances(max_iter=1))
    ref_sc, _, _ = _start(24, 4.0, 0.5, 3, box=6.0)
    e_ref, _, _ = ref_sc.energy(x.copy(), u.copy())
    e0 = fire(ref_sc, x, u, Tolerances(max_iter=1)).energy
    assert got.energy == e0 and e_ref > 0


def test_compiled_fire_is_deterministic():
    sc, x, u = _start(24, 4.0, 0.55, 5, box=6.0)
    a = fire(sc, x, u, Tolerances(max_iter=2000))
    sc2, _, _ = _start(24, 4.0, 0.55, 5, box=6.0)
    b = fire(sc2, x, u, Tolerances(max_iter=2000))
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u, b.u)
    assert a.energy == b.energy and a.iterations == b.iterations


def test_extend_carries_an_unjammed_relaxation_to_zero():
    # periodic rods at phi 0.2 relax to zero in ~300 iterations; 74 are not enough
    sc, x, u = _start(64, 16.0, 0.2, 2, box=12.0)
    tol = Tolerances(max_iter=74, jam_test=False)
    short = minimise(sc, x, u, tol, method="fire")
    full = minimise(sc, x, u, Tolerances(max_iter=20000, jam_test=False), method="fire")
    longer = minimise(sc, x, u, tol, method="fire", extend=50)
    assert short.status == "max_iter" and short.e_per_n > 1e-6
    assert full.status == "zero"
    # the extended run is the full one, carried on past max_iter without a restart
    assert longer.status == "zero" and longer.iterations == full.iterations
    cg_longer = minimise(sc, x, u, Tolerances(max_iter=400, jam_test=False), method="cg", extend=50)
    assert cg_longer.e_per_n < 1e-16


def test_extend_stops_where_a_jammed_energy_levels_off():
    # rods against the walls at phi 0.6: a finite minimum; the energy stops halving
    sc, x, u = _start(12, 4.0, 0.6, 1, radius=1.2, height=2.4)
    tol = Tolerances(max_iter=400, e_rel=0.0, f_rel=0.0, f_abs=0.0, jam_test=False)
    ref = minimise(sc, x, u, Tolerances(max_iter=20000), method="fire")
    short = minimise(sc, x, u, tol, method="fire")
    got = minimise(sc, x, u, tol, method="fire", extend=1000)
    assert ref.e_per_n > 1e-6 and short.status == "max_iter"
    # the last 100 iterations before max_iter did not halve E: stopped there, no further
    assert got.status == "max_iter" and got.iterations == 400 and got.energy == short.energy
    assert got.energy == pytest.approx(ref.energy, rel=0.1)  # levelling off near the minimum
