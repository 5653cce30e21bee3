"""Sweeps: spec expansion, resumable Dask runs, and agreement with single runs."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from xraypack.errors import InputError
from xraypack.sweep import SUMMARY_COLUMNS, read_spec

ROOT = Path(__file__).resolve().parents[1]

SPEC = """
alpha = [{alphas}]
radius = [{radii}]
height = [{heights}]
n = {n}
seeds = [{seeds}]
"""


def write_spec(path, alphas="2, 4", radii="3.0", heights="6.0", n=12, seeds="0, 1"):
    path.write_text(SPEC.format(alphas=alphas, radii=radii, heights=heights, n=n, seeds=seeds))
    return path


def test_spec_expands_every_combination(tmp_path):
    spec = write_spec(tmp_path / "s.toml", alphas="1, 2, 4", radii="3, 4", heights="6", n="[10, 20]",
                      seeds="0, 1")
    packings = read_spec(spec)
    assert len(packings) == 3 * 2 * 1 * 2 * 2
    assert len({p.name for p in packings}) == len(packings)
    assert {p.alpha for p in packings} == {1.0, 2.0, 4.0} and {p.n for p in packings} == {10, 20}


def test_annealed_packing_of_a_spec_is_the_annealed_single_run(tmp_path):
    import sim
    from xraypack.sweep import run_packing

    spec = write_spec(tmp_path / "s.toml", alphas="4", radii="1.0", heights="2.0", n=96, seeds="0")
    spec.write_text(spec.read_text() + "anneal = 3\n")
    (p,) = read_spec(spec)
    assert p.anneal == 3 and p.name.endswith("_anneal3")  # never mixed up with the quench's table
    row = run_packing(p, tmp_path / "out")
    alone = sim.jam(4.0, 96, radius=1.0, height=2.0, seed=0, anneal=3)
    assert float(row["phi_j"]) == pytest.approx(alone.phi_j, rel=1e-12)


@pytest.mark.parametrize(
    "text,expect",
    [
        ("alpha = [2]\nradius=[3]\nheight=[6]\nn=10\n", "seeds"),
        ("alpha = [0.5]\nradius=[3]\nheight=[6]\nn=10\nseeds=[0]\n", "alpha must be >= 1"),
        ("alpha = [2]\nradius=[-3]\nheight=[6]\nn=10\nseeds=[0]\n", "radius"),
        ("alpha = [2]\nradius=[3]\nheight=[6]\nn=10\nseeds=[0]\ncolour='red'\n", "unknown key 'colour'"),
        ("alpha = [2\n", "not valid TOML"),
        ("alpha = ['x']\nradius=[3]\nheight=[6]\nn=10\nseeds=[0]\n", "not a number"),
        ("alpha = [2]\nradius=[3]\nheight=[6]\nn=10.5\nseeds=[0]\n", "whole number"),
        ("alpha = [2]\nradius=[3]\nheight=[6]\nn=10\nseeds=[0]\nanneal=-1\n", "anneal -1"),
        ("alpha = [2]\nradius=[3]\nheight=[6]\nn=10\nseeds=[0, -1]\n", "seeds must be >= 0, got -1"),
        ("alpha = [2]\nradius=[3]\nheight=[6]\nn=10\nseeds=[1e30]\n", "'seeds' value 1e+30 is not a whole number"),
        ("alpha = [2]\nradius=[3]\nheight=[6]\nn=10.0\nseeds=[0]\n", "'n' value 10.0 is not a whole number"),
    ],
)
def test_bad_spec_names_file_and_problem(tmp_path, text, expect):
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    with pytest.raises(InputError) as err:
        read_spec(spec)
    assert "bad.toml" in str(err.value) and expect in str(err.value)


def test_cli_bad_spec_exit_2_no_output(tmp_path):
    spec = tmp_path / "bad.toml"
    spec.write_text("alpha = [2]\n")
    out = subprocess.run([sys.executable, "-m", "xraypack", "sweep", str(spec), "-o", str(tmp_path / "out")],
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 2, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def read_summary(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_sweep_matches_single_runs_and_resumes(tmp_path):
    pytest.importorskip("distributed")
    import sim
    from xraypack.sweep import run_sweep

    # alpha = 40 rods cannot fit in these containers: those tasks fail, the rest must not.
    spec = write_spec(tmp_path / "s.toml", alphas="1, 3, 40", radii="3.0, 3.5, 4.0", heights="10.0",
                      seeds="0")
    out = tmp_path / "sweep"
    result = run_sweep(spec, out, workers=2, fit=True)
    assert len(result.rows) == 6 and len(result.rows) == len(list((out / "packings").glob("*.csv")))
    assert sorted(result.failures) == sorted(f"alpha40_n12_R{r}_H10_seed0" for r in ("3", "3.5", "4"))
    assert all("cannot fit" in msg for msg in result.failures.values())
    assert len(read_summary(out / "failures.csv")) == 3
    rows = read_summary(out / "summary.csv")
    # The summary is what 'xraypack fit' reads: the sweep fitted it at the end.
    fit_rows = read_summary(out / "fit" / "fit.csv")
    assert {"phi_inf_iso", "C_iso"} <= {r["parameter"] for r in fit_rows}
    assert tuple(rows[0].keys()) == SUMMARY_COLUMNS
    # Same phi_J as running each packing alone with the same seed.
    for row in rows[::3]:
        alone = sim.jam(float(row["alpha"]), int(row["n"]), radius=float(row["radius"]),
                        height=float(row["height"]), seed=int(row["seed"]))
        assert float(row["phi"]) == pytest.approx(alone.table.packing_fraction(), rel=1e-12)
        assert float(row["phi_j"]) == pytest.approx(alone.phi_j, rel=1e-12)
    # Rerun: nothing is recomputed and finished tables are untouched.
    stamps = {p: p.stat().st_mtime_ns for p in (out / "packings").glob("*.csv")}
    again = run_sweep(spec, out, workers=1, fit=False)
    assert again.skipped == 6 and len(again.failures) == 3
    assert {p: p.stat().st_mtime_ns for p in (out / "packings").glob("*.csv")} == stamps
    assert read_summary(out / "summary.csv") == rows


@pytest.mark.slow
def test_killed_sweep_loses_no_finished_packing(tmp_path):
    pytest.importorskip("distributed")
    # The sweep: 3 alpha x 2 sizes x 2 seeds.
    spec = write_spec(tmp_path / "s.toml", alphas="1.5, 3, 6", radii="4.0, 5.0", heights="12.0", n=60)
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "xraypack", "sweep", str(spec), "-o", str(out), "--workers", "2", "--no-fit"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    deadline = time.time() + 300
    while time.time() < deadline and len(list((out / "packings").glob("*.csv"))) < 2:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = {p.name: p.read_bytes() for p in (out / "packings").glob("*.csv")}
    assert 2 <= len(finished) < 12
    from xraypack.rodtable import read_rod_table

    for path in (out / "packings").glob("*.csv"):  # whatever looks complete is complete
        assert read_rod_table(path).n == 60
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert len(read_summary(out / "summary.csv")) == 12
    for name, data in finished.items():
        assert (out / "packings" / name).read_bytes() == data
    # Every packing of the sweep is the packing a lone run with the same seed gives.
    import sim

    for row in read_summary(out / "summary.csv")[::5]:
        alone = sim.jam(float(row["alpha"]), int(row["n"]), radius=float(row["radius"]),
                        height=float(row["height"]), seed=int(row["seed"]))
        assert float(row["phi_j"]) == pytest.approx(alone.phi_j, rel=1e-12)


def test_scan_sweep_equals_segmenting_each_scan(tmp_path):
    pytest.importorskip("distributed")
    import shutil

    from xraypack.rodtable import read_rod_table
    from xraypack.samples import SAMPLE_ALPHA4
    from xraypack.segment import segment_volume
    from xraypack.volume import read_volume

    scans = tmp_path / "scans_in"
    scans.mkdir()
    for name in ("a.tif", "b.tif"):
        shutil.copy(SAMPLE_ALPHA4, scans / name)
    spec = tmp_path / "scans.toml"
    spec.write_text('scans = ["scans_in/*.tif"]\n[segment]\ntop_cut = 30.0\n')
    from xraypack.sweep import SCAN_SUMMARY_COLUMNS, run_sweep

    result = run_sweep(spec, tmp_path / "out", workers=1)
    assert not result.failures and len(result.rows) == 2
    rows = read_summary(tmp_path / "out" / "summary.csv")
    assert tuple(rows[0]) == SCAN_SUMMARY_COLUMNS
    direct = segment_volume(read_volume(scans / "a.tif"), top_cut=30.0).table
    for name in ("a", "b"):
        found = read_rod_table(tmp_path / "out" / "scans" / f"{name}.csv")
        assert found.n == direct.n and found.container_height == 30.0
        assert found.centers == pytest.approx(direct.centers, abs=1e-12)


def test_scan_spec_errors(tmp_path):
    from xraypack.sweep import read_scan_spec

    spec = tmp_path / "s.toml"
    spec.write_text('scans = ["nothing/*.tif"]\n')
    with pytest.raises(InputError, match="matches no file"):
        read_scan_spec(spec)
    spec.write_text('scans = ["*.toml"]\n[segment]\ncolour = 1\n')
    with pytest.raises(InputError, match="unknown segment option 'colour'"):
        read_scan_spec(spec)
    # a file no reader opens is named before any task starts (here the spec itself, as a scan)
    spec.write_text('scans = ["*.toml"]\n')
    with pytest.raises(InputError, match=r"volume .*s\.toml: not a volume format"):
        read_scan_spec(spec)


@pytest.mark.parametrize("option, expect", [
    ("container_center = [1, 2, 3]", "container_center: expected two numbers (x, y) in mm, got [1, 2, 3]"),
    ("container_center = ['a', 2]", "container_center: expected two numbers"),
    ("container_radius = -4", "container_radius: must be a positive length in mm, got -4"),
    ("rod_length = 0", "rod_length: must be a positive length"),
    ("voxel_size = [0.4, 0.4]", "voxel_size: expected 1 or 3 values"),
    ("threshold = 'magic'", "threshold: 'magic' is not one of midpoint, otsu, hysteresis"),
    ("denoise = -1", "denoise: must be 'auto', true, false or a positive sigma, got -1"),
    ("flip_z = 'yes'", "flip_z: must be true or false"),
    ("shape = 'cube'", "shape: 'cube' is not one of cylinder, spherocylinder"),
])
def test_scan_spec_options_are_checked_before_any_task(tmp_path, option, expect):
    from xraypack.sweep import read_scan_spec

    spec = tmp_path / "s.toml"
    spec.write_text(f'scans = ["*.toml"]\n[segment]\n{option}\n')
    with pytest.raises(InputError) as err:
        read_scan_spec(spec)
    assert str(err.value).startswith(f"sweep spec {spec}: [segment] ") and expect in str(err.value), err.value


@pytest.mark.parametrize("args, expect", [
    (["--scheduler", "not an address"], "--scheduler 'not an address': not a scheduler address"),
    (["--workers", "0"], "--workers must be >= 1, got 0"),
    (["--scheduler", "tcp://127.0.0.1:1"], "cannot connect to the scheduler tcp://127.0.0.1:1"),  # nothing listens
])
def test_cli_bad_cluster_is_one_line_and_no_folder(tmp_path, capsys, args, expect):
    from xraypack import cli

    spec = write_spec(tmp_path / "s.toml")
    assert cli.main(["sweep", str(spec), "-o", str(tmp_path / "out"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0], err
    assert not (tmp_path / "out").exists()


def test_cli_folder_as_spec_says_so(tmp_path, capsys):
    from xraypack import cli

    assert cli.main(["sweep", str(tmp_path), "-o", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err == f"xraypack sweep: error: sweep spec {tmp_path}: is a folder, expected a TOML file\n"


def test_a_full_disk_leaves_neither_summary_nor_failures(tmp_path):
    """A summary without its failures would read as 'no packing failed'."""
    from fulldisk import full_disk, left_in
    from xraypack.sweep import write_summary

    row = {c: 1.0 for c in SUMMARY_COLUMNS} | {"path": "packings/a.csv"}
    with full_disk(tmp_path) as disk:
        with pytest.raises(InputError, match="cannot write it"):
            write_summary([row] * 200, disk / "summary.csv", failures={"a": "InputError: no space"})
        assert left_in(disk) == []
    write_summary([row], tmp_path / "summary.csv", failures={"b": "ValueError: x"})
    assert read_summary(tmp_path / "summary.csv")[0]["alpha"] == "1.0"
    assert read_summary(tmp_path / "failures.csv") == [{"task": "b", "error": "ValueError: x"}]
    write_summary([row], tmp_path / "summary.csv")  # a clean rerun removes the old failures
    assert not (tmp_path / "failures.csv").exists()


@pytest.mark.slow
def test_worker_killed_mid_sweep_loses_nothing(tmp_path):
    """A worker that dies mid-sweep: Dask reruns its task elsewhere, finished tables stay."""
    pytest.importorskip("distributed")
    import threading

    from distributed import Client, LocalCluster

    from xraypack.sweep import run_sweep

    spec = write_spec(tmp_path / "s.toml", alphas="1.5, 3", radii="4.0, 5.0", heights="12.0", n=40)
    out = tmp_path / "sweep"
    with LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address="127.0.0.1:0") as cluster:
        result = {}
        worker = threading.Thread(target=lambda: result.update(r=run_sweep(
            spec, out, scheduler=cluster.scheduler_address, fit=False)))
        worker.start()
        deadline = time.time() + 300
        while time.time() < deadline and not list((out / "packings").glob("*.csv")):
            time.sleep(0.1)
        finished = {p.name: p.read_bytes() for p in (out / "packings").glob("*.csv")}
        assert finished
        with Client(cluster) as client:
            victim = sorted(client.scheduler_info()["workers"])[0]
            try:
                client.run(os._exit, 1, workers=[victim])  # the nanny restarts it
            except Exception:  # the worker dies before it can answer: expected
                pass
        worker.join(600)
    r = result["r"]
    assert not r.failures and len(r.rows) == 8
    for name, data in finished.items():
        assert (out / "packings" / name).read_bytes() == data


def test_without_dask_the_sweep_says_how_to_install_it(tmp_path, monkeypatch):
    # Hide distributed: importing it raises ImportError, as on a machine without the extra.
    monkeypatch.setitem(sys.modules, "distributed", None)
    from xraypack.sweep import run_sweep

    spec = write_spec(tmp_path / "s.toml", alphas="2", radii="3.0", heights="10.0", seeds="0")
    with pytest.raises(InputError, match=r"pip install 'xraypack\[dask\]'"):
        run_sweep(spec, tmp_path / "out", workers=1)
    assert not (tmp_path / "out").exists()
