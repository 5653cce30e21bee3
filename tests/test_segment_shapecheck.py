"""The rod model against the rods found: spheres measured as cylinders are warned of."""

from __future__ import annotations

import numpy as np
import pytest

from xraypack.rodtable import RodTable
from xraypack.segment.shapecheck import MAX_SHORT_SHARE, SHORT_ASPECT, shape_check


def _table(aspects, shape="cylinder"):
    n = len(aspects)
    D = np.full(n, 2.0)
    return RodTable(centers=np.zeros((n, 3)), axes=np.tile([0.0, 0.0, 1.0], (n, 1)), lengths=D * np.asarray(aspects),
                    diameters=D, shape=shape, container_radius=10.0, container_height=10.0, source="synthetic")


def test_cylinders_shorter_than_wide_are_warned_of_with_the_model_to_use():
    out = shape_check(_table([0.8] * 6 + [1.0] * 4), "cylinder")
    assert out["rods"] == 10 and out["short"] == 6
    assert out["median_aspect"] == pytest.approx(0.8)
    assert "--shape spherocylinder" in out["reason"] and "6 of 10 rods" in out["reason"]


@pytest.mark.parametrize("aspects", [[1.0] * 10, [SHORT_ASPECT - 0.01] * 5 + [1.0] * 5])
def test_alpha_1_cylinders_and_a_minority_of_short_ones_are_not(aspects):
    # half of them short is not more than MAX_SHORT_SHARE
    assert MAX_SHORT_SHARE == 0.5
    assert shape_check(_table(aspects), "cylinder")["reason"] == ""


def test_spheres_sample_segmented_as_cylinders_is_warned_of_and_as_spheres_holds_its_material():
    """The bundled spheres (3.2 mm, 12.8 voxels per diameter): the cylinder model reads them short and
    wide, and says so; the spherocylinder model gives each sphere the diameter that holds its material."""
    from xraypack.compare import match_rods
    from xraypack.rodtable import read_rod_table
    from xraypack.samples import SAMPLE_SPHERES, SAMPLE_SPHERES_RODS
    from xraypack.segment import segment_volume
    from xraypack.volume import read_volume

    truth = read_rod_table(SAMPLE_SPHERES_RODS)
    vol = read_volume(SAMPLE_SPHERES)
    wrong = segment_volume(vol, shape="cylinder")
    assert any("--shape spherocylinder" in w for w in wrong.report["warnings"])
    res = segment_volume(vol, shape="spherocylinder")
    assert res.report["shape_check"]["reason"] == ""
    # 12.8 voxels per diameter: pure air between the spheres, the grey levels hold the material
    assert res.report["binarise"]["material_ratio"] == pytest.approx(1.0, abs=0.1)
    assert not any("do not hold the material" in w for w in res.report["warnings"])
    m = match_rods(truth, res.table)
    found, true = res.table.volumes()[m.found_index], truth.volumes()[m.truth_index]
    assert found.sum() / true.sum() == pytest.approx(1.0, abs=0.005)
    assert np.all(res.table.lengths >= res.table.diameters)
    assert abs(res.table.packing_fraction() - truth.packing_fraction()) < 0.003
