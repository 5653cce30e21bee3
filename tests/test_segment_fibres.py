"""Fibres: objects longer than the view, smoothed along their own axes (segment/orient.py)."""

import numpy as np
import pytest
from scipy import ndimage

from xraypack.rodtable import RodTable
from xraypack.segment import segment_volume
from xraypack.segment.orient import REACH, local_axes, smooth_along
from xraypack.synth.ct import render_ct

from conftest import FIBRE_COMPOSITE


def _oblique_fibre(n=40, radius=3.0):
    """A straight cylinder through the middle of an n^3 volume along u (image order z, y, x)."""
    u = np.array([0.3, 0.5, 0.81])
    u /= np.linalg.norm(u)
    p = np.moveaxis(np.indices((n, n, n)).astype(float), 0, -1) - (n - 1) / 2
    along = p @ u
    r = np.linalg.norm(p - along[..., None] * u, axis=-1)
    return u, r, along


def test_local_axes_follow_an_oblique_fibre():
    u, r, along = _oblique_fibre()
    axes = local_axes((r < 3.0).astype(np.float32))
    inside = (r < 2.5) & (np.abs(along) < 12)
    assert np.median(np.abs(axes[inside] @ u)) > 0.999
    assert np.abs(axes[inside] @ u).min() > 0.98


def test_smoothing_along_keeps_a_fibre_and_removes_noise():
    u, r, along = _oblique_fibre()
    fibre = ndimage.gaussian_filter((r < 3.0).astype(np.float32), 1.0)   # a blurred scan of it
    away = (np.abs(along) < 10) & (r < 6)                               # far from the volume's faces
    # the line average along the fibre leaves it as it is (to its linear interpolation);
    # a Gaussian that removes as much noise widens it
    along_err = np.abs(smooth_along(fibre) - fibre)[away]
    gauss_err = np.abs(ndimage.gaussian_filter(fibre, 1.5) - fibre)[away]
    assert along_err.mean() < 0.02 and along_err.max() < 0.25 * gauss_err.max()
    rng = np.random.default_rng(0)
    noisy = fibre + rng.normal(0.0, 0.5, fibre.shape).astype(np.float32)
    inside = (r < 1.5) & (np.abs(along) < 10)
    left = (smooth_along(noisy) - fibre)[inside].std()
    assert left < 0.5 / np.sqrt(2 * REACH + 1)   # at least the line's samples' average


def _fibre_ply(gap, cnr, seed=1):
    """Parallel fibres along x, 4 mm across on a hexagonal lattice `gap` mm apart, crossing a 40x48x48 view."""
    d, pitch = 4.0, 4.0 + gap
    centres = []
    for j, z in enumerate(np.arange(pitch / 2 + 1, 40 - pitch / 2, pitch * np.sqrt(3) / 2)):
        for y in np.arange(-24 + d / 2 + 0.5 + (pitch / 2 if j % 2 else 0), 24 - d / 2 - 0.5, pitch):
            centres.append((0.0, y, z))
    centres = np.array(centres)
    n = len(centres)
    truth = RodTable(centers=centres, axes=np.tile([1.0, 0.0, 0.0], (n, 1)), lengths=np.full(n, 63.0),
                     diameters=np.full(n, d), shape="cylinder", container_radius=200.0, container_height=40.0,
                     source="synthetic")
    vol = render_ct(truth, voxel_size=1.0, shape=(40, 48, 64), origin=(0.0, -24.0, -32.0), blur=0.8, cnr=cnr,
                    seed=seed, dtype="uint8", air=0.1)
    # the fibres' ends lie outside: keep the middle 48 voxels in x
    return truth, np.ascontiguousarray(np.asarray(vol.data)[:, :, 8:56])


@pytest.mark.parametrize("cnr, denoise", [(6.0, "auto"), (4.0, "along")])
def test_fibres_longer_than_the_view_come_out_whole(cnr, denoise):
    truth, data = _fibre_ply(gap=1.0, cnr=cnr)
    res = segment_volume(data, voxel_size=1.0, denoise=denoise)
    t = res.table
    assert t.meta["denoise"].startswith("denoised along")
    assert res.report["rod_length_from"].startswith("no rod end seen")
    # each true fibre is one object crossing the whole view (48 voxels), on its line
    assert t.n == truth.n
    for y, z in truth.centers[:, 1:]:
        d = np.hypot(t.centers[:, 1] - y, t.centers[:, 2] - z)
        k = int(np.argmin(d))
        assert d[k] < 1.0
        assert abs(t.axes[k, 0]) > np.cos(np.radians(3.0))
        assert t.lengths[k] > 0.9 * 48.0


def test_a_real_fibre_composite_is_not_cut_into_pieces():
    from xraypack.volume import read_volume

    vol = read_volume(FIBRE_COMPOSITE, voxel_size=1.0)
    res = segment_volume(vol)
    t = res.table
    assert t.meta["container"] == "not seen"
    assert res.report["rod_length_from"].startswith("no rod end seen")
    assert t.meta["denoise"].startswith("denoised along")
    # continuous fibres cross the 64-voxel crop: half the material lies in objects
    # longer than 0.4 of it (a Gaussian made pieces: half the material under 19 voxels)
    w, L = t.columns["n_voxels"], t.lengths
    order = np.argsort(L)
    median_by_material = L[order][np.searchsorted(np.cumsum(w[order]), 0.5 * w.sum())]
    assert median_by_material > 0.4 * 64
