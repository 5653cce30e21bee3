"""Peak memory and run time of chunked against in-memory segmentation, against volume size.

The volume is one synthetic block of randomly oriented rods (D = 8 voxels,
L = 32 voxels, 96 x 96 voxels across, blur 1 voxel, CNR 5) stacked in z to
the height wanted, written as an uncompressed uint8 TIFF and read back as a
memory map (:func:`xraypack.volume.read_volume`). Every run is a fresh
process with its own peak resident set (``VmHWM``: includes the memory map's
pages that were touched; ``ru_maxrss`` would also count the parent's pages at
the fork, which Linux carries across ``execve``) and tracemalloc peak (NumPy and
Python allocations). Both methods get the rod hints; the chunked one uses
its default chunk size, four times the overlap (176 + 2 x 44 slices a slab).

    nice -n 10 python benchmarks/bench_segment_chunked.py [--quick]

Prints a table, appends every run to ``benchmarks/results/chunked.csv``
(``results_csv.py``) and writes ``benchmarks/out/chunked_memory.png`` and
``chunked.csv`` (that run's rows in bytes).
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]
OUT = ROOT / "benchmarks" / "out"
sys.path.insert(0, str(ROOT / "benchmarks"))

from results_csv import record  # noqa: E402

#: The figures of results/chunked.csv (memory in MiB; same_rods and the centre
#: difference on the chunked row, against the in-memory run of the same volume).
FIGURES = ["method", "shape", "mvoxels", "seconds", "traced_MiB", "peak_rss_MiB", "rods", "rods_true", "slabs",
           "same_rods", "max_center_diff_vox"]

CHILD = r"""
import json, resource, sys, time, tracemalloc
sys.path[:0] = [{root!r}]
from xraypack.volume import read_volume
from xraypack.segment import segment_volume
from xraypack.segment.survey import default_overlap
vol = read_volume({path!r})
tracemalloc.start()
t0 = time.perf_counter()
if {chunked!r}:
    # slab cores of four halos (a halo: one rod length plus a diameter plus 4 voxels)
    res = segment_volume(vol, rod_length=4.0, rod_diameter=1.0,
                         chunk_size=4 * default_overlap(4.0, 1.0, vol.voxel_size[0]))
else:
    res = segment_volume(vol, rod_length=4.0, rod_diameter=1.0)
dt = time.perf_counter() - t0
peak = tracemalloc.get_traced_memory()[1]
tracemalloc.stop()
res.table.write({path!r} + ({chunked!r} and ".chunked.csv" or ".inmem.csv"))
# VmHWM: the peak resident set of this process image. (ru_maxrss would also count
# the parent's pages at the fork before exec: Linux carries it across execve.)
hwm = [int(l.split()[1]) * 1024 for l in open("/proc/self/status") if l.startswith("VmHWM")]
maxrss = hwm[0] if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps(dict(seconds=dt, traced=peak, maxrss=maxrss,
                      rods=res.table.n, slabs=res.report.get("chunks", {{}}).get("slabs", 1))))
"""


def run(path, chunked):
    code = CHILD.format(root=str(ROOT), path=str(path), chunked=chunked)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="three sizes only")
    args = ap.parse_args()
    from test_segment_chunked import VS, scan, scene

    from xraypack.compare import match_rods
    from xraypack.rodtable import read_rod_table
    from xraypack.volume import write_volume

    OUT.mkdir(parents=True, exist_ok=True)
    table = scene(160, side=12.0, height=10.0, seed=7)
    block = scan(table, 12.0, 10.0)
    block = np.clip(block // 16, 0, 255).astype(np.uint8)  # air ~62, rods ~187, noise ~25
    reps_list = (4, 8, 16) if args.quick else (4, 8, 16, 32, 64)
    rows = []
    for reps in reps_list:
        data = np.concatenate([block] * reps)
        path = OUT / f"chunked_{reps}.tif"
        write_volume(path, data, voxel_size=VS)
        shape_text, mvox = "x".join(map(str, data.shape)), data.size / 1e6
        del data
        for chunked in (False, True):
            r = run(path, chunked)
            r.update(method="chunked" if chunked else "in-memory", shape=shape_text, mvoxels=mvox,
                     rods_true=reps * table.n)
            rows.append(r)
            print(f"{r['method']:>9} {r['shape']:>12} {r['mvoxels']:6.1f} Mvox  {r['seconds']:7.1f} s  "
                  f"traced {r['traced'] / 2**20:7.0f} MiB  peak RSS {r['maxrss'] / 2**20:7.0f} MiB  "
                  f"rods {r['rods']} / {r['rods_true']}  slabs {r['slabs']}", flush=True)
        a = read_rod_table(str(path) + ".inmem.csv")
        b = read_rod_table(str(path) + ".chunked.csv")
        m = match_rods(a, b)
        rows[-1]["same_rods"] = int(m.n_matched == a.n == b.n)
        rows[-1]["max_center_diff_vox"] = float(np.max(m.center_error) / VS) if m.n_matched else float("nan")
        print(f"          chunked vs in-memory: {m.n_matched} matched of {a.n} / {b.n}, "
              f"max centre difference {rows[-1]['max_center_diff_vox']:.2e} voxel", flush=True)
        path.unlink()
        record("chunked", FIGURES, [
            {"scene": f"{reps} stacked blocks of {table.n} rods (D 8, L 32 voxels, blur 1, CNR 5, uint8)",
             **{k: r.get(k) for k in FIGURES if k in r}, "traced_MiB": r["traced"] / 2**20,
             "peak_rss_MiB": r["maxrss"] / 2**20} for r in rows[-2:]])
    keys = ["method", "shape", "mvoxels", "seconds", "traced", "maxrss", "rods", "rods_true", "slabs",
            "same_rods", "max_center_diff_vox"]
    with open(OUT / "chunked.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    print("\n| method | shape | Mvoxels | time (s) | traced peak (MiB) | peak RSS (MiB) | rods |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['method']} | {r['shape']} | {r['mvoxels']:.1f} | {r['seconds']:.1f} | "
              f"{r['traced'] / 2**20:.0f} | {r['maxrss'] / 2**20:.0f} | {r['rods']} |")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for method, mk in (("in-memory", "o-"), ("chunked", "s-")):
        rr = [r for r in rows if r["method"] == method]
        x = [r["mvoxels"] for r in rr]
        ax[0].plot(x, [r["maxrss"] / 2**20 for r in rr], mk, label=f"{method}, peak RSS")
        ax[0].plot(x, [r["traced"] / 2**20 for r in rr], mk, alpha=0.5, label=f"{method}, traced")
        ax[1].plot(x, [r["seconds"] for r in rr], mk, label=method)
    ax[0].set(xlabel="volume (million voxels)", ylabel="peak memory (MiB)")
    ax[1].set(xlabel="volume (million voxels)", ylabel="run time (s)")
    for a_ in ax:
        a_.legend()
        a_.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(OUT / "chunked_memory.png", dpi=120)
    print(f"wrote {OUT / 'chunked_memory.png'}")


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"total {time.perf_counter() - t0:.0f} s")
