"""Rod axes fitted to the grey values through the rods' blurred image (segment.axisfit.fit_axes).

Truth: two rods of known axes, the end of one against the side of the other
near its end, rendered by the synth renderer at 6 voxels per diameter with a
known PSF and no noise (what noise adds is measured by
``benchmarks/bench_segment_real_rods.py``).
The fit starts from axes turned by 1.5 degrees, centres off by half a voxel
and sizes off by 3 %. (The grey-value moments of :func:`refine_axes` leave
the touched rod's axis 1.1 degrees off here.)
"""

from __future__ import annotations

import numpy as np

from xraypack.rodtable import RodTable
from xraypack.segment.axisfit import fit_axes
from xraypack.synth.ct import render_ct

VS = 0.1           # mm: 6 voxels per diameter
D, L = 0.6, 2.4    # mm
SHAPE = (56, 56, 56)
BLUR = 0.8         # voxels


def _t_contact():
    """Rod A tilted 30 degrees; rod B's end against A's side 0.8 mm from A's centre (image order z, y, x, mm)."""
    ua = np.array([np.cos(np.radians(30)), np.sin(np.radians(30)), 0.0])
    ub = np.array([0.0, -0.3, 1.0]) / np.hypot(0.3, 1.0)
    ca = np.array([2.4, 2.6, 2.6])
    n = np.cross(ua, np.cross(ub, ua))
    n /= np.linalg.norm(n)
    # B's end face centre a radius off A's surface point, just clear of it
    cb = ca + 0.8 * ua + 0.5 * D * n + (0.5 * L + 0.01) * ub
    return np.array([ca, cb]), np.array([ua, ub])


def _turned(u, deg, seed):
    """`u` turned by `deg` degrees about a direction across it."""
    w = np.cross(u, np.random.default_rng(seed).normal(size=3))
    w /= np.linalg.norm(w)
    t = np.radians(deg)
    return np.cos(t) * u + np.sin(t) * w


def test_the_axis_of_a_rod_touched_near_its_end_at_6_voxels_per_diameter():
    center, axis = _t_contact()
    table = RodTable(centers=center[:, ::-1], axes=axis[:, ::-1], lengths=np.full(2, L), diameters=np.full(2, D),
                     shape="cylinder", container_radius=100.0, container_height=100.0, source="synthetic")
    raw = render_ct(table, voxel_size=VS, shape=SHAPE, origin=(0.0, 0.0, 0.0), blur=BLUR, air=0.1,
                    dtype="float32").data
    start = np.array([_turned(u, 1.5, k) for k, u in enumerate(axis)])
    shifted = center + 0.05 * np.cross(axis, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    fit = fit_axes(raw, shifted, start, np.full(2, 0.97 * L), np.full(2, 1.03 * D),
                   spacing=(VS,) * 3, sigma=BLUR, air=0.1, rod=1.0)
    found, fitted = fit.axis, fit.fitted
    err = np.degrees(np.arccos(np.clip(np.abs(np.sum(found * axis, axis=1)), 0.0, 1.0)))
    assert fitted.all()
    assert err.max() < 0.1, err


def test_the_diameters_standard_error_is_its_scatter_over_noise_draws():
    """One rod at 8 voxels per diameter, a blur of 2 voxels, CNR 4: the fitted diameter's standard error
    against the standard deviation of the fitted diameters over 24 noise draws.

    The standard error is that of a fit with the rod's levels free (0.0143 mm; the Cramer-Rao bound from the
    renderer's own derivatives is 0.016 mm); the fit starts each round from the given levels and its
    diameters scatter less (0.0099 mm). The error must not fall short of the scatter (the pooling would take
    noise for a spread of sizes), nor exceed it by more than 2."""
    vs, d, length = 0.1, 0.8, 3.2
    center = np.array([[2.4, 2.4, 2.4]])
    axis = np.array([[0.8, 0.6, 0.0]])
    table = RodTable(centers=center[:, ::-1], axes=axis[:, ::-1], lengths=[length], diameters=[d],
                     shape="cylinder", container_radius=100.0, container_height=100.0, source="synthetic")
    found, errors = [], []
    for seed in range(24):
        raw = render_ct(table, voxel_size=vs, shape=(48, 48, 48), origin=(0.0, 0.0, 0.0), blur=2.0, cnr=4.0,
                        air=0.1, dtype="float32", seed=seed).data
        fit = fit_axes(raw, center, axis, np.array([length]), np.array([1.03 * d]), spacing=(vs,) * 3, sigma=2.0,
                       air=0.1, rod=1.0)
        assert fit.fitted[0]
        found.append(fit.diameter[0])
        errors.append(fit.diameter_se[0])
    scatter = float(np.std(found, ddof=1))
    assert 0.9 < float(np.median(errors)) / scatter < 2.0, (np.median(errors), scatter)
    assert abs(np.mean(found) - d) < 3 * scatter / np.sqrt(len(found)) + 0.005 * d
