"""Progress and logging: what the bars and stage records report, silent unless asked or on a terminal."""

import io
import logging
import re
import subprocess
import sys

import numpy as np
import pytest
from scipy import ndimage

from conftest import ROOT
from xraypack.errors import InputError
from xraypack.progress import Bar, TqdmBar, bars_enabled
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


def test_pipeline_is_silent_unless_asked_and_logs_every_stage(capsys, caplog):
    from xraypack.segment import segment_volume

    vol = _scene()
    seen = []
    with caplog.at_level(logging.INFO, logger="xraypack"):
        res = segment_volume(vol, voxel_size=0.1, progress=lambda stage, dt: seen.append((stage, dt)))
    assert res.table.n == 2
    out = capsys.readouterr()
    assert out.err == "" and out.out == ""  # no handler configured: nothing printed
    # one record and one callback per lap, and their times add up to the timings
    stages = [r.getMessage().split()[1] for r in caplog.records if r.name == "xraypack.segment.clock"]
    assert stages == [s for s, _ in seen] and set(stages) == set(res.timings)
    for stage, total in res.timings.items():
        assert sum(dt for s, dt in seen if s == stage) == pytest.approx(total, rel=1e-12)


class _Counted(TqdmBar):
    made = []

    def __init__(self, label, total, *, stream=None):
        super().__init__(label, total, stream=io.StringIO())
        _Counted.made.append(self)


def test_progress_true_draws_tqdm_bars_that_reach_their_totals(monkeypatch, capsys):
    pytest.importorskip("tqdm")
    import xraypack.progress as progress
    from xraypack.segment import segment_volume

    monkeypatch.setattr(progress, "TqdmBar", _Counted)
    _Counted.made.clear()
    segment_volume(_scene(), voxel_size=0.1, progress=True)
    labels = [b.label.split()[1] for b in _Counted.made]
    assert {"flood", "geometry", "repair"} <= set(labels)
    for b in _Counted.made:
        assert b.closed and b.done == b.total and b._bar.n == b.total, (b.label, b.done, b.total)
    assert capsys.readouterr().err == ""  # the bars went to their own stream


def test_progress_true_without_tqdm_draws_the_builtin_bar(monkeypatch, capsys):
    from xraypack.segment import segment_volume

    monkeypatch.setitem(sys.modules, "tqdm", None)
    res = segment_volume(_scene(), voxel_size=0.1, chunk_size=20, progress=True)
    err = capsys.readouterr().err
    assert res.table.n == 2 and re.search(r"segment: rods\s+\[#+\]\s+100 %", err), err
    with pytest.raises(InputError, match="progress: 'yes' is not"):
        segment_volume(_scene(), voxel_size=0.1, progress="yes")


def test_deprecated_verbose_and_bars_still_work(capsys):
    from xraypack.segment import segment_volume

    vol = _scene()
    with pytest.warns(DeprecationWarning, match="bars= is deprecated"):
        segment_volume(vol, voxel_size=0.1, bars=True)
    err = capsys.readouterr().err
    for stage in ("flood", "geometry"):
        assert re.search(rf"segment: {stage}\s+\[#+\]\s+100 %", err), err
    seen = []
    with pytest.warns(DeprecationWarning, match="verbose= is deprecated"):
        segment_volume(vol, voxel_size=0.1, verbose=True, progress=lambda stage, dt: seen.append(stage))
    err = capsys.readouterr().err
    assert [line.split()[1] for line in err.splitlines()] == seen and "flood" in seen  # a line per lap
    with pytest.raises(TypeError, match="unexpected keyword argument 'verbos'"):
        segment_volume(vol, voxel_size=0.1, verbos=True)


def test_stderr_handler_overwrites_transient_lines_only_on_a_terminal():
    from xraypack.logs import StderrHandler

    for stream, end in ((_Tty(), "\r"), (io.StringIO(), "\n")):
        h = StderrHandler(stream)
        log = logging.getLogger("xraypack.test.handler")
        log.addHandler(h)
        log.setLevel(logging.INFO)
        try:
            log.info("stage ...", extra={"transient": True})
            log.info("stage done")
        finally:
            log.removeHandler(h)
        assert stream.getvalue() == f"stage ...{end}stage done\n"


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
