"""The container floor is found when the scan starts with air below it."""

from __future__ import annotations

import numpy as np
import pytest

from xraypack.rodtable import RodTable
from xraypack.segment.binarise import midpoint_threshold
from xraypack.segment.container import find_container
from xraypack.synth import render_ct


@pytest.mark.parametrize("margin", [0.0, 0.6, 1.4])
def test_floor_found_with_air_below(margin):
    # Four vertical rods standing on the floor of a walled container.
    xy = np.array([[-3.0, 0.0], [3.0, 0.0], [0.0, 3.0], [0.0, -3.0]])
    table = RodTable(centers=np.c_[xy, np.full(4, 4.0)], axes=[[0, 0, 1]] * 4, lengths=[8.0] * 4,
                     diameters=[1.6] * 4, shape="cylinder", container_radius=6.0, container_height=10.0,
                     source="synthetic")
    floor = 1.2
    vol = render_ct(table, voxel_size=0.2, wall=1.0, floor=floor, margin=margin, blur=0.8, cnr=8, seed=3)
    data = np.asarray(vol.data)
    c = find_container(data, vol.voxel_size, midpoint_threshold(data))
    # The inner floor is at floor + margin above the bottom face of slice 0
    # (the renderer rounds the margin below the floor to whole voxels).
    below = round((floor + margin) / 0.2) * 0.2
    assert c.floor_found
    assert c.floor == pytest.approx(below, abs=0.1)  # half a voxel
