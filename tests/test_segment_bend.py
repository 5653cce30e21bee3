"""Bent rods are measured bent: the sagitta, its direction and the length along the centre line.

Twelve separate rods of 12.8 x 3.2 mm at 8 voxels per diameter, straight or
bent by a sagitta of 2 % or 5 % of their length (``bend`` column, rendered by
:func:`xraypack.synth.render_ct`), along the x and z grid axes and two oblique
directions, each bent towards a random direction across its axis.
"""

from __future__ import annotations

import numpy as np
import pytest

from xraypack.compare import match_rods
from xraypack.rodtable import RodTable
from xraypack.segment import segment_volume
from xraypack.segment.geometry import arc_length, axial_variance, length_from_variance
from xraypack.synth import render_ct, render_volume
from xraypack.synth.rasterise import bend_geometry

L, D = 12.8, 3.2
VS = D / 8
SAGITTAS = (0.0, 0.02, 0.05)   # fractions of L
AXES = ([1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 1.0], [1.0, -0.4, 0.3])
BEND_DIRS = ("bend_ux", "bend_uy", "bend_uz")


def _scene(seed: int = 0, shape: str = "cylinder") -> RodTable:
    rng = np.random.default_rng(seed)
    centers, axes, sag, dirs = [], [], [], []
    for i, s in enumerate(SAGITTAS):
        for j, u in enumerate(AXES):
            u = np.array(u) / np.linalg.norm(u)
            e1 = np.cross(u, [0.3, 0.5, 0.8])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(u, e1)
            ang = rng.uniform(0.0, 2.0 * np.pi)
            centers.append([(j - 1.5) * 15.0, (i - 1) * 15.0, 8.0])
            axes.append(u)
            sag.append(s * L)
            dirs.append(np.cos(ang) * e1 + np.sin(ang) * e2)
    n, dirs = len(centers), np.array(dirs)
    return RodTable(centers=np.array(centers), axes=np.array(axes), lengths=np.full(n, L), diameters=np.full(n, D),
                    shape=shape, units="mm", container_radius=36.0, container_height=16.0, source="synthetic",
                    columns={"bend": np.array(sag), **{k: dirs[:, i] for i, k in enumerate(BEND_DIRS)}})


def _segment(truth: RodTable, cnr: float, seed: int = 1):
    vol = render_ct(truth, voxel_size=VS, blur=0.8, cnr=cnr, cupping=0.1, air=0.1, dtype="uint8", seed=seed)
    found = segment_volume(vol, shape=truth.shape).table
    m = match_rods(truth, found)
    assert m.recall == 1.0 and m.precision == 1.0
    return found, m


def _directions(table: RodTable, rows) -> np.ndarray:
    return np.column_stack([np.asarray(table.columns[k], dtype=float) for k in BEND_DIRS])[rows]


def test_bent_rods_give_their_sagitta_direction_and_arc_length():
    truth = _scene()
    found, m = _segment(truth, cnr=20.0)
    s_true = truth.columns["bend"][m.truth_index]
    s_found = found.columns["bend"][m.found_index]
    # straight rods: no bend at all; bent ones: the sagitta within 0.3 voxel
    assert np.all(s_found[s_true == 0] == 0)
    assert np.max(np.abs(s_found - s_true)) < 0.3 * VS, (s_found - s_true) / VS
    # the direction from the chord to the arc, within 20 degrees at 2 % (0.64 voxel), 10 at 5 %
    bent = s_true > 0
    cos = np.sum(_directions(truth, m.truth_index) * _directions(found, m.found_index), axis=1)
    ang = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    assert np.all(ang[bent & (s_true < 0.03 * L)] < 20.0), ang
    assert np.all(ang[s_true > 0.03 * L] < 10.0), ang
    # the length along the centre line (its chord is 0.7 % shorter at 5 %, its axial variance 0.4 %)
    assert np.max(np.abs(m.length_error)) < 0.005, m.length_error
    assert abs(float(np.median(m.length_error[s_true > 0.03 * L]))) < 0.0015, m.length_error


