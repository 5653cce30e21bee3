"""Rigid core of a contact network: exact graphs, and a jammed sphere packing."""

from __future__ import annotations

import itertools
import math

import pytest

import sim
from sim.contacts import rigid_core


def _complete(nodes):
    pairs = list(itertools.combinations(nodes, 2))
    return [p[0] for p in pairs], [p[1] for p in pairs]


def test_complete_graph_of_seven_rods_is_rigid_and_of_six_is_not():
    pi, pj = _complete(range(7))  # every rod has 6 contacts: enough for 5 degrees of freedom
    core, z = rigid_core(pi, pj, 7, need=6)
    assert core.all() and z == 6.0
    pi, pj = _complete(range(6))  # 5 contacts each: all rattle
    core, z = rigid_core(pi, pj, 6, need=6)
    assert not core.any() and math.isnan(z)


def test_rattlers_are_removed_in_a_cascade():
    pi, pj = _complete(range(7))
    pi += [0, 1, 2, 3, 4, 7]  # rod 7 touches 0-4 and rod 8: 6 contacts
    pj += [7, 7, 7, 7, 7, 8]  # rod 8 touches only 7, and rod 9 nothing
    core, z = rigid_core(pi, pj, 10, need=6)
    # 8 and 9 go first; then 7 is left with 5 and goes too; the K7 stays
    assert core.tolist() == [True] * 7 + [False] * 3 and z == 6.0


def test_wall_contacts_count_and_stay():
    pi, pj = _complete(range(4))  # 3 contacts between rods each
    core, z = rigid_core(pi, pj, 4, need=6, walls=[3, 3, 3, 2])
    # rod 3 has 5 and goes; the others are left with 2 + 3 = 5 and go as well
    assert not core.any()
    core, z = rigid_core(pi, pj, 4, need=6, walls=[3, 3, 3, 3])
    assert core.all() and z == 6.0


def test_mismatched_arrays_are_refused():
    with pytest.raises(ValueError, match="walls"):
        rigid_core([0], [1], 3, need=4, walls=[1, 1])


def test_jammed_spheres_have_an_isostatic_core():
    # frictionless spheres jam isostatic: z = 6 without the rattlers (O'Hern et al. 2003)
    r = sim.jam(1.0, 128, box=4.0, seed=0)
    m = r.table.meta
    assert 0.8 < m["rigid_core"] <= 1.0
    assert m["contact_number_core"] >= 4.0  # every core sphere keeps 4
    assert abs(m["contact_number_core"] - 6.0) < 0.2
    assert m["contact_number_core"] >= m["contact_number"] - 1e-12  # rattlers only lower the mean
