"""Manufactured rods (spread sizes, bent rods) and the low-resolution warning of the segmenter."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from scipy import ndimage

from xraypack.compare import match_rods
from xraypack.rodtable import RodTable, read_rod_table
from xraypack.samples import DATA
from xraypack.segment import segment_volume
from xraypack.synth import render_ct, render_volume
from xraypack.synth.placement import vary_sizes

L, D = 12.8, 3.2


def _one_rod(**columns):
    return RodTable(centers=np.array([[0.1, 0.05, 8.0]]), axes=np.array([[1.0, 0.0, 0.0]]), lengths=np.array([L]),
                    diameters=np.array([D]), shape="cylinder", units="mm", container_radius=10.0,
                    container_height=16.0, source="synthetic",
                    columns={k: np.array([v], dtype=float) for k, v in columns.items()})


def test_a_bent_rod_has_the_volume_of_its_arc_and_its_centre_line_on_the_arc():
    s, vs = 0.64, 0.4      # sagitta 5 % of L, 8 voxels per diameter
    table = _one_rod(bend=s, bend_ux=0.0, bend_uy=1.0, bend_uz=0.0)
    frac = render_volume(table, voxel_size=vs).data.astype(np.float64)
    # Pappus: a disc swept along an arc of length L
    assert frac.sum() * vs**3 == pytest.approx(np.pi * (D / 2) ** 2 * L, rel=0.01)
    # the arc through the ends and the bulge: R from the sagitta of an arc of length L
    beta = 0.2  # half angle: s = R (1 - cos(beta)), L = 2 R beta, solved by bisection below
    lo, hi = 1e-6, 1.5
    for _ in range(60):
        beta = 0.5 * (lo + hi)
        lo, hi = (beta, hi) if (1 - np.cos(beta)) / beta < s / (L / 2) else (lo, beta)
    R = L / (2 * beta)
    nz, ny, nx = frac.shape
    y = -0.5 * ny * vs + (np.arange(ny) + 0.5) * vs
    x = -0.5 * nx * vs + (np.arange(nx) + 0.5) * vs
    # centroid of the body 0.1 mm along x; its chord 2/3 s (nearly) below it: find the chord from the ends
    ys = []
    for i in np.flatnonzero(np.abs(x - 0.1) < 0.4 * L):
        col = frac[:, :, i].sum(axis=0)
        ys.append((x[i] - 0.1, float((col * y).sum() / col.sum())))
    dx, yc = np.array(ys).T
    arc = np.sqrt(R * R - dx * dx) - R * np.cos(beta)   # height above the chord
    offset = np.mean(yc - arc)                            # where the chord lies
    assert np.max(np.abs(yc - arc - offset)) < 0.02       # mm: the centre line follows the arc
    assert float(np.ptp(arc)) > 0.5 * s                   # and the arc is really bent
    # the body's centroid is the table's centre
    cy = float((frac.sum(axis=(0, 2)) * y).sum() / frac.sum())
    assert cy == pytest.approx(0.05, abs=0.01)


def test_rods_spread_in_length_and_diameter_are_all_found():
    truth = vary_sizes(read_rod_table(DATA / "alpha4.csv"), length_spread=0.05, diameter_spread=0.03, seed=2)
    vs = 0.4   # 8 voxels per nominal diameter
    vol = render_ct(truth, voxel_size=vs, blur=0.8, cnr=5.0, cupping=0.1, air=0.1, dtype="uint8", seed=1)
    res = segment_volume(vol, shape=truth.shape)
    s = match_rods(truth, res.table).summary(vs)
    assert s["recall"] >= 0.97 and s["precision"] >= 0.97, s
    assert s["length_median_rel"] < 0.02 and s["axis_median_deg"] < 0.5, s


def _bundle(vpd, seed=0):
    """Nine parallel rods side by side, touching, rendered at `vpd` voxels per diameter (blur 0.8 voxel, CNR 5)."""
    vs = D / vpd
    yz = [(j * D, 4.0 + k * D) for j in (-1, 0, 1) for k in (0, 1, 2)]
    table = RodTable(centers=np.array([[0.0, y, z] for y, z in yz]), axes=np.tile([1.0, 0.0, 0.0], (9, 1)),
                     lengths=np.full(9, L), diameters=np.full(9, D), shape="cylinder", units="mm",
                     container_radius=9.0, container_height=13.0, source="synthetic")
    n = int(np.ceil(2 * 9.0 / vs))
    frac = render_volume(table, voxel_size=vs, shape=(int(np.ceil(13.0 / vs)), n, n)).data
    img = ndimage.gaussian_filter(frac.astype(np.float32), 0.8)
    img += np.random.default_rng(seed).normal(0.0, 0.2, img.shape).astype(np.float32)
    return table, img, vs


def _warned(caplog):
    return [r.getMessage() for r in caplog.records if "too thin to keep touching rods apart" in r.getMessage()]


def test_rods_a_few_voxels_across_are_warned_of(caplog):
    table, img, vs = _bundle(4.5)
    with caplog.at_level(logging.WARNING, logger="xraypack"):
        res = segment_volume(img, voxel_size=vs)
    res_ = res.report["resolution"]
    # the rods found are joined in pairs (wide), the distance ridges say how thin they are
    assert not res_["enough"] and res_["ridge_voxels_per_diameter"] == pytest.approx(4.5, rel=0.1)
    assert res.table.meta["voxels_per_diameter"] == pytest.approx(res_["voxels_per_diameter"])
    msg = _warned(caplog)
    assert msg and "voxels across" in msg[0] and "scan with smaller voxels" in msg[0]
    assert res.report["warnings"][0] == res_["reason"]


def test_rods_eight_voxels_across_are_not_warned_of(caplog):
    table, img, vs = _bundle(8.0)
    with caplog.at_level(logging.WARNING, logger="xraypack"):
        res = segment_volume(img, voxel_size=vs)
    assert res.report["resolution"]["enough"] and not _warned(caplog)
    assert match_rods(table, res.table).recall == 1.0
