"""Renderer benchmark: accuracy, run time and peak memory.

Run from the repository root (``nice -n 10 python benchmarks/bench_synth.py``;
``--quick`` skips the paper-size volume). Prints markdown tables and saves
``benchmarks/out/synth_scaling.png``.

Tables:
1. accuracy of a single rod's rendered volume against pi a^2 L (and the
   spherocylinder's) over 40 random orientations, by voxels per diameter and
   sub-voxels per edge;
2. run time and peak memory of ``render_ct`` against volume size at a fixed
   rod count, up to the paper's large container at 0.2 mm (about 630 x 630 x
   370 voxels) with a wall, blur and noise;
3. run time against the rod count at a fixed volume.

Peak memory is the largest traced Python allocation (tracemalloc: numpy arrays
included) during the call, next to the size of the output array.

Every row is also appended to ``benchmarks/results/synth_accuracy.csv``
(tables 1 and the per-voxel check) or ``synth_speed.csv`` (tables 2, 3), see
``results_csv.py``.
"""

from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from xraypack.rodtable import RodTable  # noqa: E402
from xraypack.synth import render_ct, render_volume  # noqa: E402
from xraypack.synth.rasterise import check_supersample  # noqa: E402

OUT = ROOT / "benchmarks" / "out"
sys.path.insert(0, str(ROOT / "benchmarks"))

from results_csv import record  # noqa: E402

#: The figures of results/synth_accuracy.csv (test: rod_volume or voxel_fraction).
ACCURACY = ["test", "shape", "vox_per_D", "subvoxels", "mean_error", "max_abs_error", "rms_error"]
#: The figures of results/synth_speed.csv.
SPEED = ["rods", "voxel_mm", "volume_shape", "mvoxels", "subvoxels", "wall_s", "cpu_s", "cpu_ms_per_rod",
         "peak_MB", "output_MB", "peak_over_output"]
SCENE = "random rods (overlaps allowed), alpha 8, D 3.2 mm, container R 63 mm H 74 mm; wall 3 mm, blur 1, CNR 5, uint16"

#: The paper's rods and large container (mm).
D, ALPHA, R_LARGE, H = 3.2, 8.0, 63.0, 74.0


def random_rods(n, radius=R_LARGE, height=H, seed=0):
    """n rods of the paper's size, uniformly inside the container (overlaps allowed: timing only)."""
    rng = np.random.default_rng(seed)
    length, a = ALPHA * D, D / 2
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[u[:, 2] < 0] *= -1
    half = 0.5 * length
    reach_xy = half * np.hypot(u[:, 0], u[:, 1]) + a
    reach_z = half * u[:, 2] + a
    r = (radius - reach_xy) * np.sqrt(rng.random(n))
    ang = rng.uniform(0, 2 * np.pi, n)
    z = reach_z + (height - 2 * reach_z) * rng.random(n)
    c = np.column_stack([r * np.cos(ang), r * np.sin(ang), z])
    return RodTable(centers=c, axes=u, lengths=np.full(n, length), diameters=np.full(n, D),
                    shape="cylinder", container_radius=radius, container_height=height, source="synthetic")


def measure(fn):
    """(result, wall seconds, CPU seconds of all threads, peak traced bytes)."""
    tracemalloc.start()
    t0, c0 = time.perf_counter(), time.process_time()
    res = fn()
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return res, dt, cpu, peak


def accuracy_table():
    rng = np.random.default_rng(1)
    axes = rng.normal(size=(40, 3))
    print("\n### Single-rod volume error (40 random orientations)\n")
    print("| shape | voxels per diameter | sub-voxels per edge | mean error | max abs error |")
    print("| --- | --- | --- | --- | --- |")
    for shape in ("cylinder", "spherocylinder"):
        for vpd in (3, 4, 6, 8, 12):
            for m in (1, 2, 4):
                errs = []
                for u in axes:
                    t = RodTable(centers=[rng.uniform(-0.5, 0.5, 3) + [0, 0, 6]], axes=[u], lengths=[8.0],
                                 diameters=[1.0], shape=shape, container_radius=5, container_height=12,
                                 source="synthetic")
                    vs = 1.0 / vpd
                    got = render_volume(t, voxel_size=vs, supersample=m).data.sum(dtype=np.float64) * vs**3
                    errs.append(got / t.volumes()[0] - 1)
                errs = np.array(errs)
                print(f"| {shape} | {vpd} | {m} | {errs.mean():+.2e} | {np.abs(errs).max():.2e} |")
                record("synth_accuracy", ACCURACY, [dict(
                    scene="one rod, L = 8 D, volume against the exact one, 40 random orientations",
                    test="rod_volume", shape=shape, vox_per_D=vpd, subvoxels=m, mean_error=float(errs.mean()),
                    max_abs_error=float(np.abs(errs).max()))], quiet=True)


