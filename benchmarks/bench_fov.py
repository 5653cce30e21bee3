"""Scans whose field of view does not hold the whole packing: a container partly outside, a region of interest.

A deposited bed (alpha = 2 rods, D = 0.8 mm, R = 4 mm, a 1 mm wall) is
rendered by ``xraypack.synth.render_ct`` at 8 voxels per diameter (blur 0.8
voxel, CNR 6, uint8) and cropped:

- **container cut**: the volume's x face at ``f R`` from the axis (and, for
  ``corner``, the y face too), so that part of the wall's circle is outside
  the view. The segmentation's global measurements run on the crop
  (``segment_volume``); ``wall_vox`` and ``center_vox`` are the found inner
  radius and axis minus the truth, voxels; ``outside`` the share of the inner
  disk's area outside the view (0.094 for a face at 0.7 R: a quarter of the
  circle's arc).
- **region of interest**: an interior crop (no wall) segmented with ``--roi``
  boxes; ``phi_err`` is the analyser's phi_inf of the box minus phi of the box
  from the true rods (Monte Carlo, 400 000 points, standard error
  ``phi_mc_err``); ``cut_excess_vox`` the largest length of a rod cut by the
  volume's faces beyond the extent of its true body inside the volume, voxels.

    nice -n 10 python benchmarks/bench_fov.py [--quick]

Appends the rows to ``benchmarks/results/fov.csv``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]

from results_csv import record  # noqa: E402

FIGURES = ["case", "outside", "wall_found", "wall_vox", "center_vox", "n_rods", "phi", "phi_true", "phi_mc_err",
           "phi_err", "cut_rods", "cut_excess_vox", "seconds"]

R, D, VS = 4.0, 0.8, 0.1


def _bed(seed):
    from xraypack.synth import render_ct
    from xraypack.synth.grid import default_grid
    from xraypack.synth.placement import deposit

    table = deposit(alpha=2, diameter=D, radius=R, height=4.0, n=400, seed=seed)
    vol = render_ct(table, voxel_size=VS, wall=1.0, air=0.1, blur=0.8, cnr=6, dtype="uint8", seed=5)
    o = default_grid(table, VS, wall=1.0).origin
    return table, np.asarray(vol.data), (-o[1] / VS, -o[2] / VS)


def _outside_share(f, g):
    """Share of the unit disk beyond x = -f (and y = -g): Monte Carlo on a fine grid."""
    u = np.linspace(-1, 1, 2001)
    x, y = np.meshgrid(u, u)
    disk = x * x + y * y < 1
    out = (x < -f) | ((y < -g) if g is not None else False)
    return float((disk & out).sum() / disk.sum())


def container_cases(table, data, axis, cases):
    from xraypack.segment import segment_volume

    cy, cx = axis
    rows = []
    for name, f, g in cases:
        i0 = int(round(cx - f * R / VS))
        j0 = 0 if g is None else int(round(cy - g * R / VS))
        crop = np.ascontiguousarray(data[:, j0:, i0:])
        t0 = time.time()
        res = segment_volume(crop, voxel_size=VS, rod_diameter=D)
        c = res.report["container"]
        rows.append({"case": name, "outside": _outside_share(f, g), "wall_found": int(c["wall_found"]),
                     "wall_vox": (c["radius"] - R) / VS if c["wall_found"] else math.nan,
                     "center_vox": math.hypot(c["center_y"] / VS - (cy - j0), c["center_x"] / VS - (cx - i0))
                     if c["wall_found"] else math.nan, "n_rods": res.table.n, "seconds": time.time() - t0})
    return rows


def _in_rods(table, p):
    hit = np.zeros(len(p), bool)
    for c, u, L, d in zip(table.centers, table.axes, table.lengths, table.diameters):
        w = p - c
        s = w @ u
        hit |= (np.abs(s) <= 0.5 * L) & (np.linalg.norm(w - np.outer(s, u), axis=1) <= 0.5 * d)
    return hit


def _cut_excess(table, found, lo, hi, rng):
    """Largest found length of a cut rod beyond its true body's extent inside the box (mm), and the count."""
    from xraypack.compare import match_rods

    m = match_rods(table, found)
    cut = found.columns["edge"][m.found_index] == 1
    worst = -math.inf
    for i, j in zip(m.truth_index[cut], m.found_index[cut]):
        c, u, L, a = table.centers[i], table.axes[i], table.lengths[i], 0.5 * table.diameters[i]
        s = rng.uniform(-0.5 * L, 0.5 * L, 20_000)
        e1 = np.cross(u, [0.0, 0.0, 1.0] if abs(u[2]) < 0.9 else [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        r, th = a * np.sqrt(rng.uniform(0, 1, s.size)), rng.uniform(0, 2 * np.pi, s.size)
        p = c + np.outer(s, u) + np.outer(r * np.cos(th), e1) + np.outer(r * np.sin(th), e2)
        seen = ((p > lo) & (p < hi)).all(axis=1)
        if seen.any():
            worst = max(worst, found.lengths[j] - (s[seen].max() - s[seen].min()))
    return worst, int(cut.sum())


def roi_cases(table, data, axis, boxes, half=22):
    from xraypack.analyse import analyse
    from xraypack.segment import segment_volume

    j, i = (int(round(v)) for v in axis)
    crop = np.ascontiguousarray(data[:, j - half:j + half, i - half:i + half])
    rng = np.random.default_rng(1)
    rows = []
    for box in boxes:
        t0 = time.time()
        res = segment_volume(crop, voxel_size=VS, rod_diameter=D, roi="box:" + ",".join(map(str, box)))
        a = analyse(res.table, n_boot=0)
        lo, hi = np.array(box[0::2]), np.array(box[1::2])
        n = 400_000
        phi_true = float(_in_rods(table, rng.uniform(lo, hi, size=(n, 3))).mean())
        z0, y0, x0 = (float(v) for v in res.table.meta["volume_origin"])
        vlo = np.array([x0, y0, z0])
        excess, n_cut = _cut_excess(table, res.table, vlo, vlo + VS * np.array(crop.shape[::-1]), rng)
        rows.append({"case": "roi box " + " ".join(f"{v:g}" for v in box), "n_rods": res.table.n,
                     "phi": a.phi_inf, "phi_true": phi_true, "phi_mc_err": math.sqrt(phi_true * (1 - phi_true) / n),
                     "phi_err": a.phi_inf - phi_true, "cut_rods": n_cut, "cut_excess_vox": excess / VS,
                     "seconds": time.time() - t0})
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two container cuts and one box")
    args = ap.parse_args(argv)
    table, data, axis = _bed(2)
    cuts = [("x face at 0.9 R", 0.9, None), ("x face at 0.7 R", 0.7, None), ("x face at 0.5 R", 0.5, None),
            ("x face at 0.3 R", 0.3, None), ("x face on the axis", 0.0, None),
            ("corner: x and y faces at 0.7 R", 0.7, 0.7)]
    boxes = [(-1.6, 1.4, -1.2, 1.8, 1.0, 3.0), (-2.0, 2.0, -2.0, 2.0, 1.0, 3.5), (-1.0, 1.0, -1.0, 1.0, 1.5, 2.5)]
    if args.quick:
        cuts, boxes = [cuts[1], cuts[5]], boxes[:1]
    rows = container_cases(table, data, axis, cuts) + roi_cases(table, data, axis, boxes)
    for r in rows:
        print("  ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in r.items()))
    record("fov", FIGURES, rows, scene="deposited bed, alpha 2, 66 rods, 8 voxels per D, blur 0.8, CNR 6")


if __name__ == "__main__":
    main()
