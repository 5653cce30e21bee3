"""The segmenter on manufactured ("real") rods and at low resolution, against the truth.

Scenes, all from the bundled jammed packing ``xraypack/data/alpha4.csv``
(196 rods of 12.8 x 3.2 mm, no wall):

- ``identical``: the rods as they are;
- ``spread``: lengths spread by +-5 % and diameters by +-3 % about their means
  (``xraypack.synth.placement.vary_sizes``: rods only shrink, 0.95 L and 0.97 D on average);
- ``bent``: every rod 0.95 L and 0.97 D (identical), bent by a sagitta of 2-5 % of L
  where it has room (``bend_rods``: 189 of 196);
- ``spread_bent``: the spread rods, bent the same way (165 of 196);
- ``spread_wide``: lengths spread by +-25 % (hand-cut rods; 0.75 L on average), diameters by +-3 %;
- ``layered_blur1.5``: the layered packing of ``benchmarks/bench_segment.py``
  (205 rods of 25.6 x 3.2 mm) at a blur of 1.5 voxels and CNR 4, as there
  (its ``dense_ds3`` case at 5.3 voxels per diameter gave one label).

Each is rendered as ``benchmarks/bench_phi_accuracy.py`` renders its base scene
(``render_ct``: uint8, air 0.1, cupping 0.1, CNR 5, a Gaussian PSF of 0.8 voxel)
at 5, 6, 8 and 16 voxels per diameter (of the nominal 3.2 mm), segmented
without hints and matched one to one with the truth (``xraypack.compare``):
recall, precision, the centre error (voxels), the axis error (degrees), the
median |length| and |diameter| errors (%), phi_inf(found) - phi_inf(true)
(analysed on the true table's bins; ``dphi_inf_rods`` with the found rods in
the true container, so that the container's estimate is left out), and the
warnings the run gave. The bends: the median signed length error of all rods
and of the bent ones (``length_bias_pct``, ``length_bias_bent_pct``), the rods
found bent and the straight ones among them, the median and 95th percentile of
|sagitta found - true| (voxels, every matched rod) and the median angle between
the bend directions; ``geometry_s`` is the geometry stage's wall time (the
bend's fit is in it).

    nice -n 10 python benchmarks/bench_segment_real_rods.py [--quick] [--cases identical:8,bent:16]

Appends the rows to ``benchmarks/results/segment_real_rods.csv``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks"), str(ROOT / "tests")]

from results_csv import record  # noqa: E402

FIGURES = ["vox_per_D", "rods", "bent", "found", "recall", "precision", "centre_med_vox", "axis_med_deg",
           "axis_p95_deg", "length_med_pct", "diam_med_pct", "dphi_inf", "dphi_inf_rods", "flagged", "rod_length_used",
           "warnings", "seconds", "length_bias_pct", "length_bias_bent_pct", "bent_found", "straight_bent",
           "bend_err_med_vox", "bend_err_p95_vox", "bend_dir_med_deg", "geometry_s"]

D_NOMINAL = 3.2  # mm, the alpha4 sample's rods
SCENES = ("identical", "spread", "bent", "spread_bent", "layered_blur1.5", "spread_wide")
ALL = [(s, v) for v in (8.0, 16.0) for s in SCENES[:4]] + [("identical", 6.0), ("identical", 5.0),
                                                          ("layered_blur1.5", 8.0), ("layered_blur1.5", 16 / 3),
                                                          ("spread_wide", 8.0)]
QUICK = [("identical", 8.0), ("spread", 8.0), ("bent", 8.0), ("identical", 6.0)]


def scene(name: str):
    """The true table of a scene."""
    from xraypack.rodtable import read_rod_table
    from xraypack.samples import DATA
    from xraypack.synth.placement import bend_rods, vary_sizes

    if name == "layered_blur1.5":
        from test_segment_scenes import layered

        return layered(radius=22.4, height=75.2, diameter=3.2, length=25.6, seed=1)
    base = read_rod_table(DATA / "alpha4.csv")
    if name == "identical":
        return base
    if name == "spread":
        return vary_sizes(base, length_spread=0.05, diameter_spread=0.03, seed=1)
    if name == "spread_wide":
        return vary_sizes(base, length_spread=0.25, diameter_spread=0.03, seed=1)
    if name == "bent":
        # identical rods of the spread scene's mean sizes (the room to bend)
        same = replace(base, lengths=0.95 * base.lengths, diameters=0.97 * base.diameters)
        return bend_rods(same, sagitta=(0.02, 0.05), seed=1, tries=64)
    if name == "spread_bent":
        return bend_rods(scene("spread"), sagitta=(0.02, 0.05), seed=1, tries=64)
    raise SystemExit(f"scene: {name!r} is not one of {', '.join(SCENES)}")


def run_case(name: str, vpd: float) -> dict:
    import logging

    from bench_phi_accuracy import BASE, _bins, render

    from xraypack.analyse.analysis import analyse
    from xraypack.compare import match_rods
    from xraypack.frame import grid_meta, voxel_grid
    from xraypack.segment import segment_volume

    truth = scene(name)
    c = {**BASE, "table": "alpha4", "vpd": vpd}
    # the voxel of the nominal rods' 3.2 mm (the scenes' rods are smaller and spread)
    vs = D_NOMINAL / vpd
    if name == "layered_blur1.5":
        from test_segment_scenes import ct

        from xraypack.synth import render_volume

        n = int(np.ceil(2 * truth.container_radius / vs)) + 4
        shape = (int(np.ceil(truth.container_height / vs - 1e-9)), n, n)
        vol = ct(render_volume(truth, voxel_size=vs, shape=shape).data, blur=1.5, cnr=4.0, seed=0)
    else:
        vol, _ = render(truth, c, voxel=vs)
    caught: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record):
            caught.append(record.getMessage())

    h = Keep(level=logging.WARNING)
    logging.getLogger("xraypack").addHandler(h)
    try:
        t0 = time.perf_counter()
        res = segment_volume(vol, voxel_size=vs, shape=truth.shape)
        dt = time.perf_counter() - t0
    finally:
        logging.getLogger("xraypack").removeHandler(h)
    found = res.table.with_meta(**grid_meta(voxel_grid(res)))
    m = match_rods(truth, found)
    s = m.summary(vs)
    ta = analyse(truth, n_boot=0)
    dphi = dphi_rods = float("nan")
    if found.n:
        # as found, and the found rods in the true container (the container estimate left out)
        inside = replace(found, container_radius=truth.container_radius, container_height=truth.container_height)
        try:
            dphi = analyse(found, n_boot=0, **_bins(ta)).phi_inf - ta.phi_inf
            dphi_rods = analyse(inside, n_boot=0, **_bins(ta)).phi_inf - ta.phi_inf
        except Exception as err:  # noqa: BLE001 - a failed segmentation is a row, not a crash
            caught.append(f"analyse: {err}")
    bent = int(np.count_nonzero(truth.columns.get("bend", np.zeros(truth.n))))
    bend = _bend_errors(truth, found, m, vs)
    return {**bend, "length_bias_pct": 100 * s["length_bias_rel"], "geometry_s": _geometry_seconds(res),
            "scene": name, "vox_per_D": vpd, "rods": truth.n, "bent": bent, "found": found.n,
            "recall": s["recall"], "precision": s["precision"], "centre_med_vox": s.get("center_median_vox"),
            "axis_med_deg": s["axis_median_deg"], "axis_p95_deg": s["axis_p95_deg"],
            "length_med_pct": 100 * s["length_median_rel"], "diam_med_pct": 100 * s["diameter_median_rel"],
            "dphi_inf": dphi, "dphi_inf_rods": dphi_rods, "flagged": res.report.get("rods_flagged"),
            "rod_length_used": res.report.get("rod_length_used"),
            "warnings": " / ".join(caught), "seconds": dt}


def _bend_errors(truth, found, m, vs: float) -> dict:
    """The bends found against the true ones, over the matched rods.

    ``length_bias_bent_pct``: median signed length error of the bent rods;
    ``bent_found``: matched rods found bent; ``straight_bent``: true straight
    rods found bent; ``bend_err_*_vox``: |sagitta found - true| (voxels) over
    every matched rod; ``bend_dir_med_deg``: median angle between the bend
    directions of the rods bent in both tables.
    """
    t_sag = np.asarray(truth.columns.get("bend", np.zeros(truth.n)), dtype=float)[m.truth_index]
    f_sag = np.asarray(found.columns.get("bend", np.zeros(found.n)), dtype=float)[m.found_index]
    out = {"bent_found": int(np.count_nonzero(f_sag)), "straight_bent": int(np.count_nonzero(f_sag[t_sag == 0]))}
    err = np.abs(f_sag - t_sag) / vs
    out["bend_err_med_vox"] = float(np.median(err)) if err.size else float("nan")
    out["bend_err_p95_vox"] = float(np.percentile(err, 95)) if err.size else float("nan")
    bent = t_sag > 0
    out["length_bias_bent_pct"] = 100 * float(np.median(m.length_error[bent])) if bent.any() else float("nan")
    both = bent & (f_sag > 0)
    out["bend_dir_med_deg"] = float("nan")
    if both.any() and all(k in truth.columns for k in ("bend_ux", "bend_uy", "bend_uz")):
        td = np.column_stack([truth.columns[k] for k in ("bend_ux", "bend_uy", "bend_uz")])[m.truth_index[both]]
        fd = np.column_stack([found.columns[k] for k in ("bend_ux", "bend_uy", "bend_uz")])[m.found_index[both]]
        # the true direction made perpendicular to the true axis, as the renderer takes it
        u = truth.axes[m.truth_index[both]]
        td = td - np.sum(td * u, axis=1, keepdims=True) * u
        td /= np.linalg.norm(td, axis=1, keepdims=True)
        out["bend_dir_med_deg"] = float(np.median(np.degrees(np.arccos(np.clip(np.sum(td * fd, axis=1), -1, 1)))))
    return out


def _geometry_seconds(res) -> float:
    """Wall time of the segmentation's geometry stage (s; NaN when not timed)."""
    return float(res.timings.get("geometry", float("nan")))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="four cases at 6 and 8 voxels per diameter")
    ap.add_argument("--cases", help="comma-separated scene:voxels_per_D, e.g. identical:8,bent:16")
    args = ap.parse_args(argv)
    todo = QUICK if args.quick else ALL
    if args.cases:
        todo = [(p.split(":")[0], float(p.split(":")[1])) for p in args.cases.split(",")]
    print(f"{'scene':12s} {'vpD':>4s} {'found':>9s} {'recall':>6s} {'prec':>6s} {'centre':>6s} {'axis':>6s} "
          f"{'ax95':>6s} {'L%':>5s} {'D%':>5s} {'dphi':>8s} {'dphi_r':>8s} {'flag':>4s} {'s':>5s} {'Lbias':>6s} "
          f"{'Lb_bent':>7s} {'bent':>7s} {'bend_err':>8s} {'p95':>5s} {'dir':>5s}  warnings")
    for name, vpd in todo:
        r = run_case(name, vpd)
        print(f"{r['scene']:12s} {r['vox_per_D']:4.1f} {r['found']:4d}/{r['rods']:<4d} {r['recall']:6.3f} "
              f"{r['precision']:6.3f} {r['centre_med_vox'] or float('nan'):6.3f} {r['axis_med_deg']:6.3f} "
              f"{r['axis_p95_deg']:6.2f} {r['length_med_pct']:5.2f} {r['diam_med_pct']:5.2f} {r['dphi_inf']:+8.4f} {r['dphi_inf_rods']:+8.4f} "
              f"{r['flagged'] or 0:4d} {r['seconds']:5.1f} {r['length_bias_pct']:+6.2f} {r['length_bias_bent_pct']:+7.2f} "
              f"{r['bent_found']:3d}/{r['bent']:<3d} {r['bend_err_med_vox']:8.3f} {r['bend_err_p95_vox']:5.2f} "
              f"{r['bend_dir_med_deg']:5.1f}  {r['warnings']}", flush=True)
        record("segment_real_rods", FIGURES, [r], options=" ".join(argv if argv is not None else sys.argv[1:]),
               extend=True)


if __name__ == "__main__":
    main()
