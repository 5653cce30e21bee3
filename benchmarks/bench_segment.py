"""Segmentation benchmark: accuracy, run time and peak memory of ``segment_volume``.

Scenes are dense layered packings of alpha = 8 rods (``tests/test_segment_scenes.py``)
and a jammed packing of the simulator (``tests/data/jammed_alpha8_150.csv``),
rendered with ``xraypack.synth.render_volume`` (partial volume), a Gaussian
point-spread function and Gaussian noise at a contrast-to-noise ratio. Every
case is segmented in a fresh process (so that its peak memory is its own) and
matched one to one with the truth (``xraypack.compare``).

    nice -n 10 python benchmarks/bench_segment.py [--quick] [--large]

Prints a table, appends every case to ``benchmarks/results/segment.csv``
(``results_csv.py``: date, commit, machine, scene = the case, options, the
figures below) and writes ``benchmarks/out/segment_*.png`` and ``segment.csv``
(that run's rows, for ``--replot``).
"""

from __future__ import annotations

import argparse
import csv
import multiprocessing as mp
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]
OUT = ROOT / "benchmarks" / "out"
sys.path.insert(0, str(ROOT / "benchmarks"))

from results_csv import record  # noqa: E402

#: The figures of results/segment.csv (the scene column is the case's name).
FIGURES = ["shape", "vox_per_D", "blur", "cnr", "rods", "found", "recall", "precision", "centre_med_vox",
           "centre_p95_vox", "axis_med_deg", "axis_p95_deg", "length_med_pct", "diam_bias_pct", "seconds",
           "peak_GiB", "render_s", "cpu_s", "stages"]

D, L = 3.2, 25.6  # the paper's rods, mm (alpha = 8)


def _segment_child(path, vs, q, shape_model="cylinder"):
    from xraypack.segment import segment_volume
    from xraypack.volume import Volume

    data = np.load(path, mmap_mode="r")
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = time.perf_counter()
    res = segment_volume(Volume(data, (vs,) * 3), shape=shape_model)
    dt = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2  # GiB (ru_maxrss in KiB)
    res.table.write(str(path) + ".rods.csv")
    q.put((dt, peak, res.timings, cpu))


def run_case(name, table, vs, *, blur=1.5, cnr=4.0, shape=None, seed=0, shape_model="cylinder"):
    from test_segment_scenes import ct

    from xraypack.compare import match_rods
    from xraypack.rodtable import read_rod_table
    from xraypack.synth import render_volume

    if shape is None:
        n = int(np.ceil(2 * table.container_radius / vs)) + 4
        shape = (int(np.ceil(table.container_height / vs - 1e-9)), n, n)
    t0 = time.perf_counter()
    frac = render_volume(table, voxel_size=vs, shape=shape).data
    vol = ct(frac, blur=blur, cnr=cnr, seed=seed)
    del frac
    render_s = time.perf_counter() - t0
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"bench_{name}.npy"
    np.save(path, vol)
    del vol
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_segment_child, args=(str(path), vs, q, shape_model))
    p.start()
    dt, peak, timings, cpu = q.get()
    p.join()
    found = read_rod_table(str(path) + ".rods.csv")
    s = match_rods(table, found).summary(vs)
    path.unlink()
    row = {"case": name, "shape": "x".join(map(str, shape)), "vox_per_D": D / vs, "blur": blur,
           "cnr": cnr, "rods": table.n, "found": found.n, "recall": s["recall"], "precision": s["precision"],
           "centre_med_vox": s["center_median_vox"], "centre_p95_vox": s["center_p95_vox"],
           "axis_med_deg": s["axis_median_deg"], "axis_p95_deg": s["axis_p95_deg"],
           "length_med_pct": 100 * s["length_median_rel"], "diam_bias_pct": 100 * s["diameter_bias_rel"],
           "seconds": dt, "peak_GiB": peak, "render_s": render_s, "cpu_s": cpu,
           "stages": " ".join(f"{k}={v:.2f}" for k, v in timings.items())}
    return row


COLS = [("case", "{}"), ("shape", "{}"), ("vox_per_D", "{:.1f}"), ("blur", "{:.1f}"), ("cnr", "{:g}"),
        ("rods", "{}"), ("found", "{}"), ("recall", "{:.3f}"), ("precision", "{:.3f}"),
        ("centre_med_vox", "{:.3f}"), ("centre_p95_vox", "{:.3f}"), ("axis_med_deg", "{:.3f}"),
        ("axis_p95_deg", "{:.3f}"), ("length_med_pct", "{:.2f}"), ("diam_bias_pct", "{:+.2f}"),
        ("seconds", "{:.2f}"), ("peak_GiB", "{:.2f}")]


