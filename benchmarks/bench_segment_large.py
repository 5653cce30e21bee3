"""A 1000^3-class volume segmented by z-slabs: time, peak memory, recall and precision.

One synthetic block of randomly oriented rods (``tests/test_segment_chunked.py``'s
scene: D = 8 voxels, L = 32 voxels, 160 rods in 96 x 96 x 80 voxels, blur 1
voxel, CNR 5, none closer than 0.03 D) is tiled ``--tiles`` times in x and y
and ``--tiles-z`` times in z (the rods keep a diameter from the block's faces,
so tiles do not touch), written as an uncompressed uint8 TIFF and segmented
from its memory map in a fresh process with the rod hints and the default
chunk size (``segment_volume(chunk_size=...)``). The true table is the block's
rods shifted into every tile; ``recall`` and ``precision`` come from
:func:`xraypack.compare.match_rods`.

    nice -n 10 python benchmarks/bench_segment_large.py [--tiles 10 --tiles-z 12]

Appends the row to ``benchmarks/results/segment_large.csv``.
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

FIGURES = ["shape", "mvoxels", "rods_true", "rods", "recall", "precision", "center_med_vox", "slabs", "seconds",
           "peak_rss_MiB"]

CHILD = r"""
import json, sys, time
sys.path[:0] = [{root!r}]
from xraypack.volume import read_volume
from xraypack.segment import segment_volume
from xraypack.segment.survey import default_overlap
vol = read_volume({path!r})
t0 = time.perf_counter()
res = segment_volume(vol, rod_length=4.0, rod_diameter=1.0,
                     chunk_size=4 * default_overlap(4.0, 1.0, vol.voxel_size[0]))
dt = time.perf_counter() - t0
res.table.write({path!r} + ".csv")
hwm = [int(l.split()[1]) * 1024 for l in open("/proc/self/status") if l.startswith("VmHWM")]
print(json.dumps(dict(seconds=dt, maxrss=hwm[0], rods=res.table.n, slabs=res.report.get("chunks", {{}}).get("slabs", 1))))
"""


def tiled_truth(table, tiles, tiles_z, side, height):
    """The block's rods shifted into every tile (x, y about the middle of the tiled volume)."""
    from xraypack.rodtable import RodTable

    shifts = [((i - (tiles - 1) / 2) * side, (j - (tiles - 1) / 2) * side, k * height)
              for k in range(tiles_z) for j in range(tiles) for i in range(tiles)]
    c = np.concatenate([table.centers + np.array(s) for s in shifts])
    n = len(c)
    return RodTable(centers=c, axes=np.tile(table.axes, (len(shifts), 1)), lengths=np.full(n, 4.0),
                    diameters=np.full(n, 1.0), shape="cylinder", container_radius=tiles * side,
                    container_height=tiles_z * height, source="synthetic")


def main():
    from test_segment_chunked import VS, scan, scene

    from xraypack.compare import match_rods
    from xraypack.rodtable import read_rod_table
    from xraypack.volume import write_volume

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tiles", type=int, default=10, help="blocks in x and in y (default 10: 960 voxels)")
    ap.add_argument("--tiles-z", type=int, default=12, help="blocks in z (default 12: 960 voxels)")
    args = ap.parse_args()
    side, height = 12.0, 10.0
    table = scene(160, side=side, height=height, seed=7)
    block = np.clip(scan(table, side, height) // 16, 0, 255).astype(np.uint8)
    data = np.tile(block, (args.tiles_z, args.tiles, args.tiles))
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / "large.tif"
    t0 = time.perf_counter()
    write_volume(path, data, voxel_size=VS)
    shape, mvox = "x".join(map(str, data.shape)), data.size / 1e6
    del data
    print(f"{shape}: {mvox:.0f} Mvoxels written in {time.perf_counter() - t0:.0f} s", flush=True)
    code = CHILD.format(root=str(ROOT), path=str(path))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    truth = tiled_truth(table, args.tiles, args.tiles_z, side, height)
    found = read_rod_table(str(path) + ".csv")   # no wall: x, y about the volume's middle, z from its bottom
    s = match_rods(truth, found).summary(VS)
    row = {"scene": f"{args.tiles}x{args.tiles}x{args.tiles_z} tiles of {table.n} rods (D 8, L 32 voxels, blur 1, "
                    "CNR 5, uint8)", "shape": shape, "mvoxels": mvox, "rods_true": truth.n, "rods": r["rods"],
           "recall": s["recall"], "precision": s["precision"], "center_med_vox": s["center_median_vox"],
           "slabs": r["slabs"], "seconds": r["seconds"], "peak_rss_MiB": r["maxrss"] / 2**20}
    print(row, flush=True)
    path.unlink()
    Path(str(path) + ".csv").unlink()
    record("segment_large", FIGURES, [row])


if __name__ == "__main__":
    main()
