"""A 1000^3-class volume segmented by z-slabs: time, peak memory, recall and precision.

One synthetic block of rods is tiled ``--tiles`` times in x and y and
``--tiles-z`` times in z (the rods keep a diameter from the block's faces, so
tiles do not touch), rendered with ``tests/test_segment_chunked.py``'s scan
(blur 1 voxel, CNR 5, 0.125 mm voxels), written as an uncompressed uint8 TIFF
and segmented from its memory map in a fresh process (``--hints``: both rod
hints, the diameter only, or none) by z-slabs of ``--chunk-size`` slices (by
default 4 halos, ``segment_volume``'s own default). The block (``--scene``):

- ``short``: ``tests/test_segment_chunked.py``'s random rods, D = 8 voxels,
  L = 32 voxels (alpha 4), 52 in 96 x 96 x 80 voxels, none closer than 0.03 D
  (10 x 10 x 12 tiles: 960^3);
- ``long``: the bundled ``alpha16_long`` sample's jammed packing (106 rods,
  alpha 16, touching) scaled to D = 8 voxels, L = 128 voxels, in 200^3 voxels
  (4 x 4 x 5 tiles: 1000 x 800 x 800; ``--tiles 5 --tiles-z 5``: 1000^3).
  Its halo is 140 slices, so a slab of ``segment_volume``'s default chunk (4
  halos, 560 slices) would hold up to 840 slices; the default chunk here is
  250 slices (slabs of at most 530 slices: of 1000^2 voxels, an 11.0 GiB peak
  in the row of 2026-12-18, about 30 bytes a slab voxel as in
  ``docs/segmentation.md``'s chunk-size rule).

The true table is the block's rods shifted into every tile; ``recall`` and
``precision`` come from :func:`xraypack.compare.match_rods`.

    nice -n 10 python benchmarks/bench_segment_large.py [--tiles 10 --tiles-z 12]
    nice -n 10 python benchmarks/bench_segment_large.py --scene long [--tiles 4 --tiles-z 5]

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
import json, logging, sys, time
sys.path[:0] = [{root!r}]
logging.basicConfig(stream=sys.stderr, level=logging.INFO, format="%(message)s")
from xraypack.volume import read_volume
from xraypack.segment import segment_volume
from xraypack.segment.survey import default_overlap
vol = read_volume({path!r})
t0 = time.perf_counter()
res = segment_volume(vol, rod_length={length!r}, rod_diameter={diameter!r},
                     chunk_size={chunk!r} or 4 * default_overlap({L!r}, {D!r}, vol.voxel_size[0]))
dt = time.perf_counter() - t0
res.table.write({path!r} + ".csv")
hwm = [int(l.split()[1]) * 1024 for l in open("/proc/self/status") if l.startswith("VmHWM")]
print(json.dumps(dict(seconds=dt, maxrss=hwm[0], rods=res.table.n, slabs=res.report.get("chunks", {{}}).get("slabs", 1))))
"""


#: The long-rod block: its side and height, mm (200 voxels of 0.125 mm), and its rods' diameter, mm.
LONG_SIDE, LONG_D = 25.0, 1.0


def long_block():
    """The bundled alpha16_long packing scaled to D = 1 mm (8 voxels), in a 25 mm cube: ``(table, side, height)``.

    The packing's axis is the cube's x-y middle; the rods are lifted 2 D above the
    cube's floor, so that every rod keeps at least a diameter from every face.
    """
    from xraypack.rodtable import RodTable, read_rod_table
    from xraypack.samples import SAMPLE_ALPHA16_LONG_RODS

    t = read_rod_table(SAMPLE_ALPHA16_LONG_RODS)
    s = LONG_D / float(np.median(t.diameters))
    c = t.centers * s + np.array([0.0, 0.0, 2 * LONG_D])
    half, a = 0.5 * t.lengths * s, 0.5 * t.diameters * s
    ext = half[:, None] * np.abs(t.axes) + a[:, None] * np.sqrt(1 - t.axes**2)
    lo, hi = c - ext, c + ext
    side = height = LONG_SIDE
    assert (np.abs(lo[:, :2]) < side / 2 - LONG_D).all() and (np.abs(hi[:, :2]) < side / 2 - LONG_D).all()
    assert lo[:, 2].min() >= LONG_D and hi[:, 2].max() <= height - LONG_D
    table = RodTable(centers=c, axes=t.axes, lengths=t.lengths * s, diameters=t.diameters * s, shape="cylinder",
                     container_radius=0.75 * side, container_height=height, source="synthetic")
    return table, side, height


