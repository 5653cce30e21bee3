"""``xraypack simulate`` end to end: output table, summary, bad input."""

from __future__ import annotations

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
])
def test_bad_input_exits_2_without_output(tmp_path, args, message):
    out = tmp_path / "rods.csv"
    p = _run(*args, "-o", str(out))
    assert p.returncode == 2
    assert message in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert not out.exists()
    assert not list(tmp_path.iterdir())