def print_row(row, header=False):
    if header:
        print(" | ".join(c for c, _ in COLS))
        print(" | ".join("---" for _ in COLS))
    print(" | ".join(f.format(row[c]) for c, f in COLS), flush=True)


def replot():
    """Redraw the plots from benchmarks/out/segment.csv."""
    with open(OUT / "segment.csv") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k, v in r.items():
            try:
                r[k] = float(v)
            except ValueError:
                pass
    _plots(rows)


def main():
    from test_segment_scenes import layered

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="only the speed-target case")
    ap.add_argument("--large", action="store_true", help="also the paper's large container (630 x 630 x 370)")
    ap.add_argument("--replot", action="store_true", help="only redraw the plots from segment.csv")
    args = ap.parse_args()
    if args.replot:
        return replot()
    small = layered(radius=22.4, height=75.2, diameter=D, length=L, n=172, seed=1)
    dense = layered(radius=22.4, height=75.2, diameter=D, length=L, seed=1)
    rows = []
    first = True

    def add(row):
        nonlocal first
        rows.append(row)
        print_row(row, header=first)
        first = False
        data = {k: v for k, v in row.items() if k != "case"}
        data["cnr"] = row["cnr"] or float("inf")  # cnr 0 renders no noise
        record("segment", FIGURES, [{"scene": row["case"], **data}])

    add(run_case("speed_172", small, 0.2, shape=(376, 239, 239)))
    if not args.quick:
        from xraypack.rodtable import read_rod_table

        jammed = read_rod_table(ROOT / "tests" / "data" / "jammed_alpha8_150.csv")
        for f in (1, 2):
            add(run_case(f"jammed_ds{f}", jammed, 0.2 * f, shape_model="spherocylinder"))
        for f in (1, 2, 3):
            add(run_case(f"dense_ds{f}", dense, 0.2 * f))
        for blur in (0.5, 1.5, 2.5):
            for cnr in (2.0, 4.0, 8.0, 0.0):
                if blur == 1.5 and cnr == 4.0:
                    continue
                add(run_case(f"dense_b{blur}_c{cnr:g}", dense, 0.2, blur=blur, cnr=cnr))
    if args.large:
        big = layered(radius=63.0, height=74.0, diameter=D, length=L, seed=2)
        add(run_case("large_container", big, 0.2, shape=(370, 630, 630)))
    OUT.mkdir(parents=True, exist_ok=True)
    with open(OUT / "segment.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    if not args.quick:
        _plots(rows)


def _plots(rows):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ds = [r for r in rows if r["case"].startswith("dense_ds")]
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.6))
    x = [r["vox_per_D"] for r in ds]
    ax[0].plot(x, [r["recall"] for r in ds], "o-", label="recall")
    ax[0].plot(x, [r["precision"] for r in ds], "s-", label="precision")
    ax[0].set_xlabel("voxels per diameter")
    ax[0].legend()
    ax[1].plot(x, [r["centre_med_vox"] for r in ds], "o-", label="centre median (voxel)")
    ax[1].plot(x, [r["axis_med_deg"] for r in ds], "s-", label="axis median (deg)")
    ax[1].plot(x, [r["length_med_pct"] for r in ds], "^-", label="length median (%)")
    ax[1].set_xlabel("voxels per diameter")
    ax[1].set_yscale("log")
    ax[1].legend()
    ax[2].plot(x, [r["seconds"] for r in ds], "o-")
    ax[2].set_xlabel("voxels per diameter")
    ax[2].set_ylabel("segment time (s)")
    fig.suptitle("Error and run time against downsampling (blur 1.5 voxel, CNR 4)")
    fig.tight_layout()
    fig.savefig(OUT / "segment_downsampling.png", dpi=120)
    plt.close(fig)
    bn = [r for r in rows if r["case"].startswith("dense_b")] + [r for r in rows if r["case"] == "dense_ds1"]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    for blur in sorted({r["blur"] for r in bn}):
        sel = sorted((r for r in bn if r["blur"] == blur), key=lambda r: r["cnr"] or 1e9)
        lab = [("inf" if not r["cnr"] else f"{r['cnr']:g}") for r in sel]
        ax[0].plot(lab, [r["precision"] for r in sel], "o-", label=f"blur {blur}")
        ax[1].plot(lab, [r["centre_med_vox"] for r in sel], "o-", label=f"blur {blur}")
    ax[0].set_xlabel("contrast-to-noise")
    ax[0].set_ylabel("precision")
    ax[1].set_xlabel("contrast-to-noise")
    ax[1].set_ylabel("centre error median (voxel)")
    ax[0].legend()
    fig.tight_layout()
    fig.savefig(OUT / "segment_blur_noise.png", dpi=120)


if __name__ == "__main__":
    main()
