"""Impossible tables and options given to ``profiles`` and ``fit``: refused in one line, or warned about."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from conftest import ROOT, SAMPLE_VOLUMES
from xraypack.analyse import analyse
from xraypack.analyse.checks import check_frame, overlapping_pairs, segment_distances
from xraypack.analyse.geometry import accuracy_memory
from xraypack.errors import InputError
from xraypack.rodtable import RodTable, read_rod_table

SAMPLE = SAMPLE_VOLUMES / "alpha4.csv"


def run(*args):
    return subprocess.run([sys.executable, "-m", "xraypack", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


def assert_one_line_error(p, *words):
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    for w in words:
        assert w in lines[0], lines[0]


@pytest.fixture(scope="module")
def sample():
    return read_rod_table(SAMPLE)


def test_segment_distances_match_dense_sampling():
    rng = np.random.default_rng(0)
    n = 300
    p1, p2 = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    u1, u2 = (v / np.linalg.norm(v, axis=1, keepdims=True) for v in rng.normal(size=(2, n, 3)))
    u2[:50] = u1[:50]  # exactly parallel pairs
    h1, h2 = rng.uniform(0.1, 2, n), rng.uniform(0.1, 2, n)
    t = np.linspace(-1, 1, 801)
    a = p1[:, None, :] + (h1[:, None] * t)[..., None] * u1[:, None, :]
    b = p2[:, None, :] + (h2[:, None] * t)[..., None] * u2[:, None, :]
    brute = np.sqrt(((a[:, :, None, :] - b[:, None, :, :]) ** 2).sum(-1)).min(axis=(1, 2))
    got = segment_distances(p1, u1, h1, p2, u2, h2)
    assert np.all(got <= brute + 1e-12)
    assert np.max(brute - got) < 2 * 2.0 / 800  # the sampling's own resolution


def test_rods_at_one_point_warn_of_phi_above_one_and_the_overlaps(sample, tmp_path):
    c = np.tile([0.0, 0.0, 18.0], (sample.n, 1))
    stacked = replace(sample, centers=c, axes=np.tile([0.0, 0.0, 1.0], (sample.n, 1)))
    assert overlapping_pairs(stacked) == sample.n * (sample.n - 1) // 2
    p = run("profiles", stacked.write(tmp_path / "overlap.csv"), "-o", tmp_path / "p", "--no-plots",
            "--bootstrap", "0")
    assert p.returncode == 0, p.stderr
    warn = [ln for ln in p.stderr.splitlines() if "warning" in ln]
    assert len(warn) == 1 and "phi exceeds 1" in warn[0] and f"{sample.n * (sample.n - 1) // 2} rod pairs" in warn[0]


def test_a_true_packing_has_no_overlaps(sample):
    assert overlapping_pairs(sample) == 0
    assert analyse(sample, n_boot=0).warnings == []


def test_rod_centres_outside_the_container_are_counted(sample, tmp_path):
    c = sample.centers.copy()
    c[0] = [40.0, 0.0, 10.0]  # r = 40 > R = 19.5
    c[1, 2] = 80.0  # above H = 37.6
    c[2, 2] = -20.0  # below the floor
    msg = check_frame(replace(sample, centers=c))
    assert msg.startswith("3 of 196 rod centres lie outside the container")
    p = run("profiles", replace(sample, centers=c).write(tmp_path / "out.csv"), "-o", tmp_path / "p",
            "--no-plots", "--bootstrap", "0")
    assert p.returncode == 0 and "warning: 3 of 196 rod centres" in p.stderr


def test_a_rod_far_away_is_refused(sample, tmp_path):
    c = sample.centers.copy()
    c[5, 0] = 1e300
    with pytest.raises(InputError, match="1 of 196 rod centres lie more than 10 container sizes"):
        analyse(replace(sample, centers=c), n_boot=0)
    p = run("profiles", replace(sample, centers=c).write(tmp_path / "far.csv"), "-o", tmp_path / "p")
    assert_one_line_error(p, "container sizes")
    assert not (tmp_path / "p").exists()


@pytest.mark.parametrize("opt, words", [
    (["--bulk-margin", "-5"], ["bulk margin", "-5"]),
    (["--bulk-margin", "nan"], ["bulk margin"]),
    (["--accuracy", "0"], ["--accuracy 0", ">= 1"]),
    (["--accuracy", "100000"], ["--accuracy 100000", "of memory"]),
])
def test_impossible_options_are_one_line_exit_2(tmp_path, opt, words):
    p = run("profiles", SAMPLE, "-o", tmp_path / "p", "--no-plots", *opt)
    assert_one_line_error(p, *words)
    assert not (tmp_path / "p").exists()


def test_the_memory_estimate_counts_the_node_matrices():
    # Gauss-Legendre of 50 000 nodes (the planes of --accuracy 100000, split in two) is a 50 000^2 problem
    assert accuracy_memory(100_000, 1) >= 3 * 8 * 50_000**2
    assert accuracy_memory(16, 6) < 10 * 2**20


def test_a_narrow_container_names_its_radius_not_an_option(tmp_path):
    t = RodTable(centers=[[0, 0, 5.0], [1, 0, 8]], axes=[[0, 0, 1.0]] * 2, lengths=[12.8] * 2,
                 diameters=[3.2] * 2, shape="cylinder", container_radius=3.0, container_height=40.0,
                 source="synthetic")
    p = run("profiles", t.write(tmp_path / "narrow.csv"), "-o", tmp_path / "p", "--no-plots")
    assert_one_line_error(p, "container radius R = 3", "0.3 L = 3.84", "--r-max")
    assert "r_max -" not in p.stderr


def test_fit_refuses_phi_outside_0_1_naming_the_file_line(tmp_path):
    f = tmp_path / "phi.csv"
    f.write_text("# packings\nL,R,H,phi\n1,3,9,0.5\n1,4,9,0.5\n1,5,9,0.5\n1,3,12,0.5\n1,4,12,2.5\n1,5,12,0.4\n")
    p = run("fit", f, "-o", tmp_path / "f")
    assert_one_line_error(p, "line 7", "phi 2.5", "(0, 1]")
    f.write_text("L,R,H,phi\n1,3,9,-0.5\n")
    assert_one_line_error(run("fit", f, "-o", tmp_path / "f"), "line 2", "phi -0.5")
    assert not (tmp_path / "f").exists()


def test_fit_of_a_folder_says_folder(tmp_path):
    (tmp_path / "adir").mkdir()
    assert_one_line_error(run("fit", tmp_path / "adir", "-o", tmp_path / "f"), "is a folder")
