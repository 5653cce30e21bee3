"""The jamming protocol: exact small cases, valid packings, stiff cases, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

import sim
from sim.geometry import segment_distance
from xraypack.errors import InputError
from xraypack.rodtable import RodTable

# The packing returned is the jammed end of a bracket of relative width
# phi_tol (default 1e-4): a growth of the rods by ~phi_tol / 3, which moves a
# tip by up to phi_tol L / 6. Overlaps are checked against phi_tol L.
OVERLAP_TOL = sim.Options().phi_tol


def _max_overlap(table: RodTable) -> float:
    """Largest pair overlap over the rod length, all pairs, independent of the simulator's lists."""
    c, u, h = table.centers, table.axes, table.segment_half_lengths()
    sigma = table.diameters[0]
    box = float(table.meta["box_size"]) if table.is_periodic else None
    worst = 0.0
    for i in range(table.n):
        for j in range(i + 1, table.n):
            r = c[j] - c[i]
            if box is not None:
                r = r - box * np.round(r / box)
            d, _, _ = segment_distance(np.zeros(3), u[i], h[i], r, u[j], h[j])
            worst = max(worst, (sigma - d) / table.lengths[0])
    return worst


def _max_wall_overlap(table: RodTable) -> float:
    """Largest penetration of a rod into side wall, floor or lid, over the rod length."""
    a = 0.5 * table.diameters[0]
    ends = np.concatenate(table.endpoints())
    rho = np.hypot(ends[:, 0], ends[:, 1])
    gap = np.minimum.reduce([table.container_radius - rho, ends[:, 2], table.container_height - ends[:, 2]])
    return float(np.max(a - gap) / table.lengths[0])


def test_two_spheres_in_a_cylinder_jam_on_the_diagonal():
    # contact along the diagonal: (2(R - a))^2 + (H - 2a)^2 = (2a)^2
    radius, height = 1.0, 1.5
    a_exact = (14 - math.sqrt(96)) / 8
    phi_exact = 2 * 4 / 3 * math.pi * a_exact**3 / (math.pi * radius**2 * height)
    for minimiser in ("cg", "fire"):
        res = sim.jam(1.0, 2, radius=radius, height=height, minimiser=minimiser)
        assert res.phi_j == pytest.approx(phi_exact, rel=1e-6)
        assert res.phi_j_bisection == pytest.approx(phi_exact, rel=2e-5)
        assert res.table.diameters[0] / 2 == pytest.approx(a_exact, rel=1e-5)
        assert res.delta == pytest.approx(2.0, abs=0.05)


def test_one_rod_jams_along_the_container_diagonal():
    alpha, radius, height = 4.0, 1.0, 3.0
    a_exact = brentq(lambda a: (2 * (alpha - 1) * a) ** 2 - (2 * (radius - a)) ** 2 - (height - 2 * a) ** 2,
                     1e-6, 0.5)
    h_exact = (alpha - 1) * a_exact
    phi_exact = math.pi * a_exact**2 * (2 * h_exact + 4 / 3 * a_exact) / (math.pi * radius**2 * height)
    res = sim.jam(alpha, 1, radius=radius, height=height, allow_spanning=True, phi_tol=1e-5)
    assert res.phi_j == pytest.approx(phi_exact, rel=1e-6)
    t = res.table
    assert t.lengths[0] == pytest.approx(2 * alpha * a_exact, rel=1e-5)
    assert abs(t.axes[0, 2]) == pytest.approx((height - 2 * a_exact) / (2 * h_exact), rel=1e-5)
    assert _max_wall_overlap(t) < OVERLAP_TOL
    # without the explicit permission a single rod longer than the container is refused
    with pytest.raises(InputError, match="cannot fit"):
        sim.jam(alpha, 1, radius=radius, height=height)


def test_cg_and_fire_agree_on_a_small_system():
    # eight spheres in a short cylinder have one jammed packing
    kw = dict(radius=1.0, height=2.0, seed=0)
    cg = sim.jam(1.0, 8, minimiser="cg", **kw)
    fire = sim.jam(1.0, 8, minimiser="fire", **kw)
    other_seed = sim.jam(1.0, 8, minimiser="cg", radius=1.0, height=2.0, seed=1)
    assert cg.phi_j == pytest.approx(fire.phi_j, rel=1e-8)
    assert cg.phi_j == pytest.approx(other_seed.phi_j, rel=1e-8)


