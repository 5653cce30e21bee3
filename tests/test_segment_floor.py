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


def test_wall_found_around_a_dense_bed_of_vertical_rods():
    # Vertical rods on a square lattice fill about half of every slab's pixels
    # through the whole slab: the wall must still be told from a floor slab.
    R, d, pitch = 6.0, 1.6, 1.75
    g = np.arange(-R, R + 1e-9, pitch)
    xx, yy = np.meshgrid(g, g)
    keep = np.hypot(xx, yy) < R - 0.5 * d - 0.05
    n = int(keep.sum())
    table = RodTable(centers=np.c_[xx[keep], yy[keep], np.full(n, 4.5)], axes=[[0, 0, 1]] * n,
                     lengths=[8.0] * n, diameters=[d] * n, shape="cylinder", container_radius=R,
                     container_height=10.0, source="synthetic")
    vol = render_ct(table, voxel_size=0.2, wall=1.0, margin=0.4, blur=0.8, cnr=6, seed=4)
    data = np.asarray(vol.data)
    c = find_container(data, vol.voxel_size, midpoint_threshold(data))
    assert c.wall_found
    assert c.radius == pytest.approx(R, abs=0.2)  # one voxel (rods on a lattice hide the inner edge)


def test_denoise_decision_protects_the_core_level():
    # CNR 10: the midpoint is safe (flip 3e-7) but the core level at 3/4 of the
    # contrast is not (flip 6e-3), and the rod cores would fall to pieces.
    from xraypack.segment.binarise import NoiseEstimate, binarise

    rng = np.random.default_rng(0)
    data = np.zeros((40, 40, 40), np.float32)
    data[:, 10:30, 10:30] = 1.0
    data += rng.normal(0, 0.1, data.shape).astype(np.float32)
    est = NoiseEstimate(sigma=0.1, contrast=1.0, cnr=10.0, threshold=0.5)
    assert est.flip_fraction < 1e-6 and est.flip_fraction_at(0.75) > 1e-3
    _, rep = binarise(data, denoise="auto")
    assert rep.denoise_sigma == 0.0
    _, core, rep = binarise(data, denoise="auto", core_level=0.75)
    assert rep.denoise_sigma > 0
    # After smoothing the core is whole: no holes in the block's interior.
    assert core[5:35, 13:27, 13:27].all()


@pytest.mark.parametrize("wall_level", [0.3, 0.45])
def test_wall_and_floor_darker_than_the_rods_are_found(wall_level):
    # A dense bed of short rods in a container whose wall and floor grey (0.3, 0.45 of
    # the rods') lies below the air-to-rod midpoint: not foreground, but the middle
    # of three grey classes (air, wall, rods).
    from xraypack.synth.placement import deposit

    R, floor, margin = 5.0, 1.2, 0.6
    table = deposit(alpha=2, diameter=0.8, radius=R, height=5.0, n=400, seed=2)
    vol = render_ct(table, voxel_size=0.2, wall=1.0, floor=floor, margin=margin, wall_level=wall_level,
                    blur=0.8, cnr=6, seed=3)
    data = np.asarray(vol.data)
    c = find_container(data, vol.voxel_size, midpoint_threshold(data))
    assert c.wall_found and c.floor_found, c
    assert c.radius == pytest.approx(R, abs=0.1)  # half a voxel
    assert c.floor == pytest.approx(round((floor + margin) / 0.2) * 0.2, abs=0.1)


def test_container_height_is_the_top_of_the_rods_when_air_lies_above():
    # Four rods standing on the floor, tops at 8.0 mm (two) and 6.5 mm (two),
    # in a volume 10 mm tall: the height phi refers to is the top of the rods.
    from xraypack.segment import segment_volume

    xy = np.array([[-3.0, 0.0], [3.0, 0.0], [0.0, 3.0], [0.0, -3.0]])
    lengths = np.array([8.0, 8.0, 6.5, 6.5])
    table = RodTable(centers=np.c_[xy, lengths / 2], axes=[[0, 0, 1]] * 4, lengths=lengths,
                     diameters=[1.6] * 4, shape="cylinder", container_radius=6.0, container_height=10.0,
                     source="synthetic")
    vol = render_ct(table, voxel_size=0.2, wall=1.0, floor=1.0, blur=0.8, cnr=8, seed=3)
    res = segment_volume(vol, rod_diameter=1.6)
    assert res.table.n == 4
    from xraypack.segment import rod_tops

    assert res.table.container_height == rod_tops(res.table).max()
    # the frame's accuracy today: the floor within a voxel
    assert res.table.container_height == pytest.approx(8.0, abs=0.2)
    assert res.table.meta["container_height_from"] == "top of the rod material"
    cut = segment_volume(vol, rod_diameter=1.6, top_cut=9.0)
    assert cut.table.container_height == 9.0 and cut.table.meta["container_height_from"] == "top cut"
