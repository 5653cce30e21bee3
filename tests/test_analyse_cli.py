"""``xraypack profiles`` and ``xraypack fit`` from the command line: files, headers, bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from xraypack.rodtable import RodTable


def run(*args):
    return subprocess.run([sys.executable, "-m", "xraypack", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def rods_csv(tmp_path_factory):
    rng = np.random.default_rng(5)
    n = 400
    r = 9.0 * np.sqrt(rng.uniform(0, 1, n))
    t = rng.uniform(0, 2 * np.pi, n)
    table = RodTable(centers=np.column_stack([r * np.cos(t), r * np.sin(t), rng.uniform(0.5, 23.5, n)]),
                     axes=rng.normal(size=(n, 3)), lengths=np.full(n, 8.0), diameters=np.full(n, 1.0),
                     shape="cylinder", container_radius=10.0, container_height=24.0, source="synthetic")
    return table.write(tmp_path_factory.mktemp("rods") / "rods.csv")


def test_profiles_writes_the_contract_files(rods_csv, tmp_path):
    out = tmp_path / "prof"
    p = run("profiles", rods_csv, "-o", out, "--bin", "1.0")
    assert p.returncode == 0, p.stderr
    heads = {"phi_z.csv": "z,phi", "phi_r.csv": "r,phi", "S_z.csv": "z,S,n", "S_r.csv": "r,S,n"}
    for name, head in heads.items():
        lines = (out / name).read_text().splitlines()
        assert lines[0].startswith(head + ",") or lines[0] == head
        first = [float(v) for v in lines[1].split(",")[:2]]
        assert first[0] == pytest.approx(0.5)  # bin centres from 0 with --bin 1
    z = np.genfromtxt(out / "phi_z.csv", delimiter=",", names=True)
    assert z["z"][-1] == pytest.approx(23.5) and len(z) == 24
    sz = np.genfromtxt(out / "S_z.csv", delimiter=",", names=True)
    assert sz["n"].sum() == 400
    for png in ("phi_z.png", "phi_r.png", "S_z.png", "S_r.png", "phi_wall.png"):
        assert (out / png).stat().st_size > 1000
    assert "phi_inf" in p.stdout and (out / "boundary_layers.csv").exists()
    # the standard errors: extra columns after the existing ones, keys beside the values
    full = {"phi_z.csv": "z,phi,z_over_L,z_lo,z_hi,phi_err", "phi_r.csv": "r,phi,r_over_L,r_lo,r_hi,phi_err",
            "S_z.csv": "z,S,n,z_over_L,S_err", "S_r.csv": "r,S,n,r_over_L,S_err", "S_wall.csv": "d,S,n,d_over_L,S_err",
            "phi_wall_side.csv": "d,phi_over_phi_inf,d_over_L,fit,phi_over_phi_inf_err"}
    for name, head in full.items():
        assert (out / name).read_text().splitlines()[0] == head
    assert np.all(z["phi_err"] > 0) and np.all(np.isfinite(sz["S_err"][sz["n"] > 1]))
    lines = (out / "boundary_layers.csv").read_text().splitlines()
    assert lines[3] == ("layer,delta_L,delta_L_over_L,delta_L_from,delta_phi_over_phi_inf,C,C_excess,fit_A,fit_A_err,"
                        "fit_lambda,fit_lambda_err,fit_beta,fit_beta_err,delta_L_err,delta_L_over_L_err,"
                        "delta_phi_over_phi_inf_err,C_err,C_excess_err")
    assert lines[2].startswith("# phi_inf_err: ")
    s = json.loads((out / "summary.json").read_text())
    assert s["bootstrap_resamples"] == 200 and s["bootstrap_seed"] == 0
    for key in ("phi", "S", "phi_inf", "side_delta_L", "side_delta_L_over_L", "bottom_delta_phi_over_phi_inf",
                "top_C", "nearest_C_excess"):
        assert s[key + "_err"] >= 0, key
    assert f"{s['phi_inf']:.6g} +- {s['phi_inf_err']:.2g}" in p.stdout
    assert f"{s['S']:.6g} +- {s['S_err']:.2g}" in p.stdout


def test_profiles_bootstrap_options(rods_csv, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        p = run("profiles", rods_csv, "-o", out, "--bootstrap", "20", "--seed", "7", "--no-plots", "--print-bins")
        assert p.returncode == 0, p.stderr
    assert (a / "summary.json").read_text() == (b / "summary.json").read_text()
    s = json.loads((a / "summary.json").read_text())
    assert s["bootstrap_resamples"] == 20 and s["bootstrap_seed"] == 7
    assert "phi_z: z/L, phi +- standard error" in p.stdout and "S_r: r/L" in p.stdout
    # no bootstrap: nan errors in the phi columns, the exact S errors stay
    p = run("profiles", rods_csv, "-o", tmp_path / "none", "--bootstrap", "0", "--no-plots")
    assert p.returncode == 0, p.stderr
    z = np.genfromtxt(tmp_path / "none" / "phi_z.csv", delimiter=",", names=True)
    assert np.all(np.isnan(z["phi_err"]))
    sz = np.genfromtxt(tmp_path / "none" / "S_z.csv", delimiter=",", names=True)
    assert np.all(np.isfinite(sz["S_err"][sz["n"] > 1]))
    p = run("profiles", rods_csv, "-o", tmp_path / "one", "--bootstrap", "1")
    _bad(p, tmp_path / "one")
    assert "one resample gives no spread" in p.stderr


def _bad(p, out):
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not out.exists()


def test_bad_rod_table_exit_2_and_no_output(tmp_path, rods_csv):
    text = rods_csv.read_text().replace("id,x,y,z,", "id,x,y,zz,")
    bad = tmp_path / "bad.csv"
    bad.write_text(text)
    out = tmp_path / "out"
    p = run("profiles", bad, "-o", out)
    _bad(p, out)
    assert "missing column 'z'" in p.stderr
    p = run("profiles", rods_csv, "-o", out, "--r-max", "50")
    _bad(p, out)
    assert "r_max" in p.stderr


def test_unwritable_output_folder(tmp_path, rods_csv):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    out = blocker / "prof"
    p = run("profiles", rods_csv, "-o", out)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert blocker.read_text() == "not a folder" and sorted(x.name for x in tmp_path.iterdir()) == ["file"]
    p = run("fit", ROOT / "tests" / "nonexistent.csv", "-o", tmp_path / "fitout")
    _bad(p, tmp_path / "fitout")


def test_fit_command(tmp_path):
    L, R, H = (a.ravel() for a in np.meshgrid([2.57], [1.6, 2.25, 3.2, 4.5], [7.4, 12.8]))
    phi = 0.47 * (1 - 0.16 * L / R + 0.1 * L / H)
    path = tmp_path / "phi.csv"
    path.write_text("L,R,H,phi,phi_std\n" + "".join(f"{a},{b},{c},{d},0.002\n" for a, b, c, d in zip(L, R, H, phi)))
    out = tmp_path / "fit"
    p = run("fit", path, "-o", out)
    assert p.returncode == 0, p.stderr
    rows = [ln.split(",") for ln in (out / "fit.csv").read_text().splitlines()]
    assert rows[0] == ["parameter", "value", "stderr"]
    got = {r[0]: float(r[1]) for r in rows[1:]}
    assert got["phi_inf"] == pytest.approx(0.47) and got["C_R"] == pytest.approx(-0.08)
    assert got["C_T_plus_C_B"] == pytest.approx(0.1)
    assert "phi_inf_iso" in got and "C_iso" in got and "phi_inf" in p.stdout
    assert "weighted by the given phi errors" in p.stdout and "reduced chi^2 of phi against" in p.stdout
    assert (out / "fit_phi_vs_L_over_R.png").exists() and (out / "fit_iso.png").exists()
    # the errors of 'xraypack profiles' (phi_err) are read as phi_std
    err_path = tmp_path / "phi_err.csv"
    err_path.write_text(path.read_text().replace("phi_std", "phi_err"))
    p = run("fit", err_path, "-o", tmp_path / "fit_err", "--no-plots")
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "fit_err" / "fit.csv").read_text() == (out / "fit.csv").read_text()
    # fewer points than parameters: exit 2, one line naming the file, nothing written
    small = tmp_path / "small.csv"
    small.write_text("L,R,H,phi\n2.57,2,7.4,0.4\n2.57,3,12.8,0.41\n")
    p = run("fit", small, "-o", tmp_path / "none")
    _bad(p, tmp_path / "none")
    assert "small.csv" in p.stderr
    one_h = tmp_path / "oneH.csv"
    one_h.write_text("L,R,H,phi\n" + "".join(f"2.57,{r},7.4,{0.4 - 0.01 * i}\n" for i, r in enumerate([2, 3, 4, 5])))
    p = run("fit", one_h, "-o", tmp_path / "none")
    _bad(p, tmp_path / "none")
    assert "--model iso" in p.stderr
    p = run("fit", one_h, "-o", tmp_path / "iso", "--model", "iso")
    assert p.returncode == 0, p.stderr
    assert [ln.split(",")[0] for ln in (tmp_path / "iso" / "fit.csv").read_text().splitlines()] == [
        "parameter", "phi_inf_iso", "C_iso"]
