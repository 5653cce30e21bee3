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
    _, found, _, _, fitted = fit_axes(raw, shifted, start, np.full(2, 0.97 * L), np.full(2, 1.03 * D),
                                spacing=(VS,) * 3, sigma=BLUR, air=0.1, rod=1.0)
    err = np.degrees(np.arccos(np.clip(np.abs(np.sum(found * axis, axis=1)), 0.0, 1.0)))
    assert fitted.all()
    assert err.max() < 0.1, err
