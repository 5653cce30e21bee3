"""phi from a scan against the truth: phi_inf, phi(z), phi(r), S and the diameters.

The true tables of the bundled samples are rendered as CT-like volumes
(``xraypack.synth.render_ct``: partial volumes, wall and floor, cupping, air
above zero, uint8 with its clipping) at one setting away from a base scene
at a time: voxels per diameter 5 to 16, PSF width 0.5 to 2.5 voxels, CNR 2
to 8, cupping 0 to 0.15, and a box PSF (a 3-voxel uniform filter, not a
Gaussian) in place of the Gaussian, and the other samples (with a mixture of
two sizes: the base sample with about half its rods 0.8 times as thick; the
voxels per diameter are those of the thickest rods). Each volume is segmented without
hints; the found table is analysed on the true table's bins and compared
with it:

- ``dphi_inf``: phi_inf(found) - phi_inf(true), the rod-table phi;
- ``dphi_inf_nominal``: the same with the manufactured sizes (none for the mixture)
  (``segment.table.apply_nominal``, as ``segment --nominal``);
- ``dphi_inf_grey``: the grey-value phi_inf of the volume
  (``xraypack.analyse.greyphi``, given the found table as ``profiles
  --volume`` is: rods too thin for the blur are read through its image)
  minus the true one;
- ``phi_z_max``, ``phi_r_max``: the largest bin error of phi(z) and phi(r),
  bins of L/10; ``phi_z_worst_mm``, ``phi_r_worst_mm``: where that bin is (its
  centre: mm above the floor, mm from the axis; the last phi(r) bin is the
  part of a bin left at the wall);
- ``dS``: S(found) - S(true); ``diam_med_pct``: the median effective
  diameter error of the matched rods (found over true); ``recall``,
  ``precision``; ``blur_fit``: the PSF width fitted on the
  central box, ``blur_rods`` the one that images the found rods best
  (``segment.forward``); ``axis_med_deg``, ``center_med_vox``: the median axis
  and centre errors of the matched rods;
- ``wall_vox``, ``floor_vox``: the found inner radius and floor against the
  truth, voxels;
- ``noise_seed``: the noise draw. Every scene is rendered with
  ``--seeds`` draws of its noise (1, 2, ...), one row each: near the edge
  of the range (a blur of 2 voxels) one draw can land inside a target that
  the next misses, so a figure is the range over the draws, not one draw.

    nice -n 10 python benchmarks/bench_phi_accuracy.py [--quick] [--case blur=2] [--seeds 3] [--tables DIR]

Appends the rows to ``benchmarks/results/phi_accuracy.csv``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]

from results_csv import record  # noqa: E402

FIGURES = ["table", "vox_per_D", "psf", "blur", "cnr", "cupping", "noise_seed", "rods", "found", "recall", "precision",
           "phi_inf_true", "dphi_inf", "dphi_inf_nominal", "dphi_inf_grey", "phi_z_max", "phi_r_max", "phi_z_worst_mm",
           "phi_r_worst_mm", "dS",
           "diam_med_pct", "blur_fit", "blur_rods", "axis_med_deg", "center_med_vox", "wall_vox", "floor_vox",
           "seconds"]

BASE = dict(table="alpha8_narrow", vpd=8.0, psf="gaussian", blur=0.8, cnr=5.0, cupping=0.1)
#: A mixture of two sizes: the base sample with about half its rods (drawn with seed 0) 0.8 times as thick.
MIXED = "alpha8_two_sizes"


def true_table(name: str):
    """The bundled sample `name`, or :data:`MIXED` made from the base sample."""
    from xraypack.rodtable import RodTable, read_rod_table
    from xraypack.samples import DATA

    if name != MIXED:
        return read_rod_table(DATA / f"{name}.csv")
    t = read_rod_table(DATA / f"{BASE['table']}.csv")
    thin = np.random.default_rng(0).random(t.n) < 0.5
    return RodTable(centers=t.centers, axes=t.axes, lengths=t.lengths, diameters=np.where(thin, 0.8, 1.0) * t.diameters,
                    shape=t.shape, container_radius=t.container_radius, container_height=t.container_height,
                    source=t.source, meta=dict(t.meta))


def cases(quick: bool):
    """One setting away from the base at a time."""
    out = [dict(BASE)]
    steps = [("vpd", [5.0, 16.0]), ("blur", [0.5, 1.5, 2.0, 2.5]), ("cnr", [2.0, 3.0, 8.0]),
             ("cupping", [0.0, 0.15]), ("psf", ["box"]), ("table", ["alpha4", "alpha16_long", "spheres", MIXED])]
    if quick:
        steps = [("blur", [1.5]), ("psf", ["box"])]
    for key, values in steps:
        for v in values:
            out.append({**BASE, key: v})
    return out


def render(truth, c, seed=1, *, voxel=None):
    """The CT-like volume of `truth` for case `c` (uint8, air 0.1, wall 3 mm where the sample has one), and its voxel.

    The voxel is `voxel` (mm), by default the thickest rods' diameter over ``c['vpd']`` (a mixture's thicker size).
    """
    from xraypack.synth.ct import FULL_SCALE, render_ct

    vs = float(np.max(truth.diameters)) / c["vpd"] if voxel is None else float(voxel)
    wall = 0.0 if c["table"] == "alpha4" else 3.0
    common = dict(voxel_size=vs, wall=wall, cupping=c["cupping"], air=0.1, seed=seed)
    if c["psf"] == "gaussian":
        return render_ct(truth, blur=c["blur"], cnr=c["cnr"], dtype="uint8", **common).data, vs
    # a box PSF: render without blur or noise, filter, then the noise and the uint8 levels of render_ct
    clean = render_ct(truth, dtype="float32", **common).data.astype(np.float64)
    blurred = ndimage.uniform_filter(clean, size=3)
    rng = np.random.default_rng(seed)
    noisy = blurred + rng.normal(0.0, (1.0 - 0.1) / c["cnr"], blurred.shape)
    return np.clip(np.rint(noisy * FULL_SCALE["uint8"]), 0, 255).astype(np.uint8), vs


def _bins(truth_an):
    o = truth_an.options
    return dict(bin=truth_an.bin, r_max=o["r_max"], z_range=(o["z_min"], o["z_max"]),
                bulk_margin=truth_an.bulk_margin)


def _worst_bin(found_p, true_p) -> tuple[float, float]:
    """``(error, centre)``: the largest bin error of a profile against the true one, and that bin's centre (mm)."""
    a, b = np.asarray(found_p.value, float), np.asarray(true_p.value, float)
    n = min(a.size, b.size)  # the same bins from 0; a found container of another height has more or fewer
    err = np.abs(a[:n] - b[:n])
    err[~np.isfinite(err)] = -1.0
    if not n or err.max() < 0:
        return math.nan, math.nan
    k = int(np.argmax(err))
    return float(err[k]), float(np.asarray(true_p.centers, float)[k])


