"""Hints that contradict the volume or the data (alpha4 sample: 196 rods of 12.8 x 3.2 mm, no wall, 40.8 mm wide)."""

import logging

import pytest

from xraypack.errors import InputError
from xraypack.samples import DATA
from xraypack.segment import segment_volume
from xraypack.volume import read_volume


@pytest.fixture(scope="module")
def alpha4():
    return read_volume(DATA / "alpha4.tif")


def test_a_container_far_outside_the_volume_is_refused(alpha4):
    with pytest.raises(InputError, match=r"container_center: \(1000, 1000\) mm .* outside the volume"):
        segment_volume(alpha4.data, voxel_size=alpha4.voxel_size, container_center=(1000, 1000))
    # partly in view is a container as it may stand: the axis 30 mm off, radius 20 mm
    with pytest.raises(InputError, match="outside the volume"):
        segment_volume(alpha4.data, voxel_size=alpha4.voxel_size, container_center=(100, 20), container_radius=20)


def test_an_absurd_container_radius_is_refused(alpha4):
    with pytest.raises(InputError, match="container_radius: 1e\\+06 mm is more than 10 times the volume's width"):
        segment_volume(alpha4.data, voxel_size=alpha4.voxel_size, container_radius=1e6)


def test_a_radius_that_leaves_the_rods_outside_is_warned(alpha4, caplog):
    with caplog.at_level(logging.WARNING, logger="xraypack"):
        res = segment_volume(alpha4.data, voxel_size=alpha4.voxel_size, container_radius=3.0)
    share = res.report["material_outside_given_container"]
    # a 3 mm cylinder of a 19.5 mm container holds (3 / 19.5)^2 = 2.4 % of its area
    assert share > 0.9
    assert any("leaves" in r.getMessage() and "outside the container" in r.getMessage() for r in caplog.records)


def test_the_right_radius_is_not_warned(alpha4, caplog):
    with caplog.at_level(logging.WARNING, logger="xraypack"):
        res = segment_volume(alpha4.data, voxel_size=alpha4.voxel_size, container_radius=19.8)
    assert res.report["material_outside_given_container"] < 0.01
    assert not any("outside the container" in r.getMessage() for r in caplog.records)


def test_a_length_hint_shorter_than_the_diameter_is_warned(caplog):
    from xraypack.segment.hintcheck import check_container_hints
    from xraypack.segment.options import check_options

    hints = check_options((96, 102, 102), (0.4, 0.4, 0.4), shape="cylinder", rod_diameter=3.2, rod_length=1.0,
                          top_cut=None, container_radius=None, container_center=None)
    with caplog.at_level(logging.WARNING, logger="xraypack"):
        check_container_hints((96, 102, 102), (0.4, 0.4, 0.4), hints)
    assert any("shorter than rod_diameter" in r.getMessage() for r in caplog.records)
