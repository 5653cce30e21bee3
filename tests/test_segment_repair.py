"""Rod-model repair of flooded labels: overfull labels split, slivers and lengthwise halves absorbed."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from xraypack.rodtable import RodTable
from xraypack.segment.distance import distance_map
from xraypack.segment.flood import flood
from xraypack.segment.geometry import rod_geometry
from xraypack.segment.repair import RodModel, absorb_fragments, split_overfull
from xraypack.synth import render_volume

VS, D, L = 0.4, 3.2, 25.6  # 8 voxels per diameter, as the jammed benchmark at 0.4 mm


def _scene():
    # Three rods in contact: 0 and 1 crossing at 60 degrees, 2 side by side with 1
    # (parallel, touching along its length).
    c = np.array([[0.0, 0.0, 8.0], [0.0, 0.0, 8.0 + D], [0.0, D, 8.0 + D]])
    t60 = np.radians(60)
    u = np.array([[1.0, 0.0, 0.0], [np.cos(t60), np.sin(t60), 0.0], [np.cos(t60), np.sin(t60), 0.0]])
    c[2, :2] = c[1, :2] + D * np.array([-np.sin(t60), np.cos(t60)])
    t = RodTable(centers=c, axes=u, lengths=np.full(3, L), diameters=np.full(3, D), shape="cylinder",
                 container_radius=20.0, container_height=16.0, source="synthetic")
    frac, truth = render_volume(t, voxel_size=VS, shape=(40, 90, 90), labels=True)
    binary = ndimage.gaussian_filter(np.asarray(frac.data if hasattr(frac, "data") else frac, np.float32),
                                     1.5) > 0.5
    return t, binary, np.asarray(truth)


def _owner_of(labels, truth, i):
    vals, cnt = np.unique(labels[(truth == i + 1) & (labels > 0)], return_counts=True)
    return int(vals[np.argmax(cnt)]), float(cnt.max() / cnt.sum())


def test_a_label_holding_three_touching_rods_is_split_into_them():
    t, binary, truth = _scene()
    dist = distance_map(binary, (VS,) * 3)
    model = RodModel(radius=D / 2, length=L, voxel=VS)
    labels = np.where(binary, 1, 0).astype(np.int32)  # one label for all three rods
    geo = rod_geometry(labels, 1, spacing=(VS,) * 3, radius_hint=D / 2)
    assert geo.fill[0] > 1.4  # three rods' volume about one axis
    markers, m, split = split_overfull(labels, geo, dist, model, spacing=(VS,) * 3)
    assert split == 1 and m == 3
    relabelled = flood(markers, binary, dist)
    owners = [_owner_of(relabelled, truth, i) for i in range(3)]
    assert len({o for o, _ in owners}) == 3, owners
    assert all(share > 0.9 for _, share in owners), owners


def test_a_sliver_joins_the_rod_it_shares_most_faces_with():
    t, binary, truth = _scene()
    labels = truth.astype(np.int32) * binary
    # the outer shell (beyond 0.65 a) of one side of rod 0 becomes label 4: a sliver
    # hugging the rod, as the flood leaves where a rod's core was split lengthwise
    nz, ny, _ = labels.shape
    z = (np.arange(nz) + 0.5) * VS - 8.0
    y = (np.arange(ny) + 0.5) * VS - 0.5 * ny * VS
    zz, yy = np.meshgrid(z, y, indexing="ij")
    sliver = (labels == 1) & ((np.hypot(zz, yy) > 0.65 * D / 2) & (yy > 0))[:, :, None]
    labels[sliver] = 4
    geo = rod_geometry(labels, 4, spacing=(VS,) * 3, radius_hint=D / 2)
    assert geo.fill[3] < 0.4
    model = RodModel(radius=D / 2, length=L, voxel=VS)
    out, m, merged, mapping = absorb_fragments(labels, geo, model, spacing=(VS,) * 3)
    assert m == 3 and mapping[4] == mapping[1]
    assert len({mapping[1], mapping[2], mapping[3]}) == 3


def _five_rods():
    # the three rods of _scene and two lone parallel rods below them: the labels' median diameter is a whole rod's
    t60 = np.radians(60)
    u60 = np.array([np.cos(t60), np.sin(t60), 0.0])
    c = np.array([[0.0, 0.0, 8.0], [0.0, 0.0, 8.0 + D], [0.0, 0.0, 8.0 + D], [0.0, -12.0, 8.0 - D],
                  [0.0, 12.0, 8.0 - D]])
    c[2, :2] = c[1, :2] + D * np.array([-np.sin(t60), np.cos(t60)])
    u = np.array([[1.0, 0.0, 0.0], u60, u60, [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    t = RodTable(centers=c, axes=u, lengths=np.full(5, L), diameters=np.full(5, D), shape="cylinder",
                 container_radius=20.0, container_height=16.0, source="synthetic")
    frac, truth = render_volume(t, voxel_size=VS, shape=(40, 90, 90), labels=True)
    binary = ndimage.gaussian_filter(np.asarray(frac.data, np.float32), 1.5) > 0.5
    return np.asarray(truth).astype(np.int32) * binary


def _halve(labels, k, new):
    """Label `k` cut lengthwise by the vertical plane through its axis; one half becomes label `new`."""
    idx = np.argwhere(labels == k).astype(float)
    ctr = idx.mean(axis=0)
    axis = np.linalg.eigh(np.cov((idx - ctr).T))[1][:, -1]
    across = np.cross(axis, [1.0, 0.0, 0.0])   # horizontal (image order z, y, x), across the axis
    labels[tuple(idx[(idx - ctr) @ across > 0].astype(int).T)] = new


def test_the_two_lengthwise_halves_of_one_rod_join():
    # rod 1 (label 2) cut along its axis: two labels of its full length, filling 0.75 of their own cylinders
    # (neither short nor a sliver), of about half its diameter, side by side
    labels = _five_rods()
    _halve(labels, 2, 6)
    geo = rod_geometry(labels, 6, spacing=(VS,) * 3, radius_hint=D / 2)
    assert np.all(geo.length[[1, 5]] > 0.9 * L) and np.all(geo.fill[[1, 5]] > 0.6)
    assert np.all(geo.diameter[[1, 5]] < 0.7 * np.median(geo.diameter))
    out, m, merged, mapping = absorb_fragments(labels, geo, RodModel(radius=D / 2, length=L, voxel=VS),
                                               spacing=(VS,) * 3)
    assert m == 5 and mapping[6] == mapping[2]
    assert len({int(mapping[k]) for k in (1, 2, 3, 4, 5)}) == 5


def test_half_a_rod_beside_its_parallel_neighbour_stays_a_rod_of_its_own():
    # rod 2 (label 3) touches rod 1 along its length; with either half of it gone, what is left is a thin label
    # of a rod's length beside a parallel rod: their union is wider than one rod, so they stay apart
    for gone in (3, 6):
        labels = _five_rods()
        _halve(labels, 3, 6)
        labels[labels == gone] = 0
        labels[labels == 6] = 3
        geo = rod_geometry(labels, 5, spacing=(VS,) * 3, radius_hint=D / 2)
        assert geo.diameter[2] < 0.7 * np.median(geo.diameter)
        out, m, merged, mapping = absorb_fragments(labels, geo, RodModel(radius=D / 2, length=L, voxel=VS),
                                                   spacing=(VS,) * 3)
        assert m == 5 and merged == 0


def test_a_rod_flooded_as_a_hollow_shell_does_not_join_its_neighbour():
    # rod 2 (label 3) keeps only its voxels beyond 0.6 of its radius: 0.65 of its voxels, filling 0.46 of its
    # cylinder (a sliver's fill), along its parallel neighbour rod 1; the two would hold 1.6 rods' voxels
    labels = _five_rods()
    idx = np.argwhere(labels == 3).astype(float)
    ctr = idx.mean(axis=0)
    axis = np.linalg.eigh(np.cov((idx - ctr).T))[1][:, -1]
    d = idx - ctr
    rho = np.linalg.norm(d - np.outer(d @ axis, axis), axis=1) * VS
    labels[tuple(idx[rho < 0.6 * D / 2].astype(int).T)] = 0
    geo = rod_geometry(labels, 5, spacing=(VS,) * 3, radius_hint=D / 2)
    assert geo.fill[2] < 0.5 and geo.n_voxels[2] > 0.6 * np.median(geo.n_voxels)
    out, m, merged, mapping = absorb_fragments(labels, geo, RodModel(radius=D / 2, length=L, voxel=VS),
                                               spacing=(VS,) * 3)
    assert m == 5 and merged == 0


def test_the_tip_of_a_rod_reaching_into_the_view_is_not_a_sliver():
    # rod 2 crosses the volume's x face at 45 degrees, 1 mm of its end inside, touching
    # rod 1: its oblique cut fills about half of its cylinder, as a sliver would
    a = np.radians(45)
    u = np.array([np.cos(a), np.sin(a), 0.0])
    t = RodTable(centers=np.array([[1.0 + D / 2 + 0.05, 12.0, 8.0], np.array([1.0, 12.0, 8.0]) - u * L / 2]),
                 axes=np.array([[0.0, 1.0, 0.0], u]), lengths=np.full(2, L), diameters=np.full(2, D),
                 shape="cylinder", container_radius=40.0, container_height=16.0, source="synthetic")
    frac, truth = render_volume(t, voxel_size=VS, shape=(40, 100, 120), origin=(0.0, -10.0, -30.0), labels=True)
    x0 = 75  # the view starts at x = 0
    labels = (np.asarray(truth) * (np.asarray(frac.data) > 0.5)).astype(np.int32)[:, :, x0:]
    geo = rod_geometry(labels, 2, spacing=(VS,) * 3, radius_hint=D / 2)
    assert geo.edge[1] and not geo.edge[0] and 0.4 < geo.fill[1] < 0.6
    out, m, merged, mapping = absorb_fragments(labels, geo, RodModel(radius=D / 2, length=L, voxel=VS),
                                               spacing=(VS,) * 3)
    assert m == 2 and mapping[1] != mapping[2]


def test_repair_reports_progress_to_the_end():
    # the three touching rods give one joined core at the core level: one split step
    # plus the merge step, and the last report is complete
    from xraypack.segment.markers import CORE_LEVEL
    from xraypack.segment.repair import repair_markers

    t, binary, truth = _scene()
    dist = distance_map(binary, (VS,) * 3)
    cores, n = ndimage.label(dist > CORE_LEVEL * D / 2)
    model = RodModel(radius=D / 2, length=L, voxel=VS)
    calls = []
    markers, m, rep = repair_markers(cores.astype(np.int32), n, dist, model, spacing=(VS,) * 3,
                                     progress=lambda done, total: calls.append((done, total)))
    assert rep.split >= 1 and m >= 3
    # one step per joined core tried (at least the ones split) and one for the merge
    assert calls[-1][0] == calls[-1][1] >= rep.split + 1
    assert [c[0] for c in calls] == sorted(c[0] for c in calls)


def test_collinear_pieces_of_broken_cores_merge_into_one_marker_per_rod():
    # nine parallel rods (radius 4 voxels, 40 long), each core cut into three pieces by gaps
    from xraypack.segment.markers import CORE_LEVEL
    from xraypack.segment.repair import repair_markers

    a, length, pitch = 4.0, 40, 12
    yy, xx = np.mgrid[:pitch, :pitch] - (pitch - 1) / 2.0
    disk = a - np.hypot(yy, xx)
    dist = np.zeros((length + 6, 3 * pitch, 3 * pitch), np.float32)
    markers = np.zeros(dist.shape, np.int32)
    label = 0
    for j in range(3):
        for i in range(3):
            box = (slice(3, 3 + length), slice(j * pitch, (j + 1) * pitch), slice(i * pitch, (i + 1) * pitch))
            dist[box] = np.maximum(disk, 0.0)[None]
            for lo, hi in ((3, 14 + i), (16 + i, 26 + j), (28 + j, length - 3)):
                label += 1
                markers[box][lo:hi][:, disk > CORE_LEVEL * a] = label
    model = RodModel(radius=a, length=float(length), voxel=1.0)
    out, m, rep = repair_markers(markers.copy(), label, dist, model, spacing=(1.0, 1.0, 1.0))
    assert label == 27 and m == 9 and rep.merged == 18
    for j in range(3):   # one marker per rod column
        for i in range(3):
            col = out[:, j * pitch:(j + 1) * pitch, i * pitch:(i + 1) * pitch]
            assert len(np.unique(col[col > 0])) == 1
    # rods longer than the view: no length bounds a union, the pieces end to end on one axis join
    out_inf, m_inf, rep_inf = repair_markers(markers, label, dist, RodModel(radius=a, length=float("inf"), voxel=1.0),
                                             spacing=(1.0, 1.0, 1.0))
    assert m_inf == 9 and rep_inf.merged == 18
    for j in range(3):
        for i in range(3):
            col = out_inf[:, j * pitch:(j + 1) * pitch, i * pitch:(i + 1) * pitch]
            assert len(np.unique(col[col > 0])) == 1


def test_grey_crops_of_values_made_on_demand_are_taken_as_they_are():
    from xraypack.segment.repair import grey_crops

    ramp = np.arange(10 * 12 * 14, dtype=np.float32).reshape(10, 12, 14)
    calls = []

    def make():
        calls.append(1)
        return ramp

    crop = grey_crops(make, 5.0, smoothing=0.0)
    assert not calls                                     # nothing made before a crop is asked for
    sl = (slice(2, 6), slice(3, 9), slice(1, 13))
    got = crop(sl)
    part = ramp[sl]
    # air 0 and the crop's 99th percentile 1, no smoothing
    assert np.allclose(got, (part - 5.0) / (np.percentile(part, 99) - 5.0), atol=1e-6)
    crop(sl)
    assert len(calls) == 1


def test_split_grey_switches_where_the_crops_gaussian_leaves_too_much_noise():
    from xraypack.segment.repair import GREY_MIN_CNR, GREY_SMOOTH, split_grey_along

    white = np.random.default_rng(0).standard_normal((64, 64, 64))
    gain = 1.0 / ndimage.gaussian_filter(white, GREY_SMOOTH)[8:-8, 8:-8, 8:-8].std()   # measured, about 9.3
    edge = GREY_MIN_CNR / gain
    assert split_grey_along(0.97 * edge, 1.0)
    assert not split_grey_along(1.03 * edge, 1.0)
    assert not split_grey_along(0.5 * edge, 0.0)   # not denoised: the raw values
