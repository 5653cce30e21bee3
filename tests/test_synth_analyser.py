"""The renderer and the analyser agree: phi(z) from the table and from the volume's slabs."""

from __future__ import annotations

import numpy as np
import pytest

from xraypack.synth import _kernels, default_grid, deposit, render_volume

profiles = pytest.importorskip("xraypack.analyse.profiles")


@pytest.mark.parametrize("shape", ["cylinder", "spherocylinder"])
def test_phi_z_of_volume_matches_analyser(shape):
    table = deposit(alpha=4, diameter=1.0, radius=5.0, height=8.0, shape=shape, seed=5)
    vs, bin = 0.125, 0.5  # bins of 4 planes, edges on voxel faces
    vol = render_volume(table, voxel_size=vs)
    g = default_grid(table, vs)
    assert g.origin[0] == 0.0
    data = vol.data.astype(np.float64)
    # the whole cross-section: exact for the volume (all material is inside it)
    prof = profiles.phi_z(table, bin=bin, r_max=table.container_radius)
    per_bin = data.sum(axis=(1, 2))[: 4 * len(prof.value)].reshape(-1, 4).sum(axis=1) * vs**3
    phi_vol = per_bin / (np.pi * table.container_radius**2 * bin)
    assert np.max(np.abs(phi_vol - prof.value)) < 1e-3
    assert prof.value.max() > 0.3
    # the paper's region r < R - 0.3 L: the volume's share is the voxel's rod
    # fraction times its area fraction inside r_max, which is not exact where a
    # rod crosses r = r_max (an error of order 1e-3 here, not the renderer's)
    prof = profiles.phi_z(table, bin=bin)
    r_max = table.container_radius - 0.3 * table.median_length
    disk = _kernels.disk_image(g.shape[1], g.shape[2], g.origin[1], g.origin[2], vs, vs, r_max, 8)
    per_plane = np.einsum("kji,ji->k", data, disk) * vs**3
    phi_vol = per_plane[: 4 * len(prof.value)].reshape(-1, 4).sum(axis=1) / (np.pi * r_max**2 * bin)
    assert np.max(np.abs(phi_vol - prof.value)) < 2.5e-3
