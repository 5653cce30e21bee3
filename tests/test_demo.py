"""``xraypack demo``: the end-to-end job and its report.

The full run needs every stage of the pipeline; a stage that cannot run on
this machine (no off-screen OpenGL) is reported by the demo, and the full-run
test is then skipped with that reason (a stage that *fails* fails the test).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from test_report import links_of
from xraypack import demo


def _check_links(report):
    links = links_of(report)
    for link in links:
        assert not link.startswith(("/", "http")) and (report.parent / link).is_file(), link
    return links


def test_missing_stage_is_reported_and_dependants_skipped(tmp_path, monkeypatch):
    def sample(self, rec):
        raise demo.StageUnavailable("stage sample not available: the bundled sample file "
                                    "xraypack/data/no_such_sample.tif is not in this installation")

    monkeypatch.setattr(demo._Demo, "sample", sample)
    messages = []
    with pytest.raises(demo.DemoIncomplete, match="stage sample not available") as info:
        demo.run_demo(tmp_path / "out", progress=messages.append)
    err = info.value
    assert set(err.failed) == set(demo.STAGES)
    assert err.failed["segment"] == "stage segment skipped: needs stage sample"
    assert "no_such_sample.tif" in err.failed["sample"]
    report = tmp_path / "out" / "report.html"
    assert err.report == report and report.is_file()
    text = report.read_text()
    assert "INCOMPLETE" in text and "stage sample not available" in text
    _check_links(report)
    assert any("sample" in m for m in messages)
    # nothing else left behind (no temporary folders)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_failing_stage_is_reported_with_its_error(tmp_path, monkeypatch):
    def sample(self, rec):
        raise ZeroDivisionError("boom")

    monkeypatch.setattr(demo._Demo, "sample", sample)
    with pytest.raises(demo.DemoIncomplete, match="stage sample failed: ZeroDivisionError: boom"):
        demo.run_demo(tmp_path / "out", progress=None)


@pytest.fixture(scope="module")
def full_demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    try:
        result = demo.run_demo(out, progress=None)
    except demo.DemoIncomplete as err:
        failed = {k: v for k, v in err.failed.items() if "not available" not in v and "skipped" not in v}
        if failed:
            pytest.fail("; ".join(failed.values()))
        pytest.skip(f"demo not runnable on this machine: {next(iter(err.failed.values()))}")
    return result


def test_demo_end_to_end(full_demo):
    from PIL import Image

    from xraypack.rodtable import read_rod_table

    r = full_demo
    assert r.report.is_file() and all(s.status == "ok" for s in r.stages.values())
    links = _check_links(r.report)
    for name in ("render.png", "render_cutaway.png", "segcheck.png", "rods.csv"):
        assert name in links
    for link in links:
        if link.endswith(".png"):
            with Image.open(r.out_dir / link) as im:
                assert min(im.size) >= 200
                arr = np.asarray(im.convert("L"), dtype=float)
            assert arr.std() > 5, link
    table = read_rod_table(r.out_dir / "rods.csv")
    text = r.report.read_text()
    assert f"<td>{table.n}</td>" in text
    assert r.seconds > 0  # its run time is a benchmark's business, not a test's
    acc = dict(line.split(",") for line in (r.out_dir / "accuracy.csv").read_text().splitlines()[1:])
    truth = read_rod_table(r.out_dir / "truth.csv")
    assert int(acc["n_truth"]) == truth.n and int(acc["n_found"]) == table.n
    # the report shows the numbers of the files it links
    assert f"<td>{truth.n}</td>" in text and f"<td>{acc['n_matched']}</td>" in text
    assert f"<td>{float(acc['recall']):.4g}</td>" in text
    assert float(acc["recall"]) > 0.5, "the demo's segmentation misses most true rods"
    # the analyser's numbers with their standard errors, as in profiles/summary.json
    import html
    import json

    from xraypack.report import format_number

    s = json.loads((r.out_dir / "profiles" / "summary.json").read_text())
    assert s["bootstrap_resamples"] == 200 and s["phi_inf_err"] > 0
    for key in ("phi_inf", "S", "side_C", "top_delta_phi_over_phi_inf"):
        assert html.escape(format_number((s[key], s[key + "_err"]))) in text, key


@pytest.mark.slow
def test_demo_without_opengl_skips_only_the_pictures(tmp_path):
    import os

    from test_render import BROKEN_GL

    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "xraypack", "demo", "-o", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300, env={**os.environ, **BROKEN_GL})
    if "not available" in proc.stderr and "stage render" not in proc.stderr.splitlines()[-1]:
        pytest.skip(f"demo not runnable on this machine: {proc.stderr.splitlines()[-1]}")
    assert proc.returncode == 1
    last = proc.stderr.strip().splitlines()[-1]
    assert "stage render not available" in last and "libegl1" in last
    links = _check_links(out / "report.html")
    assert "segcheck.png" in links and "profiles/phi_z.png" in links and "render.png" not in links


def test_demo_frame_puts_each_rod_centre_in_its_label(full_demo):
    """The voxel -> mm mapping the demo hands to the figures matches the segmentation's rod table."""
    d = full_demo.data
    table, labels = d["table"], d["labels"]
    (z0, y0, x0), (dz, dy, dx) = d["origin_mm"], d["voxel_size"]
    # voxel (k, j, i) has its centre at (z0 + (k + 0.5) dz, ...): the voxel holding point p
    k = np.floor((table.centers[:, 2] - z0) / dz).astype(int)
    j = np.floor((table.centers[:, 1] - y0) / dy).astype(int)
    i = np.floor((table.centers[:, 0] - x0) / dx).astype(int)
    inside = (k >= 0) & (k < labels.shape[0]) & (j >= 0) & (j < labels.shape[1]) & (i >= 0) & (i < labels.shape[2])
    assert inside.all()
    hit = labels[k, j, i] == table.columns["label"]
    assert hit.mean() > 0.9, hit.mean()


def test_a_full_disk_ends_the_demo_with_one_line_naming_the_final_path(tmp_path, monkeypatch, capsys):
    from fulldisk import full_disk, left_in
    from xraypack import cli
    from xraypack.outputs import atomic_file

    def sample(self, rec):  # the first stage writes its first file
        with atomic_file(self.work / "sample.csv", what="rod table") as tmp:
            tmp.write_bytes(bytes(100_000))

    monkeypatch.setattr(demo._Demo, "sample", sample)
    with full_disk(tmp_path) as disk:
        assert cli.main(["demo", "-o", str(disk / "out"), "--no-render", "--quiet"]) == 2
        err = capsys.readouterr().err.splitlines()
        assert err == [f"xraypack demo: error: rod table {disk / 'out' / 'sample.csv'}: cannot write it: "
                       "No space left on device"]
        assert left_in(disk) == []
