"""``xraypack simulate`` end to end: output table, summary, bad input."""

from __future__ import annotations

import signal
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from xraypack.rodtable import RodTable


def _run(*args):
    return subprocess.run([sys.executable, "-m", "xraypack", "simulate", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


def test_cylinder_run_writes_the_rod_table(tmp_path):
    out = tmp_path / "rods.csv"
    p = _run("--alpha", "1", "--n", "8", "--radius", "1", "--height", "2", "--seed", "0", "-o", str(out))
    assert p.returncode == 0, p.stderr
    t = RodTable.read(out)
    assert t.n == 8 and t.source == "simulation" and t.shape == "spherocylinder"
    assert t.container_radius == 1.0 and t.container_height == 2.0 and t.units == "arbitrary"
    assert t.meta["phi"] == pytest.approx(t.packing_fraction(), rel=1e-15)
    assert t.meta["geometry"] == "cylinder"
    # summary on stdout, progress on stderr
    assert "phi_J" in p.stdout and "L/R, L/H" in p.stdout and "contacts" in p.stdout
    assert "bisection" in p.stderr and "E/N" in p.stderr
    phi_j = float(p.stdout.split("phi_J")[1].split()[0])
    assert phi_j == pytest.approx(float(t.meta["phi_j"]), abs=1e-6)


def test_periodic_run(tmp_path):
    out = tmp_path / "box.csv"
    p = _run("--alpha", "1.5", "--n", "12", "--periodic", "--box", "3.5", "--quiet", "--units", "mm",
             "-o", str(out))
    assert p.returncode == 0, p.stderr
    assert p.stderr == ""
    t = RodTable.read(out)
    assert t.is_periodic and t.meta["box_size"] == 3.5 and t.units == "mm"
    np.testing.assert_allclose(t.lengths / t.diameters, 1.5)
    assert t.meta["verdicts"] == "quick" and "verdicts      quick" in p.stdout


def test_strict_run_says_so(tmp_path):
    out = tmp_path / "box.csv"
    p = _run("--alpha", "2", "--n", "32", "--periodic", "--box", "5", "--seed", "1", "--strict", "--quiet",
             "-o", str(out))
    assert p.returncode == 0, p.stderr
    t = RodTable.read(out)
    assert t.meta["verdicts"] == "strict" and t.meta["fit_status"] == "ok"
    assert f"undecided {t.meta['undecided']} (out of iterations" in p.stdout


def test_anneal_run_says_so(tmp_path):
    out = tmp_path / "box.csv"
    p = _run("--alpha", "2", "--n", "32", "--periodic", "--box", "5", "--seed", "0", "--anneal", "2", "--quiet",
             "-o", str(out))
    assert p.returncode == 0, p.stderr
    t = RodTable.read(out)
    assert t.meta["anneal"] == "2" and float(t.meta["anneal_amplitude"]) == 0.2  # meta is read back as text
    assert f"climbed {t.meta['anneal_levels']} levels of 0.01 ({t.meta['shakes']} shakes; undecided" in p.stdout
    assert "anneal " in p.stdout.split("run time")[1]  # the stage's time
    assert "warning" not in p.stderr  # rods anneal without a warning


def test_annealing_spheres_warns_in_one_line(tmp_path):
    out = tmp_path / "spheres.csv"
    p = _run("--alpha", "1", "--n", "16", "--periodic", "--box", "3", "--seed", "0", "--anneal", "1", "--quiet",
             "-o", str(out))
    assert p.returncode == 0, p.stderr
    warned = [ln for ln in p.stderr.splitlines() if "warning" in ln]
    assert len(warned) == 1 and warned[0].startswith("xraypack simulate: warning: jam: annealing spheres")
    assert RodTable.read(out).meta["anneal"] == "1"


@pytest.mark.parametrize("args, message", [
    (["--alpha", "0.5", "--n", "8", "--periodic", "--box", "5"], "alpha"),
    (["--alpha", "2", "--n", "-3", "--periodic", "--box", "5"], "n must"),
    (["--alpha", "2", "--n", "8", "--radius", "1"], "--radius and --height"),
    (["--alpha", "2", "--n", "8", "--periodic"], "--box"),
    (["--alpha", "2", "--n", "8", "--box", "4"], "--periodic"),
    (["--alpha", "2", "--n", "8", "--periodic", "--box", "4", "--radius", "1"], "--box only"),
    (["--alpha", "8", "--n", "10", "--radius", "1", "--height", "1"], "cannot fit"),
    (["--alpha", "2", "--n", "8", "--periodic", "--box", "5", "--minimiser", "lbfgs"], "minimiser"),
    (["--alpha", "x", "--n", "8", "--periodic", "--box", "5"], "alpha"),
    (["--alpha", "2", "--n", "8", "--periodic", "--box", "5", "--anneal", "-2"], "anneal"),
    (["--alpha", "2", "--n", "8", "--periodic", "--box", "5", "--threads", "0"], "threads"),
    (["--alpha", "2", "--n", "20", "--radius", "3", "--height", "6", "--seed", "-1"], "seed must be a non-negative"),
    (["--alpha", "2", "--n", "20", "--radius", "3", "--height", "6", "--phi-tol", "2"], "phi_tol is a relative width"),
    # refused from the estimate, before anything is allocated
    (["--alpha", "4", "--n", "10000000000", "--radius", "3", "--height", "6"], "needs about"),
    (["--alpha", "2", "--n", "20", "--radius", "3", "--height", "6", "--max-memory", "1M"], "--max-memory of 1.0 MiB"),
    (["--alpha", "2", "--n", "20", "--radius", "3", "--height", "6", "--max-memory", "lots"], "not a size"),
])
def test_bad_input_exits_2_without_output(tmp_path, args, message):
    out = tmp_path / "rods.csv"
    p = _run(*args, "-o", str(out))
    assert p.returncode == 2
    assert message in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert not out.exists()
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("where", ["missing/rods.csv", "folder.csv"])
def test_an_output_that_cannot_be_written_is_refused_before_the_jam(tmp_path, where):
    (tmp_path / "folder.csv").mkdir()
    out = tmp_path / where
    p = _run("--alpha", "2", "--n", "20", "--radius", "3", "--height", "6", "-o", str(out))
    assert p.returncode == 2
    # one line and no progress: the jam never started
    assert len(p.stderr.strip().splitlines()) == 1 and "growth" not in p.stderr
    assert str(out) in p.stderr
    assert sorted(x.name for x in tmp_path.iterdir()) == ["folder.csv"]


def _default_sigint():
    # a shell's background job starts with SIGINT ignored, and Python keeps an inherited ignore
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_during_the_jam_is_interrupted_and_130(tmp_path):
    out = tmp_path / "rods.csv"
    p = subprocess.Popen([sys.executable, "-m", "xraypack", "simulate", "--alpha", "4", "--n", "60", "--radius", "3",
                          "--height", "6", "-o", str(out)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, preexec_fn=_default_sigint)
    first = p.stderr.readline()  # the first relaxation has run: the jam is in the compiled loops
    assert "growth" in first
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130
    assert err.strip().splitlines()[-1] == "xraypack simulate: interrupted"
    assert "Traceback" not in err
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_a_doubtful_jam_warns_on_stderr_and_in_the_table(tmp_path):
    # FIRE stalls before force balance in this small cylinder: the state written is not jammed
    out = tmp_path / "rods.csv"
    p = _run("--alpha", "4", "--n", "60", "--radius", "3", "--height", "6", "--minimiser", "fire", "--quiet",
             "-o", str(out))
    assert p.returncode == 0, p.stderr
    m = RodTable.read(out).meta
    assert m["jam_status"].startswith("doubtful") and "loses its energy" in m["jam_status"]
    assert f"xraypack simulate: warning: jam: the result is {m['jam_status']}" in p.stderr
    assert f"jam status    {m['jam_status']}" in p.stdout
