"""Peak memory of a chunked segmentation by stage, in bytes per slab voxel.

``bench_segment_large.py``'s long-rod block (the jammed ``alpha16_long``
sample, D 8, L 128 voxels, blur 1, CNR 5, uint8) tiled ``--tiles`` times in x
and y and ``--tiles-z`` times in z, written as an uncompressed TIFF and
segmented from its memory map by z-slabs of ``--chunk-size`` slices in a fresh
process. Every stage of the slab chain (the functions :mod:`xraypack.segment.slabs`
calls) is timed and its peak resident memory read from ``/proc/self/status``
(``VmHWM``, reset before the stage through ``/proc/self/clear_refs``); the
bytes per slab voxel are the run's peak over the largest slab's voxels (``added``: less the
resident set before the run, the imported libraries).
``--tables`` also writes the rod table to compare runs.

    nice -n 10 python benchmarks/bench_segment_memory.py [--tiles 2 --tiles-z 1 --chunk-size 250]

Appends the row to ``benchmarks/results/segment_memory.csv``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "benchmarks")]
OUT = ROOT / "benchmarks" / "out"

from results_csv import record  # noqa: E402

FIGURES = ["shape", "slab_mvoxels", "slabs", "rods", "seconds", "peak_rss_MiB", "bytes_per_slab_voxel",
           "start_rss_MiB", "added_bytes_per_slab_voxel", "peak_stage", "stages"]

CHILD = r"""
import functools, json, sys, time
sys.path[:0] = [{root!r}]
import xraypack.segment.slabs as S
from xraypack.volume import read_volume
from xraypack.segment import segment_volume

def status(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1]) * 1024

def reset():
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")

stages, top = {{}}, [0]

def watch(name, fn):
    @functools.wraps(fn)
    def run(*a, **k):
        top[0] = max(top[0], status("VmHWM"))
        reset()
        t = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            hwm = status("VmHWM")
            top[0] = max(top[0], hwm)
            s = stages.setdefault(name, [0, 0.0])
            s[0], s[1] = max(s[0], hwm), s[1] + time.perf_counter() - t
    return run

for name in ("smooth", "smooth_along", "apply_thresholds", "sharpen", "container_image", "distance_map",
             "core_markers", "axis_ridges", "grey_crops", "repair_markers", "label_sums", "flood", "rod_geometry",
             "split_overfull", "absorb_fragments", "refine_axes", "forward_fit", "fit_axes", "rods_image",
             "material_volumes", "relabel"):
    setattr(S, name, watch(name, getattr(S, name)))
S.slab_task = watch("slab_task", S.slab_task)
import xraypack.segment.pipeline as P
P.slab_task = S.slab_task

vol = read_volume({path!r})
start = status("VmRSS")
t0 = time.perf_counter()
res = segment_volume(vol, rod_length={length!r}, rod_diameter={diameter!r}, chunk_size={chunk!r})
dt = time.perf_counter() - t0
if {table!r}:
    res.table.write({table!r})
peak = max(top[0], status("VmHWM"))
print(json.dumps(dict(seconds=dt, peak=peak, start=start, rods=res.table.n, stages=stages,
                      slabs=res.report.get("chunks", {{}}).get("slabs", 1),
                      overlap=res.report.get("chunks", {{}}).get("overlap", 0))))
"""


def main():
    from bench_segment_large import long_block
    from test_segment_chunked import VS, scan

    from xraypack.segment.slabs import layout
    from xraypack.volume import write_volume

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tiles", type=int, default=2, help="blocks of 200^2 voxels in x and in y (default 2)")
    ap.add_argument("--tiles-z", type=int, default=1, help="blocks of 200 slices in z (default 1)")
    ap.add_argument("--chunk-size", type=int, default=250, help="slab core, slices (default 250)")
    ap.add_argument("--tables", help="also write the rod table to this CSV file")
    args = ap.parse_args()
    table, side, height = long_block()
    L, D = float(np.median(table.lengths)), float(np.median(table.diameters))
    OUT.mkdir(parents=True, exist_ok=True)
    cache = OUT / "long_block.npy"
    if cache.exists():
        block = np.load(cache)
    else:
        block = np.clip(scan(table, side, height) // 16, 0, 255).astype(np.uint8)
        np.save(cache, block)
    data = np.tile(block, (args.tiles_z, args.tiles, args.tiles))
    path = OUT / "memory.tif"
    write_volume(path, data, voxel_size=VS)
    shape = data.shape
    del data
    code = CHILD.format(root=str(ROOT), path=str(path), chunk=args.chunk_size, length=L, diameter=D,
                        table=args.tables)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    path.unlink()
    if out.returncode:
        sys.exit(f"bench_segment_memory: the segmentation failed (exit status {out.returncode})")
    r = json.loads(out.stdout.strip().splitlines()[-1])
    slabs = layout(shape[0], args.chunk_size, r["overlap"])
    slab_vox = max(e1 - e0 for _, _, e0, e1 in slabs) * shape[1] * shape[2]
    st = {k: v for k, v in r["stages"].items() if k != "slab_task"}
    worst = max(st, key=lambda k: st[k][0])
    text = "; ".join(f"{k} {v[0] / slab_vox:.1f} B {v[1]:.1f} s" for k, v in sorted(st.items(), key=lambda kv: -kv[1][0]))
    row = {"scene": f"{args.tiles}x{args.tiles}x{args.tiles_z} tiles of {table.n} rods (jammed alpha16_long sample, "
                    f"D {D / VS:.0f}, L {L / VS:.0f} voxels, blur 1, CNR 5, uint8)",
           "shape": "x".join(map(str, shape)), "slab_mvoxels": slab_vox / 1e6, "slabs": r["slabs"], "rods": r["rods"],
           "seconds": r["seconds"], "peak_rss_MiB": r["peak"] / 2**20, "bytes_per_slab_voxel": r["peak"] / slab_vox,
           "start_rss_MiB": r["start"] / 2**20, "added_bytes_per_slab_voxel": (r["peak"] - r["start"]) / slab_vox,
           "peak_stage": worst, "stages": text}
    print(json.dumps(row, indent=1), f"\n(child {time.perf_counter() - t0:.0f} s)", flush=True)
    record("segment_memory", FIGURES, [row], extend=True,
           options=f"--tiles {args.tiles} --tiles-z {args.tiles_z} --chunk-size {args.chunk_size}")


if __name__ == "__main__":
    main()
