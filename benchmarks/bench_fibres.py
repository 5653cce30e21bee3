"""Fibres longer than the view: whole objects or pieces, by the smoothing used.

Two kinds of scene, each segmented without hints with ``denoise='auto'`` (a
noisy scan in which no rod end is seen is smoothed along the objects' axes),
``'along'`` and a Gaussian of 1 voxel:

- a ply of parallel synthetic fibres (4 voxels across, 1 voxel apart on a
  hexagonal lattice, crossing a 40 x 48 x 48 view along x; blur 0.8, uint8) at
  CNR 3, 4 and 6: the truth is the fibre table, every fibre one object 48
  voxels long (``matched``: fibres with a found object on their line, within
  a voxel and 3 degrees, at least 0.9 of the view long);
- the same ply whose fibres fade (each keeps 0.4 of its contrast over two
  4-voxel stretches at random places, as a real composite's fibres do) at
  CNR 4 and 6: a fibre's core breaks there, its axis line does not;
- the real fibre composite crop of the tests (``tests/data/real/qim3d-fibres-64.tif``)
  and, with ``--volume``, any other scan (e.g. the whole 150^3 volume of the
  qim3d 1.5.3 wheel): no truth per fibre; the fibres are continuous, so the
  objects' ``median_aspect`` (by count) and the material-weighted median
  length (``median_length_by_material``, voxels) say how whole they came out.

    nice -n 10 python benchmarks/bench_fibres.py [--volume SCAN.tif --voxel-size 1]

Appends the rows to ``benchmarks/results/fibres.csv``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks"), str(ROOT / "tests")]

from results_csv import record  # noqa: E402

FIGURES = ["denoise", "cnr", "fibres", "objects", "matched", "median_aspect", "median_length_by_material",
           "decision", "seconds"]
REAL_CROP = ROOT / "tests" / "data" / "real" / "qim3d-fibres-64.tif"


def _by_material(table) -> float:
    w, L = table.columns["n_voxels"], table.lengths
    o = np.argsort(L)
    return float(L[o][np.searchsorted(np.cumsum(w[o]), 0.5 * w.sum())])


def _run(data, voxel_size, denoise):
    from xraypack.segment import segment_volume

    t0 = time.perf_counter()
    res = segment_volume(data, voxel_size=voxel_size, denoise=denoise)
    return res.table, time.perf_counter() - t0


def _matched(truth, table, view):
    n = 0
    for y, z in truth.centers[:, 1:]:
        d = np.hypot(table.centers[:, 1] - y, table.centers[:, 2] - z)
        k = int(np.argmin(d))
        n += bool(d[k] < 1.0 and abs(table.axes[k, 0]) > np.cos(np.radians(3.0)) and table.lengths[k] > 0.9 * view)
    return n


def _row(scene, denoise, table, seconds, **extra):
    return {"scene": scene, "denoise": str(denoise), "objects": table.n,
            "median_aspect": round(float(np.median(table.lengths / table.diameters)), 2),
            "median_length_by_material": round(_by_material(table), 1), "decision": table.meta["denoise"][:60],
            "seconds": round(seconds, 1), **extra}


def main():
    import logging

    from test_segment_fibres import _faint_ply, _fibre_ply
    from xraypack.volume import read_volume

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--volume", type=Path, default=None, help="a further real fibre scan to measure")
    ap.add_argument("--voxel-size", type=float, default=1.0, help="its voxel size (mm; default 1)")
    args = ap.parse_args()
    logging.getLogger("xraypack").setLevel(logging.ERROR)
    rows = []
    for cnr in (3.0, 4.0, 6.0):
        truth, data = _fibre_ply(gap=1.0, cnr=cnr)
        for denoise in ("auto", "along", 1.0):
            t, s = _run(data, 1.0, denoise)
            rows.append(_row("synthetic ply, 4 vox fibres 1 vox apart, 40x48x48", denoise, t, s, cnr=cnr,
                             fibres=truth.n, matched=_matched(truth, t, 48.0)))
            print(rows[-1])
    for cnr in (4.0, 6.0):
        truth, data = _faint_ply(cnr=cnr, seed=1)
        for denoise in ("auto", "along", 1.0):
            t, s = _run(data, 1.0, denoise)
            rows.append(_row("synthetic ply fading over two 4-vox stretches per fibre (0.4 contrast), 40x48x48",
                             denoise, t, s, cnr=cnr, fibres=truth.n, matched=_matched(truth, t, 48.0)))
            print(rows[-1])
    scans = [(REAL_CROP, 1.0, "qim3d fibre composite, 64^3 crop")]
    if args.volume is not None:
        scans.append((args.volume, args.voxel_size, f"{args.volume.name}"))
    for path, vs, scene in scans:
        vol = read_volume(path, voxel_size=vs)
        for denoise in ("auto", 1.0):
            t, s = _run(vol, vs, denoise)
            rows.append(_row(scene, denoise, t, s))
            print(rows[-1])
    record("fibres", FIGURES, rows)


if __name__ == "__main__":
    main()
