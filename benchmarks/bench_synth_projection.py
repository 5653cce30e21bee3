"""Segmentation of projection-CT scans (``--ct projection``) against the true table, over the dose.

The bundled sample ``alpha4`` (196 rods of D = 3.2 mm, alpha 4, no wall) is
rendered at 8 voxels per diameter (0.4 mm) by
``xraypack.synth.projection.render_projection_ct`` (the 80 kVp tube spectrum,
parallel beam, pi/2 x width angles, ramp filter, uint8 with air at 0.1) at
several photon counts per detector pixel, and, for reference, by the image
renderer ``render_ct`` at CNR 5 (blur 0.8, as ``bench_phi_accuracy.py``'s
base). Each volume is segmented without hints (``xraypack.segment_volume``)
and compared with the true table:

- ``cnr``: (mean grey of voxels wholly rod - mean grey of air voxels inside
  the container) / the air voxels' standard deviation, in the written
  volume (uint8, so negative noise is clipped at 0);
- ``rod_grey``: mean grey of the voxels wholly rod (1 = acrylic, thin layer);
- ``recall``, ``precision``, ``axis_med_deg``, ``length_bias_pct``,
  ``length_med_pct``, ``diam_bias_pct``: ``xraypack.compare.match_rods``
  (medians over the matched rods; bias signed, med of the absolute error);
- ``dphi_inf``: phi_inf(found) - phi_inf(true) on the true table's bins, as
  in ``bench_phi_accuracy.py``;
- ``cnr_read``, ``noise_from``, ``denoise_sigma``: the CNR the segmentation
  measured, from the ``residual`` (6-neighbour) or the ``flat`` regions'
  single voxels, and the Gaussian ``denoise auto`` chose (voxels; the
  report's ``binarise``);
- ``noise_warned``: whether the segmentation warned that the measured CNR is
  below its limit (``report['noise_limit']``), and ``rods_off_model`` the
  rods it flagged ``short``, ``long`` or ``fill`` (not cut by the faces);
- ``render_s``, ``segment_s``: wall times.

    nice -n 10 python benchmarks/bench_synth_projection.py [--photons 1e4 30 ...]
    nice -n 10 python benchmarks/bench_synth_projection.py --photons 20 30 60 120 450 900 --no-image   # the dose curve

Appends the rows to ``benchmarks/results/synth_projection.csv``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]

from results_csv import record  # noqa: E402

FIGURES = ["table", "vox_per_D", "ct", "photons", "angles", "cnr", "rod_grey", "rods", "found", "recall",
           "precision", "axis_med_deg", "length_bias_pct", "length_med_pct", "diam_bias_pct", "phi_inf_true",
           "dphi_inf", "cnr_read", "noise_from", "denoise_sigma", "noise_warned", "rods_off_model", "render_s",
           "segment_s"]

TABLE, VPD, AIR = "alpha4", 8.0, 0.1


def render(truth, vs, ct, photons, seed=1):
    from xraypack.synth import render_ct
    from xraypack.synth.projection import render_projection_ct

    if ct == "image":
        return render_ct(truth, voxel_size=vs, blur=0.8, cnr=5.0, air=AIR, dtype="uint8", seed=seed)
    return render_projection_ct(truth, voxel_size=vs, photons=photons, air=AIR, dtype="uint8", seed=seed)


def measured_cnr(data, truth, vs):
    """CNR and rod grey of a uint8 volume, from the true fractions (grey 1 = 150)."""
    from xraypack.synth import render_volume

    frac = render_volume(truth, voxel_size=vs).data
    g = data.astype(np.float64) / 150.0
    nz, ny, nx = frac.shape
    y = (np.arange(ny) + 0.5 - ny / 2) * vs
    x = (np.arange(nx) + 0.5 - nx / 2) * vs
    inner = np.hypot(x[None, :], y[:, None]) < truth.container_radius - 2 * vs
    rod = frac > 0.99
    air = (frac < 0.01) & inner[None]
    air[frac.shape[0] - 3:] = False  # above the packing the container is open
    return (g[rod].mean() - g[air].mean()) / g[air].std(), g[rod].mean()


def run_case(ct, photons):
    from bench_phi_accuracy import _bins
    from xraypack.analyse.analysis import analyse
    from xraypack.compare import match_rods
    from xraypack.frame import grid_meta, voxel_grid
    from xraypack.rodtable import read_rod_table
    from xraypack.samples import DATA
    from xraypack.segment import segment_volume

    truth = read_rod_table(DATA / f"{TABLE}.csv")
    vs = float(np.median(truth.diameters)) / VPD
    t0 = time.perf_counter()
    vol = render(truth, vs, ct, photons)
    t_render = time.perf_counter() - t0
    cnr, rod_grey = measured_cnr(np.asarray(vol.data), truth, vs)
    t0 = time.perf_counter()
    res = segment_volume(vol.data, voxel_size=vs, shape=truth.shape)
    t_seg = time.perf_counter() - t0
    found = res.table.with_meta(**grid_meta(voxel_grid(res)))
    brep = res.report["binarise"]
    s = match_rods(truth, found).summary(vs)
    ta = analyse(truth, n_boot=0)
    try:
        dphi = analyse(found, n_boot=0, **_bins(ta)).phi_inf - ta.phi_inf
    except Exception as err:  # a table too poor to analyse is a result too
        print(f"  analyse failed: {err}", file=sys.stderr)
        dphi = float("nan")
    nx = vol.shape[2]
    return {"table": TABLE, "vox_per_D": VPD, "ct": ct, "photons": photons if ct == "projection" else None,
            "angles": int(np.ceil(0.5 * np.pi * max(vol.shape[1:]))) if ct == "projection" else None,
            "cnr": cnr, "rod_grey": rod_grey, "rods": truth.n, "found": found.n, "recall": s["recall"],
            "precision": s["precision"], "axis_med_deg": s["axis_median_deg"],
            "length_bias_pct": 100 * s["length_bias_rel"], "length_med_pct": 100 * s["length_median_rel"],
            "diam_bias_pct": 100 * s["diameter_bias_rel"], "phi_inf_true": ta.phi_inf, "dphi_inf": dphi,
            "cnr_read": brep["cnr"], "noise_from": brep.get("noise_from", ""), "denoise_sigma": brep["denoise_sigma"],
            "noise_warned": not res.report["noise_limit"]["enough"],
            "rods_off_model": res.report["noise_limit"]["rods_off_model"], "render_s": t_render, "segment_s": t_seg, "_nx": nx}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--photons", type=float, nargs="+", default=[1e4, 30.0],
                    help="photon counts per detector pixel (default 1e4 30)")
    ap.add_argument("--no-image", action="store_true", help="leave out the image-renderer reference at CNR 5")
    args = ap.parse_args(argv)
    cases = [("projection", p) for p in args.photons] + ([] if args.no_image else [("image", None)])
    print(f"{'ct':10s} {'photons':>8s} {'cnr':>6s} {'rod':>5s} {'found':>9s} {'recall':>6s} {'prec':>6s} "
          f"{'axis':>6s} {'L bias%':>7s} {'L med%':>6s} {'D bias%':>7s} {'dphi':>8s} {'read':>5s} {'from':>8s} "
          f"{'sigma':>5s} {'render':>6s} {'seg':>6s}")
    rows = []
    for ct, photons in cases:
        r = run_case(ct, photons)
        r.pop("_nx")
        rows.append(r)
        print(f"{ct:10s} {photons if photons else 0:8.0f} {r['cnr']:6.2f} {r['rod_grey']:5.3f} "
              f"{r['found']:4d}/{r['rods']:<4d} {r['recall']:6.3f} {r['precision']:6.3f} {r['axis_med_deg']:6.2f} "
              f"{r['length_bias_pct']:+7.1f} {r['length_med_pct']:6.1f} {r['diam_bias_pct']:+7.2f} "
              f"{r['dphi_inf']:+8.4f} {r['cnr_read']:5.2f} {r['noise_from']:>8s} {r['denoise_sigma']:5.2f} "
              f"{r['render_s']:6.1f} {r['segment_s']:6.1f}" + ("  (CNR warned)" if r["noise_warned"] else ""), flush=True)
    record("synth_projection", FIGURES,
           [{**r, "scene": f"{TABLE} vpD {VPD:g} {r['ct']} "
             + (f"photons {r['photons']:g}" if r["ct"] == "projection" else "cnr 5 blur 0.8")} for r in rows],
           extend=True)


if __name__ == "__main__":
    main()
