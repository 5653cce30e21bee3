"""Time of the marker repair against the rod count and the rod length.

The repair pairs every short rod core with the cores within 0.75 L of it and
tests each pair's union against the rod model; the pairs come from a k-d tree
and are tested in batches, so the time should grow with the cores (and the
neighbours each has within 0.75 L), not with their square. The scene: rods of
diameter 8 voxels and length L voxels on a regular lattice, each rod's core
broken into three collinear pieces (as noise breaks them), in a box that
grows with the rod count; :func:`xraypack.segment.repair.repair_markers` must
merge the pieces back into one marker per rod.

    nice -n 10 python benchmarks/bench_segment_scaling.py [--quick]

Prints a table and appends every run to ``benchmarks/results/segment_scaling.csv``.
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

FIGURES = ["rods", "rod_length_vox", "cores", "mvoxels", "markers", "merged", "repair_s", "us_per_core"]

A = 4.0          # rod radius, voxels
GAP = 2          # voxels cut out of each core between its pieces


def scene(rods: int, length: int, seed: int = 0):
    """Markers (three pieces per rod), the distance map and the rod count of a lattice of broken rods."""
    from xraypack.segment.markers import CORE_LEVEL

    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(rods)))
    pitch = int(2 * A + 4)
    layers = int(np.ceil(rods / side**2))
    shape = (layers * (length + 6), side * pitch, side * pitch)
    dist = np.zeros(shape, np.float32)
    markers = np.zeros(shape, np.int32)
    yy, xx = np.mgrid[:pitch, :pitch] - (pitch - 1) / 2.0
    disk = A - np.hypot(yy, xx)
    core = disk > CORE_LEVEL * A
    label, made = 0, 0
    for k in range(layers):
        z0 = k * (length + 6) + 3
        for j in range(side):
            for i in range(side):
                if made == rods:
                    break
                made += 1
                box = (slice(z0, z0 + length), slice(j * pitch, (j + 1) * pitch), slice(i * pitch, (i + 1) * pitch))
                dist[box] = np.maximum(disk, 0.0)[None]
                cuts = np.sort(rng.integers(length // 5, 4 * length // 5, size=2))
                cuts[1] = max(cuts[1], cuts[0] + 2 * GAP + 2)
                edges = [int(CORE_LEVEL * A), int(cuts[0]), int(cuts[1]), length - int(CORE_LEVEL * A)]
                for p in range(3):
                    label += 1
                    lo, hi = edges[p] + (GAP if p else 0), edges[p + 1]
                    sub = markers[box][lo:hi]
                    sub[:, core] = label
    return markers, label, dist, made


def run(rods, length):
    from xraypack.segment.repair import RodModel, repair_markers

    markers, n, dist, made = scene(rods, length)
    model = RodModel(radius=A, length=float(length), voxel=1.0)
    t0 = time.perf_counter()
    _, m, rep = repair_markers(markers, n, dist, model, spacing=(1.0, 1.0, 1.0))
    dt = time.perf_counter() - t0
    return {"rods": made, "rod_length_vox": length, "cores": n, "mvoxels": markers.size / 1e6, "markers": m,
            "merged": rep.merged, "repair_s": dt, "us_per_core": 1e6 * dt / n}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the two smallest rod counts only")
    args = ap.parse_args()
    counts = {32: (250, 1000, 4000, 8000), 150: (250, 1000, 2000)}   # at most about 50 M voxels
    for length in (32, 150):
        for rods in counts[length][:2] if args.quick else counts[length]:
            r = run(rods, length)
            print(f"L {length:4d} vox  rods {r['rods']:6d}  cores {r['cores']:6d}  {r['mvoxels']:7.1f} Mvox  "
                  f"markers {r['markers']:6d}  merged {r['merged']:6d}  repair {r['repair_s']:7.2f} s  "
                  f"{r['us_per_core']:6.1f} us/core", flush=True)
            record("segment_scaling", FIGURES, [r], scene="lattice of rods D 8 vox, cores in 3 pieces",
                   options=" ".join(sys.argv[1:]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