def test_spheres_match_the_segment_code_path():
    kw = dict(radius=1.0, height=2.0, seed=3)
    spheres = sim.jam(1.0, 8, **kw)
    segments = sim.jam(1.0, 8, kernel="segment", **kw)
    assert spheres.phi_j == pytest.approx(segments.phi_j, rel=1e-8)
    assert spheres.table.meta["e_per_n"] == pytest.approx(segments.table.meta["e_per_n"], rel=1e-3)
    # The runs end on states unloaded to E/N ~ 1e-10, where a contact can be
    # open or closed by rounding; on one configuration both kernels count the same.
    t = segments.table
    counts = []
    for kernel in (True, False):
        sc = sim.Scene(8, 1.0, radius=1.0, height=2.0, sphere_kernel=kernel)
        sc.set_radius(t.diameters[0] / 2)
        counts.append(sc.contacts(t.centers.copy(), t.axes.copy()))
    np.testing.assert_array_equal(counts[0], counts[1])
    assert counts[1].sum() / 8 == t.meta["contact_number"]


@pytest.mark.parametrize("alpha, n, geom", [
    (1.0, 24, dict(box=4.0)),
    (2.0, 12, dict(radius=1.2, height=2.0)),
    (4.0, 24, dict(box=6.0)),
])
def test_jammed_packing_is_valid(alpha, n, geom):
    res = sim.jam(alpha, n, seed=2, **geom)
    t = res.table
    assert t.shape == "spherocylinder" and t.source == "simulation" and t.units == "arbitrary"
    assert t.n == n
    np.testing.assert_allclose(t.lengths / t.diameters, alpha, rtol=1e-12)
    # phi in the metadata is the table's own packing fraction, and close to phi_J
    assert t.meta["phi"] == t.packing_fraction()
    assert t.meta["phi"] == pytest.approx(res.phi_j, rel=1e-4)
    assert 0.2 < res.phi_j < 0.75
    assert _max_overlap(t) < OVERLAP_TOL
    if t.is_periodic:
        assert t.meta["geometry"] == "periodic_box" and t.meta["box_size"] == geom["box"]
        assert np.all((t.centers[:, :2] >= -geom["box"] / 2) & (t.centers[:, :2] < geom["box"] / 2))
        assert np.all((t.centers[:, 2] >= 0) & (t.centers[:, 2] < geom["box"]))
    else:
        assert _max_wall_overlap(t) < OVERLAP_TOL
        assert t.meta["L_over_R"] == pytest.approx(t.lengths[0] / geom["radius"])
    # jammed: the over-compressed energies grow like (phi - phi_J)^2
    assert t.meta["fit_status"].startswith("ok")
    assert res.delta == pytest.approx(2.0, abs=0.35)
    assert np.all(np.diff(res.series[:, 1]) > 0)
    assert set(res.stages) == {"growth", "bisection", "compression", "fit", "recheck"}
    assert res.seconds >= sum(res.stages.values()) * 0.99


@pytest.mark.parametrize("alpha, n, seed, geom", [
    (4.0, 24, 1, dict(box=6.0)),
    (2.0, 12, 0, dict(radius=1.2, height=2.0)),
])
def test_a_tighter_phi_tol_refines_the_same_packing(alpha, n, seed, geom):
    # below coarse_tol the path does not depend on phi_tol: the tight bracket
    # (an independent measure) must hold the default run's phi_J
    default = sim.jam(alpha, n, seed=seed, minimiser="fire", **geom)
    tight = sim.jam(alpha, n, seed=seed, minimiser="fire", phi_tol=1e-7, **geom)
    lo_hi = tight.phi_j_bisection * (1 - 1e-7), tight.phi_j_bisection * (1 + 1e-7)
    assert default.table.meta["fit_status"].startswith("ok")
    assert default.phi_j == pytest.approx(tight.phi_j_bisection, rel=2e-6)
    assert lo_hi[0] <= tight.phi_j <= lo_hi[1]  # the fit is kept inside the bracket
    # and the default bracket holds the tight one
    assert abs(default.phi_j_bisection - tight.phi_j_bisection) < 1e-4 * tight.phi_j


def test_written_table_round_trips(tmp_path):
    res = sim.jam(1.5, 6, radius=1.0, height=1.5, seed=4)
    path = res.table.write(tmp_path / "rods.csv")
    back = RodTable.read(path)
    np.testing.assert_array_equal(back.centers, res.table.centers)
    assert back.meta["phi"] == back.packing_fraction()
    assert back.meta["alpha"] == 1.5 and back.meta["seed"] == "4"


