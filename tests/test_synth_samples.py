"""The bundled sample volumes: present, self-consistent, and what the script renders."""

from __future__ import annotations

import numpy as np
import pytest

from xraypack import samples
from xraypack.errors import InputError
from xraypack.rodtable import read_rod_table
from xraypack.synth import Grid, render_ct
from xraypack.volume import read_volume

NAMES = sorted(samples.SAMPLES)


def render_options(table):
    """The CT options recorded in the table's metadata by make_samples.py."""
    opts = {}
    for item in table.meta["render"].split():
        key, _, val = item.partition("=")
        opts[key] = val if key == "dtype" else float(val)
    opts["seed"] = int(opts["seed"])
    return opts


def grid_of(table):
    shape = [int(v) for v in table.meta["volume_shape"].split(",")]
    origin = [float(v) for v in table.meta["volume_origin"].split(",")]
    return Grid(shape, float(table.meta["voxel_size"]), origin)


def test_all_samples_present_and_small():
    total = 0
    for s in samples.SAMPLES.values():
        for path in (s.volume, s.rods, s.labels):
            assert path.is_file(), path
            total += path.stat().st_size
    assert total < 20e6
    assert samples.DEMO.volume == samples.SAMPLE_ALPHA8_NARROW
    assert np.prod(read_volume(samples.DEMO.volume).shape) <= 200**3
    with pytest.raises(InputError, match="no such sample"):
        samples.sample("nope")


@pytest.mark.parametrize("name", NAMES)
def test_sample_consistent(name):
    s = samples.sample(name)
    table = read_rod_table(s.rods)
    vol = read_volume(s.volume)
    lab = np.asarray(read_volume(s.labels).data)
    grid = grid_of(table)
    assert vol.shape == grid.shape == lab.shape
    assert vol.voxel_size == pytest.approx(grid.voxel_size)
    assert vol.data.dtype == np.uint8 and lab.dtype == np.uint16
    assert lab.max() == table.n
    assert float(table.meta["phi"]) == pytest.approx(table.packing_fraction(), rel=1e-9)
    # every rod's centre voxel carries its label
    k, j, i = np.rint(grid.to_index(table.centers)).astype(int).T
    assert np.mean(lab[k, j, i] == np.arange(1, table.n + 1)) > 0.99
    # labelled voxels add up to the rods' volume
    assert np.count_nonzero(lab) * np.prod(grid.voxel_size) == pytest.approx(table.volumes().sum(), rel=0.02)
    # rods are brighter than air
    data = np.asarray(vol.data)
    assert data[lab > 0].mean() > data[(lab == 0)].mean() + 30


@pytest.mark.parametrize("name", ["alpha4", "spheres"])
def test_sample_is_what_the_script_renders(name):
    s = samples.sample(name)
    table = read_rod_table(s.rods)
    got = np.asarray(read_volume(s.volume).data)
    again = render_ct(table, **render_options(table)).data
    diff = np.abs(got.astype(int) - again.astype(int))
    assert diff.max() <= 1 and np.mean(diff > 0) < 1e-3