def voxel_accuracy():
    """Per-voxel fraction against brute-force point sampling (40^3 points) in surface voxels."""
    from xraypack.synth import default_grid

    rng = np.random.default_rng(2)
    print("\n### Per-voxel fraction error in voxels cut by the surface (300 voxels, 6 voxels per "
          "diameter, reference 40^3 points per voxel, itself good to about 1e-3)\n")
    print("| shape | sub-voxels per edge | max abs error | rms error |")
    print("| --- | --- | --- | --- |")
    n = 40
    off = (np.arange(n) + 0.5) / n - 0.5
    grid_off = np.stack(np.meshgrid(off, off, off, indexing="ij"), -1).reshape(-1, 3)[:, ::-1]
    u = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
    c = np.array([0.05, 0.1, 5.0])
    for shape in ("cylinder", "spherocylinder"):
        t = RodTable(centers=[c], axes=[u], lengths=[4.0], diameters=[1.0], shape=shape, container_radius=3,
                     container_height=10, source="synthetic")
        h = t.segment_half_lengths()[0]
        vs = 1 / 6
        g = default_grid(t, vs)
        for m in (1, 2, 4):
            vol = render_volume(t, voxel_size=vs, supersample=m).data
            idx = np.argwhere((vol > 0) & (vol < 1))
            sel = idx[rng.choice(len(idx), 300, replace=False)]
            errs = []
            for k, j, i in sel:
                pts = g.to_mm([k, j, i]) + grid_off * vs - c
                tt = pts @ u
                if shape == "cylinder":
                    r = np.linalg.norm(pts - tt[:, None] * u, axis=1)
                    inside = (r < 0.5) & (np.abs(tt) < h)
                else:
                    tc = np.clip(tt, -h, h)
                    inside = np.linalg.norm(pts - tc[:, None] * u, axis=1) < 0.5
                errs.append(vol[k, j, i] - inside.mean())
            errs = np.array(errs)
            print(f"| {shape} | {m} | {np.abs(errs).max():.4f} | {np.sqrt(np.mean(errs**2)):.4f} |")
            record("synth_accuracy", ACCURACY, [dict(
                scene="one rod, L = 4 D, fraction of 300 surface voxels against 40^3 points each",
                test="voxel_fraction", shape=shape, vox_per_D=6, subvoxels=m, mean_error=float(errs.mean()),
                max_abs_error=float(np.abs(errs).max()), rms_error=float(np.sqrt(np.mean(errs**2))))],
                quiet=True)


def size_table(quick):
    table = random_rods(2000)
    print(f"\n### render_ct against volume size ({table.n} rods, alpha 8, D = 3.2 mm, large container "
          "2R = 126 mm, H = 74 mm; wall 3 mm, blur 1 voxel, CNR 5, uint16)\n")
    print("| voxel (mm) | shape (z, y, x) | voxels | sub-voxels | wall time (s) | CPU time (s) | peak traced memory (MB) | output (MB) | peak / output |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    rows = []
    for vs in ((0.8, 0.4) if quick else (0.8, 0.4, 0.2)):
        vol, dt, cpu, peak = measure(lambda: render_ct(table, voxel_size=vs, wall=3.0, blur=1.0, cnr=5.0,
                                                       air=0.15, seed=1))
        out_mb = vol.data.nbytes / 1e6
        m = check_supersample(None, table, vs)
        print(f"| {vs} | {vol.shape} | {vol.data.size / 1e6:.1f} M | {m} | {dt:.1f} | {cpu:.1f} | "
              f"{peak / 1e6:.0f} | {out_mb:.0f} | {peak / 1e6 / out_mb:.2f} |")
        rows.append((vol.data.size, dt))
        record("synth_speed", SPEED, [dict(
            scene=SCENE, rods=table.n, voxel_mm=vs, volume_shape="x".join(map(str, vol.shape)),
            mvoxels=vol.data.size / 1e6, subvoxels=m, wall_s=dt, cpu_s=cpu, cpu_ms_per_rod=1000 * cpu / table.n,
            peak_MB=peak / 1e6, output_MB=out_mb, peak_over_output=peak / 1e6 / out_mb)])
        del vol
    return rows


def rods_table():
    print("\n### render_ct against rod count (voxel 0.4 mm, the same container and options)\n")
    print("| rods | wall time (s) | CPU time (s) | CPU time per rod (ms) |")
    print("| --- | --- | --- | --- |")
    rows = []
    for n in (250, 500, 1000, 2000):
        table = random_rods(n, seed=n)
        vol, dt, cpu, peak = measure(lambda: render_ct(table, voxel_size=0.4, wall=3.0, blur=1.0, cnr=5.0, seed=1))
        print(f"| {n} | {dt:.2f} | {cpu:.2f} | {1000 * cpu / n:.2f} |")
        record("synth_speed", SPEED, [dict(
            scene=f"{SCENE}; rod-count sweep (seed = rods)", rods=n, voxel_mm=0.4, volume_shape="x".join(map(str, vol.shape)),
            mvoxels=vol.data.size / 1e6, subvoxels=check_supersample(None, table, 0.4), wall_s=dt, cpu_s=cpu,
            cpu_ms_per_rod=1000 * cpu / n, peak_MB=peak / 1e6, output_MB=vol.data.nbytes / 1e6,
            peak_over_output=peak / vol.data.nbytes)])
        del vol
        rows.append((n, dt))
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the 0.2 mm volume")
    args = ap.parse_args()
    # compile once outside the timings
    render_ct(random_rods(5), voxel_size=2.0, blur=1.0, noise=0.1, wall=3.0, seed=0)
    accuracy_table()
    voxel_accuracy()
    sizes = size_table(args.quick)
    rods = rods_table()
    OUT.mkdir(parents=True, exist_ok=True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    ax[0].loglog([s for s, _ in sizes], [t for _, t in sizes], "o-")
    ax[0].set_xlabel("voxels")
    ax[0].set_ylabel("render_ct time (s)")
    ax[1].plot([n for n, _ in rods], [t for _, t in rods], "o-")
    ax[1].set_xlabel("rods")
    ax[1].set_ylabel("time at 0.4 mm (s)")
    fig.tight_layout()
    fig.savefig(OUT / "synth_scaling.png", dpi=100)
    print(f"\nplot: {OUT / 'synth_scaling.png'}")


if __name__ == "__main__":
    main()