def test_the_packing_does_not_depend_on_the_threads():
    import numba

    # small: two threads beside CI's other test worker oversubscribe the cores
    one = sim.jam(4.0, 24, radius=1.25, height=2.5, seed=2, threads=1)
    more = sim.jam(4.0, 24, radius=1.25, height=2.5, seed=2, threads=2)
    assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS  # restored after the run
    assert one.phi_j == more.phi_j
    np.testing.assert_array_equal(one.table.centers, more.table.centers)
    np.testing.assert_array_equal(one.table.axes, more.table.axes)


def test_deterministic_for_a_seed():
    a = sim.jam(2.0, 6, radius=1.0, height=1.5, seed=7)
    b = sim.jam(2.0, 6, radius=1.0, height=1.5, seed=7)
    np.testing.assert_array_equal(a.table.centers, b.table.centers)
    assert a.phi_j == b.phi_j


def test_over_compressed_start_is_decompressed_to_the_same_bracket():
    # CG: FIRE's inertia carries the squeezed spheres into another (also
    # force-balanced) packing that jams at 0.379
    kw = dict(radius=1.0, height=2.0, seed=0, minimiser="cg")
    normal = sim.jam(1.0, 8, **kw)
    squeezed = sim.jam(1.0, 8, phi_start=0.6, **kw)  # far above phi_J = 0.42
    assert squeezed.phi_j == pytest.approx(normal.phi_j, rel=1e-6)


def test_rods_nearly_spanning_the_container():
    # L ~ 2R: each rod lies across the tube
    res = sim.jam(4.0, 6, radius=1.0, height=3.0, seed=1, allow_spanning=True)
    t = res.table
    assert 0.8 < t.lengths[0] / (2 * t.container_radius) < 1.3
    assert _max_overlap(t) < OVERLAP_TOL
    assert _max_wall_overlap(t) < OVERLAP_TOL


def test_alpha_64_rods():
    res = sim.jam(64.0, 3, radius=1.0, height=1.0, seed=0, allow_spanning=True)
    t = res.table
    assert t.lengths[0] / t.diameters[0] == pytest.approx(64.0)
    assert _max_overlap(t) < OVERLAP_TOL
    assert _max_wall_overlap(t) < OVERLAP_TOL


def _force_balance(table: RodTable) -> float:
    """Largest net force or torque on a rod (times the diameter) over the mean contact force sqrt(2E/N)."""
    from sim.scene import Scene

    scene = Scene(table.n, table.lengths[0] / table.diameters[0], box=float(table.meta["box_size"]))
    scene.set_radius(0.5 * table.diameters[0])
    e, gx, gq = scene.energy(table.centers.copy(), table.axes)
    f = np.sqrt(np.sum(gx**2, axis=1) + np.sum(gq**2, axis=1))
    return float(scene.sigma * f.max() / math.sqrt(2.0 * e / table.n))


def test_strict_verdicts_balance_a_packing_the_quick_ones_leave_unbalanced():
    # The quick verdicts take this packing's decrease levelling off for
    # jamming: its returned state is 8 % of a contact force from balance and
    # its series cannot be fitted. With strict verdicts the jammed end is in
    # force balance (to f_jam) and the series fits with delta = 2 (harmonic).
    # (Not a rule for large N: there relaxations next to phi_J can run out
    # of iterations unbalanced, counted in meta 'undecided'.) Run with FIRE:
    # with CG the strict jammed end of this start is 0.45 % of a contact
    # force from balance.
    quick = sim.jam(2.0, 32, box=5.0, seed=1, minimiser="fire")
    strict = sim.jam(2.0, 32, box=5.0, seed=1, strict=True, minimiser="fire")
    assert strict.table.meta["verdicts"] == "strict" and quick.table.meta["verdicts"] == "quick"
    assert _force_balance(strict.table) < sim.Options().f_jam
    assert _force_balance(quick.table) > 100 * sim.Options().f_jam
    for r in (quick, strict):  # the table says the same
        assert r.table.meta["force_balance"] == pytest.approx(_force_balance(r.table), rel=1e-6)
    assert strict.table.meta["fit_status"] == "ok"
    assert strict.delta == pytest.approx(2.0, abs=0.05)
    # the same packing path, judged better: a phi_J at most a little higher
    assert 0.0 <= strict.phi_j - quick.phi_j < 0.01 * quick.phi_j
    assert _max_overlap(strict.table) < OVERLAP_TOL