def grey_phi_inf(vol, table, an):
    """The grey-value phi_inf of `vol` on the bulk region of `an` (`table`: the found rods, placed by their metadata)."""
    from xraypack.analyse import greyphi

    from xraypack.errors import InputError

    try:
        frame, _ = greyphi.frame_from_table(table)
    except InputError:   # a tilt was fitted: the grey-value phi is measured upright only
        return math.nan
    try:
        g = greyphi.grey_profiles(vol, frame, L=an.L, bin=an.bin, r_max=an.options["r_max"],
                                  z_range=(an.options["z_min"], an.options["z_max"]), bulk_margin=an.bulk_margin,
                                  table=table)
    except InputError:   # too few air or rod voxels far enough from the other material to calibrate
        return math.nan
    return float(g.phi_inf)


def run_case(c, tables: Path | None = None, seed: int = 1):
    from xraypack.analyse.analysis import analyse
    from xraypack.compare import match_rods
    from xraypack.frame import grid_meta, voxel_grid
    from xraypack.segment import segment_volume
    from xraypack.segment.table import apply_nominal
    from xraypack.synth.grid import default_grid

    truth = true_table(c["table"])
    vol, vs = render(truth, c, seed=seed)
    t0 = time.perf_counter()
    res = segment_volume(vol, voxel_size=vs, shape=truth.shape)
    dt = time.perf_counter() - t0
    found = res.table.with_meta(**grid_meta(voxel_grid(res)))
    ta = analyse(truth, n_boot=0)
    fa = analyse(found, n_boot=0, **_bins(ta))
    nominal = apply_nominal(found, diameter=float(np.median(truth.diameters)),
                            length=float(np.median(truth.lengths)))
    # one manufactured size: none for a mixture
    na_phi = analyse(nominal, n_boot=0, **_bins(ta)).phi_inf if np.ptp(truth.diameters) == 0 else math.nan
    match = match_rods(truth, found)
    s = match.summary(vs)
    ratio = found.diameters[match.found_index] / truth.diameters[match.truth_index]
    cont = res.report["container"]
    true_floor = -default_grid(truth, vs, wall=0.0 if c["table"] == "alpha4" else 3.0).origin[0]
    grey = grey_phi_inf(vol, found, fa) - ta.phi_inf
    if tables is not None:
        tables.mkdir(parents=True, exist_ok=True)
        found.write(tables / (_scene(c).replace(" ", "_") + f"_seed{seed}_found.csv"))
    z_max, z_at = _worst_bin(fa.profiles["phi_z"], ta.profiles["phi_z"])
    r_max, r_at = _worst_bin(fa.profiles["phi_r"], ta.profiles["phi_r"])
    return {
        "table": c["table"], "vox_per_D": c["vpd"], "psf": c["psf"], "blur": c["blur"] if c["psf"] == "gaussian"
        else math.sqrt(8 / 12), "cnr": c["cnr"], "cupping": c["cupping"], "noise_seed": seed, "rods": truth.n, "found": found.n,
        "recall": s["recall"], "precision": s["precision"], "phi_inf_true": ta.phi_inf,
        "dphi_inf": fa.phi_inf - ta.phi_inf, "dphi_inf_nominal": na_phi - ta.phi_inf, "dphi_inf_grey": grey,
        "phi_z_max": z_max, "phi_r_max": r_max, "phi_z_worst_mm": z_at, "phi_r_worst_mm": r_at,
        "dS": fa.S - ta.S, "diam_med_pct": 100 * (float(np.median(ratio)) - 1) if ratio.size else math.nan,
        "blur_fit": res.report.get("blur", {}).get("sigma", math.nan),
        "blur_rods": res.report.get("forward", {}).get("sigma_vox", math.nan),
        "axis_med_deg": s["axis_median_deg"], "center_med_vox": s["center_median_vox"],
        "wall_vox": (found.container_radius - truth.container_radius) / vs,
        "floor_vox": (cont.get("floor", math.nan) - true_floor) / vs,
        "seconds": dt,
    }


