"""The default minimiser: conjugate gradients, whose jammed states stay jammed when relaxed again."""

from __future__ import annotations

import argparse
import warnings

import numpy as np
import pytest

import sim
from sim.minimise import Tolerances, cg
from sim.scene import Scene
from xraypack.commands import simulate


def _relaxed_again(r, alpha, n, **geometry):
    """E/N of the result, and after CG with steps of at most 0.01 diameter at the result's own phi."""
    sc = Scene(n, alpha, **geometry)
    sc.set_phi(r.table.meta["phi"])
    x, u = r.table.centers, r.table.axes
    e0, _, _ = sc.energy(x.copy(), u)
    res = cg(sc, x, u, Tolerances(e_stop=1e-22, jam_test=False, max_iter=20000), max_step=0.01 * sc.sigma)
    return e0 / n, res.e_per_n


def test_the_default_minimiser_is_cg_in_the_library_and_the_command():
    parser = argparse.ArgumentParser()
    simulate.add_arguments(parser)
    assert parser.parse_args(["--alpha", "2", "--n", "6", "-o", "x.csv"]).minimiser == "cg"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = sim.jam(2.0, 6, radius=1.0, height=1.5, seed=7)
    assert r.table.meta["minimiser"] == "cg"
    # jammed: relaxing the written state again, in small steps at the same phi, keeps its energy
    e, e_again = _relaxed_again(r, 2.0, 6, radius=1.0, height=1.5)
    assert e > 1e-16 and e_again > 0.1 * e


@pytest.mark.slow
def test_the_alpha_4_cylinder_jams_with_every_rod_in_the_core():
    # With FIRE this start stalled and "jammed" at 0.5251 with no rod in force
    # balance; CG relaxed that state at the same phi to E/N = 4e-20.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = sim.jam(4.0, 60, radius=3.0, height=6.0, seed=0)
    m = r.table.meta
    assert m["jam_status"] == "ok" and m["rigid_core"] > 0.9
    assert 0.53 < r.phi_j < 0.55
    e, e_again = _relaxed_again(r, 4.0, 60, radius=3.0, height=6.0)
    assert e > 1e-16 and e_again > 0.1 * e
    assert np.isfinite(r.delta)
