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


@pytest.mark.parametrize("length_spread", [0.05, 0.25])
def test_rods_spread_in_length_and_diameter_are_all_found(length_spread):
    """+-5 % (manufactured) and +-25 % (hand-cut: the longest rods 1.33 times the mean, whose cores a fixed
    tolerance of 1.3 core lengths split) are all found, and none of the wider spread is flagged short or long."""
    truth = vary_sizes(read_rod_table(DATA / "alpha4.csv"), length_spread=length_spread, diameter_spread=0.03,
                       seed=2)
    vs = 0.4   # 8 voxels per nominal diameter
    vol = render_ct(truth, voxel_size=vs, blur=0.8, cnr=5.0, cupping=0.1, air=0.1, dtype="uint8", seed=1)
    res = segment_volume(vol, shape=truth.shape)
    s = match_rods(truth, res.table).summary(vs)
    assert s["recall"] >= 0.97 and s["precision"] >= 0.97, s
    assert s["length_median_rel"] < 0.02 and s["axis_median_deg"] < 0.5, s
    if length_spread == 0.25:
        assert s["recall"] == 1.0 and s["precision"] == 1.0, s
        counts = res.report["quality_counts"]
        assert counts["short"] + counts["long"] <= 3, counts


def test_the_repair_tolerance_learns_the_spread_of_the_cores():
    """Uniform core lengths of half width w read the spread 1.4826 w / 2; the split bound widens past them."""
    from xraypack.segment.markers import core_length_spread
    from xraypack.segment.repair import MAX_LONGER, SPLIT_LONGER, RodModel

    rng = np.random.default_rng(3)
    w, a = 0.25, 1.6
    clen = 8.0 * (1.0 + rng.uniform(-w, w, 3000))
    cwid = np.full(3000, 0.5 * a)                        # single rods' width
    s = core_length_spread(clen, cwid, a)
    assert s == pytest.approx(1.4826 * w / 2, rel=0.05)
    model = RodModel(radius=a, length=10.0, voxel=0.4, spread=s)
    assert model.longer * np.median(clen) > clen.max()
    assert RodModel(radius=a, length=10.0, voxel=0.4).longer == SPLIT_LONGER
    assert RodModel(radius=a, length=10.0, voxel=0.4, spread=1.0).longer == MAX_LONGER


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


def test_the_flags_bounds_learn_the_spread_of_the_rods():
    """Uniform lengths of half width w read the spread 1.4826 w / 2 (their MAD is w / 2); no whole rod of the
    spread is flagged, twice a length is; rods of one size keep the one-size bounds and flag halves."""
    from xraypack.segment.table import LONG, SHORT, size_tolerances

    rng = np.random.default_rng(5)
    w = 0.25
    length = 10.0 * (1.0 + rng.uniform(-w, w, 4000))
    diameter = 3.2 * (1.0 + rng.normal(0.0, 0.005, 4000))
    tol = size_tolerances(length, diameter, np.ones(4000, bool))
    assert tol["length_spread"] == pytest.approx(1.4826 * w / 2, rel=0.05)
    m = np.median(length)
    assert tol["short_below"] * m < length.min() and tol["long_above"] * m > length.max()
    assert tol["long_above"] < 2.0
    assert tol["diameter_beyond"] == 0.15            # 0.5 % of spread: the one-size bound
    # one size, measured to 1 %, a tenth broken in halves: the bounds stay, the halves lie below them
    one = 10.0 * (1.0 + rng.normal(0.0, 0.01, 1000))
    one[:100] *= 0.5
    tol = size_tolerances(one, diameter[:1000], np.ones(1000, bool))
    assert (tol["short_below"], tol["long_above"]) == (SHORT, LONG)
    assert np.all(one[:100] < tol["short_below"] * np.median(one))