def _scene(c: dict) -> str:
    """The scene's name in the CSV (``alpha8_narrow vpD 8 gaussian blur 2 cnr 5 cupping 0.1``)."""
    blur = c["blur"] if c["psf"] == "gaussian" else math.sqrt(8 / 12)
    return f"{c['table']} vpD {c['vpd']:g} {c['psf']} blur {blur:.2g} cnr {c['cnr']:g} cupping {c['cupping']:g}"


def _case(spec: str) -> dict:
    """The base case with one setting changed (``'blur=2'``), or the base itself (``'base'``)."""
    if spec == "base":
        return dict(BASE)
    key, _, value = spec.partition("=")
    if key not in BASE or not value:
        raise SystemExit(f"--case: {spec!r} is not KEY=VALUE with KEY one of {', '.join(BASE)}")
    return {**BASE, key: value if isinstance(BASE[key], str) else float(value)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="three cases only")
    ap.add_argument("--case", action="append", metavar="KEY=VALUE", default=[],
                    help="only the base case changed in one setting, e.g. blur=2 (repeatable; 'base' for the base)")
    ap.add_argument("--tables", type=Path, metavar="DIR",
                    help="also write each scene's found table to DIR (the true ones are the bundled samples)")
    ap.add_argument("--seeds", type=int, default=3, metavar="N",
                    help="noise draws per scene (1, 2, ..., N; default 3)")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error(f"--seeds: {args.seeds} is not a positive number of noise draws")
    scenes = []
    print(f"{'table':14s} {'vpD':>4s} {'psf':8s} {'blur':>4s} {'cnr':>4s} {'cup':>4s} {'seed':>4s} {'found':>9s} "
          f"{'dphi':>8s} {'dphi_nom':>8s} {'dphi_grey':>9s} {'phi_z':>6s} {'phi_r':>6s} {'dS':>7s} {'D%':>6s} "
          f"{'blur_fit':>8s} {'wall':>6s} {'s':>6s}  worst phi(z), phi(r) bins at (mm)")
    cs = cases(args.quick) if not args.case else [_case(spec) for spec in args.case]
    for c in cs:
        draws = []
        for seed in range(1, args.seeds + 1):
            r = run_case(c, args.tables, seed)
            draws.append(r)
            scenes.append({**r, "scene": _scene(c)})
            print(f"{r['table']:14s} {r['vox_per_D']:4.0f} {r['psf']:8s} {r['blur']:4.1f} {r['cnr']:4.0f} "
                  f"{r['cupping']:4.2f} {seed:4d} {r['found']:4d}/{r['rods']:<4d} {r['dphi_inf']:+8.4f} "
                  f"{r['dphi_inf_nominal']:+8.4f} {r['dphi_inf_grey']:+9.4f} {r['phi_z_max']:6.3f} "
                  f"{r['phi_r_max']:6.3f} {r['dS']:+7.3f} {r['diam_med_pct']:+6.2f} {r['blur_fit']:8.2f} "
                  f"{r['wall_vox']:+6.2f} {r['seconds']:6.1f}  {r['phi_z_worst_mm']:.1f}, {r['phi_r_worst_mm']:.1f}",
                  flush=True)
        if len(draws) > 1:
            d = [r["dphi_inf"] for r in draws]
            print(f"{'':14s} dphi_inf over {len(d)} draws: {min(d):+.4f} to {max(d):+.4f}", flush=True)
    # extend: the rows before the forward model have no blur_rods, axis or centre columns, before the draws no seed
    record("phi_accuracy", FIGURES, scenes, extend=True)


if __name__ == "__main__":
    main()
