"""The fast paths of the segmentation: the bucket-queue flood and the smoothing in slabs."""

import numpy as np
import pytest
from scipy import ndimage

from xraypack.segment.flood import flood


def _scene(rng, n=36):
    img = ndimage.gaussian_filter(rng.random((n, n + 4, n + 8)), 3)
    mask = img > np.percentile(img, 40)
    dist = ndimage.distance_transform_edt(mask).astype(np.float32)
    markers, k = ndimage.label(dist > 0.35 * dist.max(), structure=ndimage.generate_binary_structure(3, 1))
    return markers.astype(np.int32), mask, dist, k


def test_flood_in_place_gives_the_same_labels(rng):
    markers, mask, dist, k = _scene(rng)
    assert k >= 3
    ref = flood(markers, mask, dist)
    m = markers.copy()
    out = flood(m, mask, dist, out=m)
    assert out is m and np.array_equal(out, ref)
    # every seed keeps its label, nothing grows outside the mask
    assert np.array_equal(ref[markers > 0], markers[markers > 0])
    assert not ref[~mask].any()


def test_flood_of_two_seeds_on_a_bar_meets_half_way():
    # a bar of constant distance: both fronts advance one voxel per step (first in, first out)
    mask = np.ones((1, 1, 41), dtype=bool)
    dist = np.ones(mask.shape, dtype=np.float32)
    markers = np.zeros(mask.shape, dtype=np.int32)
    markers[0, 0, 0], markers[0, 0, -1] = 1, 2
    lab = flood(markers, mask, dist)[0, 0]
    assert (lab[:21] == 1).all() and (lab[21:] == 2).all()  # the middle voxel goes to the seed first in raster order


def test_flood_bad_input():
    a = np.zeros((3, 3, 3), dtype=np.int32)
    with pytest.raises(ValueError, match="differ"):
        flood(a, np.ones((3, 3, 2), bool), np.ones((3, 3, 3)))
    with pytest.raises(ValueError, match="positive"):
        flood(a - 1, np.ones((3, 3, 3), bool), np.ones((3, 3, 3)))
    with pytest.raises(ValueError, match="out"):
        flood(a, np.ones((3, 3, 3), bool), np.ones((3, 3, 3)), out=np.zeros((3, 3, 3), np.int64))


@pytest.mark.parametrize("threads,sigma", [(1, 0.8), (2, 0.76), (3, 2.5), (2, 6.0)])
def test_smooth_in_slabs_equals_scipy(rng, threads, sigma):
    from xraypack.segment.binarise import smooth

    data = (rng.random((70, 23, 31)) * 4000).astype(np.uint16)
    ref = ndimage.gaussian_filter(data.astype(np.float32), sigma)
    out = smooth(data, sigma, threads=threads)
    assert out.dtype == np.float32 and np.array_equal(out, ref)
    calls = []
    again = smooth(data, sigma, threads=threads, progress=lambda k, n: calls.append((k, n)))
    assert np.array_equal(again, ref)
    n = calls[-1][1]
    assert calls == [(k, n) for k in range(1, n + 1)] and n == -(-70 // max(16, -(-70 // (4 * threads))))


def test_relabel_is_numpy_lookup(rng):
    from xraypack.segment.relabel import relabel

    lab = rng.integers(0, 50, size=(9, 11, 13)).astype(np.int32)
    lut = rng.permutation(50).astype(np.int32)
    out = relabel(lab, lut)
    assert out.dtype == np.int32 and np.array_equal(out, lut[lab])
    ref, same = lut[lab], lab.copy()
    assert relabel(same, lut, out=same) is same and np.array_equal(same, ref)  # in place
    with pytest.raises(ValueError, match="outside"):
        relabel(lab, lut[:10])


@pytest.mark.parametrize("where", ["inside", "at a face", "everywhere"])
def test_distance_on_the_material_box_equals_the_whole_volume(rng, where):
    import edt

    from xraypack.segment.distance import distance_map

    b = np.zeros((40, 50, 60), dtype=bool)
    blob = ndimage.gaussian_filter(rng.random((14, 20, 18)), 2) > 0.5
    if where == "inside":
        b[10:24, 12:32, 20:38] = blob
    elif where == "at a face":
        b[0:14, 30:50, 20:38] = blob  # touches the bottom and the y = max faces
    else:
        b[:] = ndimage.gaussian_filter(rng.random(b.shape), 2) > 0.5
    sp = (0.3, 0.2, 0.25)
    ref = edt.edt(b.astype(np.uint8), anisotropy=sp, black_border=False).astype(np.float32)
    got = distance_map(b, sp)
    assert got.dtype == np.float32 and got.shape == b.shape
    assert np.array_equal(got, ref) and (got > 0).sum() == b.sum()
    assert not distance_map(np.zeros((3, 4, 5), bool), sp).any()


@pytest.mark.parametrize("case", ["blobs", "one deep region"])
def test_distance_slab_by_slab_equals_the_whole_transform(rng, case):
    # the slab mode (used when a progress bar is drawn) must give scipy's exact
    # distances; a region deeper than the first halo forces the halo to grow
    from xraypack.segment.distance import distance_map

    sp = (0.3, 0.2, 0.25)
    if case == "blobs":
        b = ndimage.gaussian_filter(rng.random((90, 30, 30)), 2) > 0.5
    else:
        b = np.ones((90, 30, 30), dtype=bool)
        b[0] = False  # the nearest background of the top slices is 89 slices down
    ref = ndimage.distance_transform_edt(b, sampling=sp).astype(np.float32)
    calls = []
    got = distance_map(b, sp, progress=lambda done, total: calls.append((done, total)), slab=16)
    assert np.allclose(got, ref, rtol=1e-6, atol=0)
    assert np.array_equal(got, distance_map(b, sp))
    assert calls[-1] == (6, 6) and [c[0] for c in calls] == list(range(1, 7))