def test_bends_in_a_noisy_scan_are_found_within_a_third_of_a_voxel():
    truth = _scene(seed=3)
    found, m = _segment(truth, cnr=5.0, seed=2)
    s_true = truth.columns["bend"][m.truth_index]
    s_found = found.columns["bend"][m.found_index]
    assert np.all(s_found[s_true == 0] == 0)
    assert np.all(s_found[s_true > 0] > 0)
    assert np.max(np.abs(s_found - s_true)) < 0.35 * VS, (s_found - s_true) / VS


def test_the_table_found_renders_back_as_the_bent_rods():
    truth = _scene(seed=5)
    found, m = _segment(truth, cnr=20.0, seed=4)
    grid = {"voxel_size": VS, "shape": (40, 184, 184), "origin": (0.0, -36.8, -36.8)}
    ref = render_volume(truth, **grid).data.astype(np.float64)
    back = render_volume(found, **grid).data.astype(np.float64)
    cols = {k: v for k, v in found.columns.items() if k not in ("bend",) + BEND_DIRS}
    straight = render_volume(RodTable(centers=found.centers, axes=found.axes, lengths=found.lengths,
                                      diameters=found.diameters, shape=found.shape, units=found.units,
                                      container_radius=found.container_radius,
                                      container_height=found.container_height, source=found.source,
                                      columns=cols), **grid).data.astype(np.float64)
    assert bend_geometry(found) is not None
    miss_bent = np.abs(back - ref).sum() / ref.sum()
    miss_straight = np.abs(straight - ref).sum() / ref.sum()
    # the bend columns are read as they were written: the rods rendered back bent are nearer the truth
    assert miss_bent < 0.75 * miss_straight, (miss_bent, miss_straight)


@pytest.mark.parametrize("shape", ["cylinder", "spherocylinder"])
def test_arc_length_inverts_the_variance_of_a_torus_sector(shape):
    # the variance along the chord of a bent solid rod, by quadrature over its volume
    a, Lr = 1.6, 12.8
    for frac in (0.02, 0.05, 0.2):
        s = frac * Lr
        l = Lr - 2 * a if shape == "spherocylinder" else Lr
        beta = 4 * s / l
        for _ in range(60):   # s = R (1 - cos(beta)), l = 2 R beta
            beta = beta - ((1 - np.cos(beta)) / beta - 2 * s / l) / ((np.sin(beta) * beta - 1 + np.cos(beta)) / beta**2)
        R = l / (2 * beta)
        k = 200
        ph = ((np.arange(k) + 0.5) / k * 2 - 1) * beta
        r = (np.arange(k) + 0.5) / k * a
        th = (np.arange(k) + 0.5) / k * 2 * np.pi
        w = (r[:, None] * np.cos(th)[None, :]).ravel()
        dA = np.repeat(r * (a / k) * (2 * np.pi / k), k)
        x = (R + w)[None, :] * np.sin(ph)[:, None]
        dv = (R + w)[None, :] * dA[None, :] * np.full((k, 1), 2 * beta / k)
        m2, vol = float((dv * x * x).sum()), float(dv.sum())
        if shape == "spherocylinder":
            # two hemispheres on the arc's ends, facing along its tangents
            rr, ct, ps = np.meshgrid((np.arange(60) + 0.5) / 60 * a, (np.arange(60) + 0.5) / 60,
                                     (np.arange(60) + 0.5) / 60 * 2 * np.pi, indexing="ij")
            xc = R * np.sin(beta) + rr * (ct * np.cos(beta) + np.sqrt(1 - ct**2) * np.cos(ps) * np.sin(beta))
            dvc = rr**2 * (a / 60) * (1 / 60) * (2 * np.pi / 60)
            m2, vol = m2 + 2 * float((dvc * xc * xc).sum()), vol + 2 * float(dvc.sum())
        var = m2 / vol
        assert float(axial_variance(Lr, a, shape, sagitta=s)) == pytest.approx(var, rel=2e-4)
        straight = float(length_from_variance(var, a, shape))
        assert straight < Lr * (1 - 0.3 * beta**2 / 10)   # the straight reading is short
        assert float(arc_length(straight, a, s, shape)) == pytest.approx(Lr, rel=2e-4)