def test_annealing_shakes_a_quenched_packing_denser():
    # Shaking a jammed state by 0.2 diameters and relaxing it again unjams
    # it when the quench stopped short of a denser jammed state. At alpha = 4
    # (N = 64, box 8, seed 0) the quench jams at 0.610; annealing climbs at
    # least one level of 1 % and jams about 2.5 % higher, still isotropic.
    quench = sim.jam(4.0, 64, box=8.0, seed=0)
    anneal = sim.jam(4.0, 64, box=8.0, seed=0, anneal=3)
    m = anneal.table.meta
    assert quench.table.meta["anneal"] == 0 and "anneal" not in quench.stages
    assert m["anneal"] == 3 and m["anneal_levels"] >= 1 and m["shakes"] >= m["anneal_levels"] + 3
    assert anneal.phi_j > 1.01 * quench.phi_j
    # the returned state is a jammed packing: overlapping, barely
    assert m["e_per_n"] >= sim.Options().e_jam
    assert _max_overlap(anneal.table) < OVERLAP_TOL
    u = anneal.table.axes
    s = np.linalg.eigvalsh(1.5 * u.T @ u / len(u) - 0.5 * np.eye(3))[-1]
    assert s < 0.25  # random axes of 64 rods: S ~ 0.1; a nematic would be > 0.5


def test_annealing_in_a_cylinder_keeps_the_rods_inside():
    # Shakes push tips through the wall; the relaxed, jammed end is inside
    # again. In this small cylinder (alpha = 4, N = 96, H = 2R) the quench
    # jams at 0.554 and annealing gives 0.559 (conjugate gradients; FIRE's
    # quench stalled at 0.523, a false jam, which made annealing look larger).
    quench = sim.jam(4.0, 96, radius=1.0, height=2.0, seed=0)
    anneal = sim.jam(4.0, 96, radius=1.0, height=2.0, seed=0, anneal=3)
    assert anneal.table.meta["anneal_levels"] >= 1
    assert anneal.phi_j > 1.005 * quench.phi_j
    assert anneal.table.meta["phi"] == pytest.approx(anneal.table.packing_fraction(), rel=1e-12)
    assert _max_overlap(anneal.table) < OVERLAP_TOL
    assert _max_wall_overlap(anneal.table) < OVERLAP_TOL


@pytest.mark.parametrize("kwargs, match", [
    (dict(alpha=0.5, n=4, box=5.0), "alpha"),
    (dict(alpha=float("nan"), n=4, box=5.0), "alpha"),
    (dict(alpha=2.0, n=0, box=5.0), "n must"),
    (dict(alpha=2.0, n=2.5, box=5.0), "n must"),
    (dict(alpha=2.0, n=4, radius=1.0), "both radius and height"),
    (dict(alpha=2.0, n=4, radius=1.0, height=2.0, box=3.0), "not both"),
    (dict(alpha=2.0, n=4, radius=-1.0, height=2.0), "radius"),
    (dict(alpha=2.0, n=1, box=5.0), "single rod"),
    (dict(alpha=2.0, n=4, box=5.0, minimiser="bfgs"), "minimiser"),
    (dict(alpha=2.0, n=4, box=5.0, tolerance=1), "unknown option"),
    (dict(alpha=2.0, n=4, box=5.0, phi_tol=-1.0), "phi_tol"),
    (dict(alpha=2.0, n=4, box=5.0, extend=-1), "extend"),
    (dict(alpha=2.0, n=4, box=5.0, attempts=1.5), "attempts"),
    (dict(alpha=2.0, n=4, box=5.0, strict="yes"), "strict"),
    (dict(alpha=2.0, n=4, box=5.0, f_jam=0.0), "f_jam"),
    (dict(alpha=2.0, n=4, box=5.0, anneal=-1), "anneal"),
    (dict(alpha=2.0, n=4, box=5.0, threads=0), "threads"),
    (dict(alpha=2.0, n=4, box=5.0, threads=True), "threads"),
    (dict(alpha=2.0, n=4, box=5.0, anneal=2, anneal_amplitude=3.0), "anneal_amplitude"),
    (dict(alpha=2.0, n=4, box=5.0, anneal=2, anneal_step=0.0), "anneal_step"),
    (dict(alpha=8.0, n=10, radius=1.0, height=1.0), "cannot fit"),
    (dict(alpha=32.0, n=20, box=5.0), "box"),
])
def test_bad_input(kwargs, match):
    alpha, n = kwargs.pop("alpha"), kwargs.pop("n")
    with pytest.raises(InputError, match=match):
        sim.jam(alpha, n, **kwargs)