def tiled_truth(table, tiles, tiles_z, side, height):
    """The block's rods shifted into every tile (x, y about the middle of the tiled volume)."""
    from xraypack.rodtable import RodTable

    shifts = [((i - (tiles - 1) / 2) * side, (j - (tiles - 1) / 2) * side, k * height)
              for k in range(tiles_z) for j in range(tiles) for i in range(tiles)]
    c = np.concatenate([table.centers + np.array(s) for s in shifts])
    k = len(shifts)
    return RodTable(centers=c, axes=np.tile(table.axes, (k, 1)), lengths=np.tile(table.lengths, k),
                    diameters=np.tile(table.diameters, k), shape="cylinder", container_radius=tiles * side,
                    container_height=tiles_z * height, source="synthetic")


def main():
    from test_segment_chunked import VS, scan, scene

    from xraypack.compare import match_rods
    from xraypack.rodtable import read_rod_table
    from xraypack.volume import write_volume

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", choices=("short", "long"), default="short",
                    help="short: alpha 4 rods, L 32 voxels; long: the alpha16_long packing, L 128 voxels")
    ap.add_argument("--tiles", type=int, help="blocks in x and in y (default 10 short, 4 long: 960, 800 voxels)")
    ap.add_argument("--tiles-z", type=int, help="blocks in z (default 12 short, 5 long: 960, 1000 voxels)")
    ap.add_argument("--chunk-size", type=int,
                    help="slab core, slices (default: 4 halos short, 250 long)")
    ap.add_argument("--hints", choices=("both", "diameter", "none"), default="both",
                    help="rod hints given to segment_volume (default both)")
    args = ap.parse_args()
    long = args.scene == "long"
    tiles = args.tiles or (4 if long else 10)
    tiles_z = args.tiles_z or (5 if long else 12)
    chunk = args.chunk_size or (250 if long else None)
    if long:
        table, side, height = long_block()
    else:
        side, height = 12.0, 10.0
        table = scene(160, side=side, height=height, seed=7)
    L, D = float(np.median(table.lengths)), float(np.median(table.diameters))
    block = np.clip(scan(table, side, height) // 16, 0, 255).astype(np.uint8)
    data = np.tile(block, (tiles_z, tiles, tiles))
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / "large.tif"
    t0 = time.perf_counter()
    write_volume(path, data, voxel_size=VS)
    shape, mvox = "x".join(map(str, data.shape)), data.size / 1e6
    del data
    print(f"{shape}: {mvox:.0f} Mvoxels written in {time.perf_counter() - t0:.0f} s", flush=True)
    code = CHILD.format(root=str(ROOT), path=str(path), L=L, D=D, chunk=chunk,
                        length=L if args.hints == "both" else None, diameter=None if args.hints == "none" else D)
    out = subprocess.run([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)   # stage lines on stderr
    if out.returncode:
        sys.exit(f"bench_segment_large: the segmentation failed (exit status {out.returncode})")
    r = json.loads(out.stdout.strip().splitlines()[-1])
    truth = tiled_truth(table, tiles, tiles_z, side, height)
    found = read_rod_table(str(path) + ".csv")   # no wall: x, y about the volume's middle, z from its bottom
    s = match_rods(truth, found).summary(VS)
    what = "jammed alpha16_long sample, " if long else ""
    row = {"scene": f"{tiles}x{tiles}x{tiles_z} tiles of {table.n} rods ({what}D {D / VS:.0f}, L {L / VS:.0f} voxels, "
                    "blur 1, CNR 5, uint8)", "shape": shape, "mvoxels": mvox, "rods_true": truth.n, "rods": r["rods"],
           "recall": s["recall"], "precision": s["precision"], "center_med_vox": s["center_median_vox"],
           "slabs": r["slabs"], "seconds": r["seconds"], "peak_rss_MiB": r["maxrss"] / 2**20}
    print(row, flush=True)
    path.unlink()
    Path(str(path) + ".csv").unlink()
    record("segment_large", FIGURES, [row])


if __name__ == "__main__":
    main()
