"""Progress bars: what they report, and that they stay silent unless asked or on a terminal."""

import io
import re
import subprocess
import sys

import numpy as np
from scipy import ndimage

from conftest import ROOT
from xraypack.progress import Bar, bars_enabled
from xraypack.rodtable import RodTable


class _Tty(io.StringIO):
    def isatty(self):
        return True


def _last_percent(text):
    return [int(m) for m in re.findall(r"\]\s+(\d+) %", text)]


def test_bar_is_silent_off_a_terminal_and_when_disabled():
    s = io.StringIO()  # not a terminal: the default draws nothing
    with Bar("x", 10, stream=s) as bar:
        for _ in range(10):
            bar.update()
    assert bar.done == 10 and s.getvalue() == ""
    t = _Tty()
    with Bar("x", 10, stream=t, enabled=False) as bar:
        bar.update(10)
    assert t.getvalue() == ""
    assert bars_enabled(None, _Tty()) and not bars_enabled(None, io.StringIO()) and bars_enabled(True, io.StringIO())


def test_bar_counts_reach_the_total_and_the_line_is_erased():
    t = _Tty()
    bar = Bar("stage", 7, stream=t, interval=0.0)
    for _ in range(9):  # more steps than the total: clipped
        bar.update()
    assert bar.done == 7
    pct = _last_percent(t.getvalue())
    assert pct == sorted(pct) and pct[0] == 14 and pct[-1] == 100  # 1/7, then up to 7/7
    assert t.getvalue().count("#" * 30) >= 1  # a full bar was drawn
    bar.close()
    assert t.getvalue().endswith("\r") and t.getvalue().rsplit("\r", 2)[-2].strip() == ""


def test_flood_progress_reaches_its_total(rng):
    from xraypack.segment.flood import flood

    img = ndimage.gaussian_filter(rng.random((30, 30, 30)), 2)
    mask = img > np.percentile(img, 40)
    dist = ndimage.distance_transform_edt(mask).astype(np.float32)
    markers, _ = ndimage.label(dist > 0.6 * dist.max())
    calls = []
    lab = flood(markers, mask, dist, progress=lambda d, t: calls.append((d, t)))
    total = int(mask.sum() + (markers > 0).sum())
    assert len(calls) > 10 and all(t == total for _, t in calls)
    done = [d for d, _ in calls]
    assert done == sorted(done) and done[-1] == total
    # the voxels taken from the queue before the last call: every voxel flooded (plus the seeds)
    flooded = int(((lab > 0) & (markers == 0)).sum())
    assert flooded < done[-2] <= total
    assert np.array_equal(lab, flood(markers, mask, dist))  # reporting does not change the flood


def _scene():
    from xraypack.synth import render_volume

    t = RodTable(centers=[[0, 0, 1.0], [0, 0, 2.5]], axes=[[1, 0, 0.1], [0, 1, 0]], lengths=[4.0, 4.0],
                 diameters=[1.0, 1.0], shape="cylinder", container_radius=3, container_height=4, source="synthetic")
    frac = render_volume(t, voxel_size=0.1, shape=(40, 60, 60)).data
    return (1000 + 2000 * ndimage.gaussian_filter(frac, 1.0)).astype(np.uint16)


def test_pipeline_bars_only_when_asked(capsys):
    from xraypack.segment import segment_volume

    vol = _scene()
    res = segment_volume(vol, voxel_size=0.1)  # default: no bars
    assert res.table.n == 2 and capsys.readouterr().err == ""
    segment_volume(vol, voxel_size=0.1, bars=True)
    err = capsys.readouterr().err
    for stage in ("flood", "geometry"):
        assert re.search(rf"segment: {stage}\s+\[#+\]\s+100 %", err), err
    res = segment_volume(vol, voxel_size=0.1, chunk_size=20, bars=True)
    err = capsys.readouterr().err
    assert res.table.n == 2 and re.search(r"segment: rods\s+\[#+\]\s+100 %", err), err


def test_cli_progress_flags(tmp_path):
    from xraypack.volume import write_volume

    folder = tmp_path / "slices"
    folder.mkdir()
    vol = _scene()
    for k, sl in enumerate(vol):  # a folder of slices is read slice by slice (load bar)
        write_volume(folder / f"s{k:03d}.tif", sl[None], voxel_size=0.1)

    def run(*flags):
        r = subprocess.run([sys.executable, "-m", "xraypack", "segment", folder, "-o", tmp_path / "r.csv",
                            *flags], cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        return r.stderr

    assert run() == ""  # stderr is a pipe, not a terminal: nothing
    assert run("--quiet") == ""
    err = run("--progress")
    assert re.search(r"segment: load\s+\[#+\]\s+100 %", err) and re.search(r"segment: flood\s+\[#+\]\s+100 %", err)


def test_read_volume_reports_every_slice(tmp_path):
    from xraypack.volume import read_volume, write_volume

    vol = _scene()[:37]
    folder = tmp_path / "s"
    folder.mkdir()
    for k, sl in enumerate(vol):
        write_volume(folder / f"s{k:03d}.tif", sl[None], voxel_size=0.1)
    calls = []
    got = read_volume(folder, progress=lambda d, t: calls.append((d, t)))
    assert np.array_equal(got.data, vol)
    assert calls[-1] == (37, 37) and [d for d, _ in calls] == sorted(d for d, _ in calls)
