"""The command line against careless use: closed pipes, Ctrl-C inside compiled loops, failed writes.

Each case must end with one line on stderr and the documented exit status,
never a traceback.
"""

from __future__ import annotations

import errno
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from xraypack import cli

SAMPLE = ROOT / "xraypack" / "data" / "alpha4.csv"


def _fail_with(monkeypatch, exc):
    import xraypack.commands.roundtrip as roundtrip

    def run(args):
        raise exc

    monkeypatch.setattr(roundtrip, "run", run)


# ---------------------------------------------------------------- roundtrip
def test_roundtrip_into_a_closed_pipe_ends_quietly():
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    # the reader exits after the first line; the writer then meets a closed pipe
    r = subprocess.run(f"set -o pipefail; '{sys.executable}' -m xraypack roundtrip '{SAMPLE}' '{SAMPLE}' | head -1",
                       shell=True, executable="/bin/bash", env=env, capture_output=True, text=True, timeout=120)
    assert r.stdout.strip().startswith("true rods") and r.stdout.count("\n") == 1
    assert "Traceback" not in r.stderr and "BrokenPipe" not in r.stderr, r.stderr
    assert r.returncode in (0, 141)


def test_roundtrip_refuses_a_voxel_size_that_is_not_positive(capsys):
    assert cli.main(["roundtrip", str(SAMPLE), str(SAMPLE), "--voxel-size", "-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["xraypack roundtrip: error: --voxel-size: must be a positive length in mm, got -1.0"]


# ---------------------------------------------------------------- segment
@pytest.mark.parametrize("option,where,words", [
    ("--labels", "missing/l.tif", "folder {d}/missing does not exist"),
    ("--report", "missing/r.json", "folder {d}/missing does not exist"),
    ("-o", "/proc/r.csv", "cannot create a file in /proc"),
    ("--labels", "/proc/l.tif", "cannot create a file in /proc"),
])
def test_segment_refuses_every_unwritable_output_before_reading_the_volume(tmp_path, monkeypatch, capsys,
                                                                           option, where, words):
    if where.startswith("/proc") and not os.path.isdir("/proc/self"):
        pytest.skip("no /proc")
    import xraypack.volume

    def never(*args, **kwargs):
        raise AssertionError("the volume was read before the outputs were checked")

    monkeypatch.setattr(xraypack.volume, "read_volume", never)
    path = where if where.startswith("/") else str(tmp_path / where)
    outputs = {"-o": str(tmp_path / "r.csv"), option: path}
    args = ["segment", str(ROOT / "xraypack" / "data" / "alpha4.tif"), "-q"]
    for name, value in outputs.items():
        args += [name, value]
    assert cli.main(args) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"xraypack segment: error: {option} {path}: {words.format(d=tmp_path)}" +
                   (": No such file or directory" if "/proc" in where else "")]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", ["segment", "synth"])
@pytest.mark.parametrize("size,shown", [("1e-300", "1e-300"), ("0.4,0.4,5e3", "5000")])
def test_a_voxel_size_no_scanner_has_is_refused_naming_the_option(tmp_path, capsys, command, size, shown):
    # 1e-300 mm made every volume in mm underflow to 0: "no rod material found" named neither file nor option
    src = ROOT / "xraypack" / "data" / ("alpha4.tif" if command == "segment" else "alpha4.csv")
    out = tmp_path / ("r.csv" if command == "segment" else "v.tif")
    assert cli.main([command, str(src), "-o", str(out), "--voxel-size", size]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"xraypack {command}: error: --voxel-size: {shown} mm is outside 1e-06 to 1000 mm (1 nm to 1 m); "
        "the size is in mm"]
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- profiles
def test_profiles_names_the_file_of_a_rod_far_outside(tmp_path, capsys):
    from dataclasses import replace

    from xraypack.rodtable import read_rod_table

    t = read_rod_table(SAMPLE)
    c = t.centers.copy()
    c[5, 0] = 1e300
    path = replace(t, centers=c).write(tmp_path / "far.csv")
    assert cli.main(["profiles", str(path), "-o", str(tmp_path / "p"), "--bootstrap", "0"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(
        f"xraypack profiles: error: rod table {path}: 1 of 196 rod centres lie more than 10 container sizes"), err
    assert not (tmp_path / "p").exists()


@pytest.mark.parametrize("option,value,words", [
    ("--bulk-margin", "-5", "--bulk-margin: -5 is not a length >= 0"),
    ("--z-range", "0,50", "--z-range: (0, 50) must satisfy 0 <= z0 < z1 <= H = 37.5755"),
    ("--bin", "-1", "--bin: must be a positive length, got -1.0"),
])
def test_profiles_names_the_option_it_refuses(tmp_path, capsys, option, value, words):
    assert cli.main(["profiles", str(SAMPLE), "-o", str(tmp_path / "p"), "--bootstrap", "0", option, value]) == 2
    assert capsys.readouterr().err.splitlines() == [f"xraypack profiles: error: {words}" + (
        " (the bulk margin: the shell left out at every wall)" if option == "--bulk-margin" else "")]
    assert not (tmp_path / "p").exists()


def test_profiles_of_a_region_bounded_by_no_wall_says_so(tmp_path, capsys):
    from xraypack.rodtable import read_rod_table

    t = read_rod_table(SAMPLE).with_meta(roi="box:-8,8,-8,8,8,28", container="not seen", floor_from="volume bottom")
    path = t.write(tmp_path / "roi.csv")
    assert cli.main(["profiles", str(path), "-o", str(tmp_path / "p"), "--bootstrap", "0", "--no-plots"]) == 0
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.startswith("phi_inf"))
    assert "farther than" not in out and "not bounded by a seen wall at its side, bottom, top" in line
    # the truth: Monte Carlo points in the box against the rods (flat cylinders; sigma 0.0011)
    lo, hi = np.array([-8.0, -8.0, 8.0]), np.array([8.0, 8.0, 28.0])
    pts = np.random.default_rng(3).uniform(lo, hi, size=(200_000, 3))
    hit = np.zeros(len(pts), bool)
    for c, u, L, d in zip(t.centers, t.axes, t.lengths, t.diameters):
        w = pts - c
        s = w @ u
        hit |= (np.abs(s) <= 0.5 * L) & (np.einsum("ij,ij->i", w, w) - s * s <= 0.25 * d * d)
    assert abs(float(line.split()[1]) - hit.mean()) < 0.005


VOLUME = ROOT / "xraypack" / "data" / "alpha4.tif"   # SAMPLE rendered: axis at (20.4, 20.4) mm, no wall


def _true_share_outside(axis_xy, radius):
    """Share of the true rods' material (Monte Carlo points in the volume) outside a cylinder about `axis_xy` (volume mm)."""
    from xraypack.rodtable import read_rod_table

    t = read_rod_table(SAMPLE)
    pts = np.random.default_rng(0).uniform([-20.4, -20.4, 0.0], [20.4, 20.4, 38.4], size=(300_000, 3))
    hit = np.zeros(len(pts), bool)
    for c, u, L, d in zip(t.centers, t.axes, t.lengths, t.diameters):
        w = pts - c
        s = w @ u
        hit |= (np.abs(s) <= 0.5 * L) & (np.einsum("ij,ij->i", w, w) - s * s <= 0.25 * d * d)
    out = np.hypot(pts[:, 0] + 20.4 - axis_xy[0], pts[:, 1] + 20.4 - axis_xy[1]) > radius
    return t, float(np.count_nonzero(hit & out) / np.count_nonzero(hit))


def test_segment_refuses_a_centre_that_leaves_the_container_no_room(tmp_path, capsys):
    # y = 0 is the volume's face: the cylinder about the axis inside the view has radius 0
    assert cli.main(["segment", str(VOLUME), "-o", str(tmp_path / "r.csv"), "-q", "--container-center", "30,0"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(
        "xraypack segment: error: --container-center: (30, 0) mm (x, y) is 0 mm from the edge of the volume"), err
    assert "leaves no room" in err[0]
    assert list(tmp_path.iterdir()) == []


def test_segment_about_an_off_centre_axis_leaves_out_the_rods_outside(tmp_path, capsys):
    import json

    from xraypack.rodtable import read_rod_table

    out, rep = tmp_path / "r.csv", tmp_path / "r.json"
    assert cli.main(["segment", str(VOLUME), "-o", str(out), "-q", "--container-center", "35,20.4",
                     "--report", str(rep)]) == 0
    err = capsys.readouterr().err
    t = read_rod_table(out)
    R = 40.8 - 35.0   # the field of view's radius about the axis
    truth, share = _true_share_outside((35.0, 20.4), R)
    inside = int(np.count_nonzero(np.hypot(truth.centers[:, 0] + 20.4 - 35.0, truth.centers[:, 1]) <= R))
    assert t.container_radius == pytest.approx(R) and abs(t.n - inside) <= 1
    assert np.all(np.hypot(t.centers[:, 0], t.centers[:, 1]) <= R)
    r = json.loads(rep.read_text())
    assert r["dropped_outside_container"] == 196 - t.n
    assert abs(r["container"]["material_outside"] - share) < 0.02
    assert f"the {196 - t.n} of 196 rods centred outside it are left out" in err
    assert f"{100 * r['container']['material_outside']:.3g} % of the material" in err
    assert "in a rod; the rest was dropped" not in err


def test_segment_in_a_thin_given_container_measures_what_it_says(tmp_path, capsys):
    import json

    rep = tmp_path / "r.json"
    assert cli.main(["segment", str(VOLUME), "-o", str(tmp_path / "r.csv"), "-q", "--container-radius", "1",
                     "--report", str(rep)]) == 0
    cap = capsys.readouterr()
    share = json.loads(rep.read_text())["material_outside_given_container"]
    _, truth = _true_share_outside((20.4, 20.4), 1.0)   # 0.996: 0.4 % of the material lies inside
    assert abs(share - truth) < 0.002
    assert f"leaves {100 * share:.3g} % of the material" in cap.err and "100 %" not in cap.err
    blur = next(x for x in cap.out.splitlines() if x.startswith("blur"))
    assert blur.startswith("blur (PSF sigma) not measured (no voxel of the central box")
    assert "the noise could not be measured" in cap.out
    assert not re.search(r"\b(nan|inf)\b", cap.out), cap.out


# ---------------------------------------------------------------- simulate
def test_simulate_on_a_full_disk_is_refused_before_the_jam(tmp_path, monkeypatch, capsys):
    from fulldisk import full_disk, left_in
    import sim

    def never(*args, **kwargs):
        raise AssertionError("the jam ran before the output was checked")

    monkeypatch.setattr(sim, "jam", never)
    with full_disk(tmp_path) as disk:
        out = disk / "s.csv"
        assert cli.main(["simulate", "--alpha", "2", "--n", "20", "--radius", "3", "--height", "6", "--quiet",
                         "-o", str(out)]) == 2
        assert capsys.readouterr().err.splitlines() == [
            f"xraypack simulate: error: -o {out}: cannot write it: No space left on device"]
        assert left_in(disk) == []


# ---------------------------------------------------------------- sweep
SPEC = "alpha = [2]\nn = [20]\nradius = [3]\nheight = [6]\nseeds = [1]\n"


def test_sweep_on_a_full_disk_is_refused_before_any_packing(tmp_path, monkeypatch, capsys):
    from fulldisk import full_disk, left_in
    import xraypack.sweep

    def never(*args, **kwargs):
        raise AssertionError("the sweep started before the output folder was checked")

    monkeypatch.setattr(xraypack.sweep, "run_sweep", never)
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC)
    with full_disk(tmp_path) as disk:
        out = disk / "sw" / "deeper"  # made with its parents later: the disk itself is probed
        assert cli.main(["sweep", str(spec), "-o", str(out)]) == 2
        assert capsys.readouterr().err.splitlines() == [
            f"xraypack sweep: error: -o {out}: cannot write it: No space left on device"]
        assert left_in(disk) == []


def test_sweep_rerun_over_a_table_cut_short_says_to_delete_it(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC)
    table = tmp_path / "sw" / "packings" / "alpha2_n20_R3_H6_seed1.csv"
    table.parent.mkdir(parents=True)
    table.write_bytes(SAMPLE.read_bytes()[:3000])  # a finished table cut in the middle of a row
    assert cli.main(["sweep", str(spec), "-o", str(tmp_path / "sw")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"xraypack sweep: error: rod table {table}: line ")
    assert err[0].endswith("; delete it to run that packing again")
    assert table.stat().st_size == 3000


def test_sweep_names_the_scheduler_it_cannot_reach_once(tmp_path, monkeypatch, capsys):
    distributed = pytest.importorskip("distributed")

    def unreachable(address, **kwargs):
        raise OSError(f"Timed out trying to connect to {address} after 10 s")

    monkeypatch.setattr(distributed, "Client", unreachable)
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC)
    assert cli.main(["sweep", str(spec), "-o", str(tmp_path / "sw"), "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "xraypack sweep: error: --scheduler: cannot connect to the scheduler tcp://127.0.0.1:1 "
        "(Timed out trying to connect to tcp://127.0.0.1:1 after 10 s)"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


# ---------------------------------------------------------------- synth
def test_synth_counts_the_address_space_limit_as_the_memory_there_is(tmp_path):
    resource = pytest.importorskip("resource")
    limit = 8 * 2**30

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    # 0.02 mm voxels: a 1881x1954x1954 uint16 grid, 13.4 GiB, more than the limit allows
    r = subprocess.run([sys.executable, "-m", "xraypack", "synth", str(SAMPLE), "-o", str(tmp_path / "v.tif"),
                        "--voxel-size", "0.02"], preexec_fn=cap, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert "Traceback" not in r.stderr and last.startswith("xraypack synth: error: grid of 1881x1954x1954 voxels")
    have = float(last.split("more than the ")[1].split(" GiB")[0])
    assert have <= limit / 2**30
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- any command
def test_ctrl_c_wrapped_by_a_compiled_loop_is_interrupted_130(monkeypatch, capsys):
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            raise SystemError("CPUDispatcher(<function fire_loop>) returned a result with an exception set") from ki
    except SystemError as err:
        wrapped = err
    _fail_with(monkeypatch, wrapped)
    assert cli.main(["roundtrip", str(SAMPLE), str(SAMPLE)]) == 130
    assert capsys.readouterr().err == "xraypack roundtrip: interrupted\n"


def test_a_system_error_that_is_not_ctrl_c_is_not_hidden(monkeypatch):
    _fail_with(monkeypatch, SystemError("a real bug"))
    with pytest.raises(SystemError, match="a real bug"):
        cli.main(["roundtrip", str(SAMPLE), str(SAMPLE)])


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS, errno.EDQUOT])
def test_a_failed_write_anywhere_is_one_line_naming_the_path(monkeypatch, capsys, code):
    _fail_with(monkeypatch, OSError(code, os.strerror(code), "/data/out/r.csv"))
    assert cli.main(["roundtrip", str(SAMPLE), str(SAMPLE)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"xraypack roundtrip: error: /data/out/r.csv: cannot write it: {os.strerror(code)}"]


def test_other_os_errors_are_not_taken_for_a_full_disk(monkeypatch):
    _fail_with(monkeypatch, ConnectionResetError(errno.ECONNRESET, "reset"))
    with pytest.raises(ConnectionResetError):
        cli.main(["roundtrip", str(SAMPLE), str(SAMPLE)])
