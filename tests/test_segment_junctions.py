"""Labels flooded across a junction give their voxels back (segment.junctions), against the true cylinders."""

import numpy as np
import pytest

from xraypack.segment.geometry import rod_geometry
from xraypack.segment.junctions import JUNCTION_RESIDUAL, return_junction_voxels
from xraypack.segment.repair import RodModel

A, L = 4.0, 64.0          # radius and length, voxels (8 voxels per diameter, alpha 8)
SHAPE = (84, 40, 80)


def _cylinder(p0, p1, radius=A):
    """Voxels whose centres lie in the flat-ended cylinder from `p0` to `p1` (z, y, x)."""
    z, y, x = (np.arange(n) + 0.5 for n in SHAPE)
    pos = np.stack(np.meshgrid(z, y, x, indexing="ij"), axis=-1)
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    u = (p1 - p0) / np.linalg.norm(p1 - p0)
    d = pos - p0
    s = d @ u
    rho = np.linalg.norm(d - s[..., None] * u, axis=-1)
    return (s >= 0) & (s <= np.linalg.norm(p1 - p0)) & (rho <= radius)


def _true_labels(b_length=L, radius=A):
    """Rod 1 lying along x at z = 10; rod 2 standing on its top near its right end."""
    lab = np.zeros(SHAPE, np.int32)
    lab[_cylinder((10, 20, 8), (10, 20, 8 + L), radius)] = 1
    lab[_cylinder((10 + radius, 20, 64), (10 + radius + b_length, 20, 64), radius)] = 2
    return lab


def _geometry(lab, radius=A):
    return rod_geometry(lab, int(lab.max()), spacing=(1.0, 1.0, 1.0), radius_hint=radius)


MODEL = RodModel(radius=A, length=L, voxel=1.0)


def test_junction_voxels_go_back_to_the_rods_they_continue():
    truth = _true_labels()
    lab = truth.copy()
    # the flood gave the contact's both sides to a third label: rod 2's foot and rod 1's right end
    z = np.arange(SHAPE[0])[:, None, None] + 0.5
    x = np.arange(SHAPE[2])[None, None, :] + 0.5
    junction = ((truth == 2) & (z < 26)) | ((truth == 1) & (x > 56))
    lab[junction] = 3
    geo = _geometry(lab)
    assert geo.residual[2] > JUNCTION_RESIDUAL            # shaped like no rod
    assert geo.length[0] < 0.9 * L and geo.length[1] < 0.9 * L
    out, m, moved, mapping = return_junction_voxels(lab.copy(), geo, MODEL, spacing=(1.0, 1.0, 1.0))
    assert m == 2 and mapping[3] == 0
    assert moved == int(junction.sum())
    assert np.array_equal(out, truth)
    back = _geometry(out)
    assert back.length == pytest.approx(_geometry(truth).length, abs=0.05)


def test_whole_rods_and_a_short_rod_keep_their_voxels():
    # rod 2 is short (a broken rod): its line runs into rod 1, whose voxels are no junction's
    truth = _true_labels(b_length=40.0)
    geo = _geometry(truth)
    assert geo.residual.max() < JUNCTION_RESIDUAL
    out, m, moved, _ = return_junction_voxels(truth.copy(), geo, MODEL, spacing=(1.0, 1.0, 1.0))
    assert (m, moved) == (2, 0)
    assert np.array_equal(out, truth)


def test_no_known_length_moves_nothing():
    truth = _true_labels()
    lab = truth.copy()
    lab[(truth == 2) & (np.arange(SHAPE[0])[:, None, None] < 26)] = 3
    geo = _geometry(lab)
    unknown = RodModel(radius=A, length=L, voxel=1.0, length_known=False)
    out, m, moved, _ = return_junction_voxels(lab.copy(), geo, unknown, spacing=(1.0, 1.0, 1.0))
    assert (m, moved) == (3, 0) and np.array_equal(out, lab)


def test_below_six_voxels_per_diameter_nothing_moves():
    # 5 voxels per D: whole rods' labels lie as far off their cylinders as a junction's
    truth = _true_labels(radius=2.5)
    lab = truth.copy()
    x = np.arange(SHAPE[2])[None, None, :] + 0.5
    lab[((truth == 2) & (np.arange(SHAPE[0])[:, None, None] < 20)) | ((truth == 1) & (x > 54))] = 3
    geo = _geometry(lab, 2.5)
    assert geo.residual[2] > JUNCTION_RESIDUAL and geo.length[1] < 0.9 * L   # a junction at 8 voxels per D
    out, m, moved, _ = return_junction_voxels(lab.copy(), geo, RodModel(radius=2.5, length=L, voxel=1.0),
                                              spacing=(1.0, 1.0, 1.0))
    assert (m, moved) == (3, 0) and np.array_equal(out, lab)
