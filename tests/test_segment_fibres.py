"""Fibres: objects longer than the view, smoothed along their own axes (segment/orient.py)."""

import numpy as np
import pytest
from scipy import ndimage

from xraypack.rodtable import RodTable
from xraypack.segment import segment_volume
from xraypack.segment.orient import REACH, axis_ridges, local_axes, smooth_along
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


def test_axis_ridges_give_one_line_per_touching_fibre():
    # two parallel fibres 5 voxels across, touching, blurred and noisy, along x
    n = 40
    z, y = np.meshgrid(np.arange(n) + 0.5, np.arange(n) + 0.5, indexing="ij")
    r1, r2 = np.hypot(z - 20, y - 17.5), np.hypot(z - 20, y - 22.5)
    cross = ((r1 < 2.5) | (r2 < 2.5)).astype(np.float32)
    vol = ndimage.gaussian_filter(np.repeat(cross[:, :, None], n, axis=2), 1.0)
    vol += np.random.default_rng(0).normal(0.0, 0.1, vol.shape).astype(np.float32)
    smoothed = smooth_along(vol)
    labels, k = axis_ridges(smoothed, smoothed > 0.5)
    assert k == 2
    for lab in (1, 2):
        zz, yy, xx = np.nonzero(labels == lab)
        assert xx.min() == 0 and xx.max() == n - 1          # from face to face
        assert np.abs(zz + 0.5 - 20).max() <= 1.0           # on an axis (within a voxel)
        assert min(np.abs(yy + 0.5 - 17.5).max(), np.abs(yy + 0.5 - 22.5).max()) <= 1.0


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


def _faint_ply(cnr, seed=1, *, factor=0.4, stretch=4, per_fibre=2):
    """:func:`_fibre_ply` whose fibres fade: `per_fibre` stretches of each, `stretch` voxels long at
    random x, keep `factor` of their contrast over the matrix (as a real composite's fibres do)."""
    truth, data = _fibre_ply(gap=1.0, cnr=cnr, seed=seed)
    data = data.astype(np.float32)
    nz, ny, nx = data.shape
    z, y = np.meshgrid(np.arange(nz) + 0.5, np.arange(ny) + 0.5 - 24.0, indexing="ij")
    r = np.stack([np.hypot(z - cz, y - cy) for cy, cz in truth.centers[:, 1:]])
    matrix = float(np.median(data[r.min(axis=0) > 3.5]))
    rng = np.random.default_rng(seed)
    for inside in r < 3.0:
        for x0 in rng.integers(2, nx - 2 - stretch, per_fibre):
            part = data[:, :, x0:x0 + stretch]
            part[inside] = matrix + (part[inside] - matrix) * factor
    return truth, np.clip(np.round(data), 0, 255).astype(np.uint8)


def _matched(truth, table, view=48.0):
    """Fibres with a found object on their line: within a voxel and 3 degrees, at least 0.9 of the view long."""
    n = 0
    for y, z in truth.centers[:, 1:]:
        d = np.hypot(table.centers[:, 1] - y, table.centers[:, 2] - z)
        k = int(np.argmin(d))
        n += bool(d[k] < 1.0 and abs(table.axes[k, 0]) > np.cos(np.radians(3.0)) and table.lengths[k] > 0.9 * view)
    return n


@pytest.mark.parametrize("cnr, denoise", [(6.0, "auto"), (4.0, "along"), (3.0, "along")])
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


def test_fibres_that_fade_in_stretches_come_out_whole():
    # each fibre keeps 0.4 of its contrast over two 4-voxel stretches: its core breaks there,
    # its axis line does not (the ply's 72 fibres matched 26 when the markers were the cores)
    truth, data = _faint_ply(cnr=4.0, seed=1)
    res = segment_volume(data, voxel_size=1.0, denoise="along")
    assert res.report["rod_length_from"].startswith("no rod end seen")
    assert _matched(truth, res.table) >= 0.75 * truth.n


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
    # The truth: plies of fibres with no end in view. The middle ply's run along x (the structure
    # tensor: within 10 degrees), so each of them crosses the whole crop, 64 voxels or more; the
    # plies at +-45 degrees cross it in chords of median 40, all plies together of median 64, i.e.
    # aspect 14 at the 4.6 voxels across found. Half of that, by count: the markers broke the fibres
    # into pieces of median aspect 4.6 (x-ply pieces of median length 24).
    axes = local_axes(ndimage.gaussian_filter(np.asarray(vol.data, dtype=np.float32), 1.0))
    assert np.median(np.abs(axes[:, 24:40, :, 2])) > np.cos(np.radians(10.0))
    along_x = np.abs(t.axes[:, 0]) > np.cos(np.radians(10.0))
    assert np.median(L[along_x]) > 0.6 * 64
    assert np.median(L / t.diameters) > 7.0
