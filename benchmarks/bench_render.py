"""Benchmark: off-screen rendering time and memory for 500, 5000 and 50000 rods.

Each case runs in a fresh subprocess so that its peak memory (max RSS above the
process after imports) is its own. Prints a Markdown table; saves the 5000-rod
image to ``benchmarks/out/render_5000.png``. Every case is also appended to
``benchmarks/results/render.csv`` (``results_csv.py``).

Run: ``nice -n 10 python benchmarks/bench_render.py [--quick]``
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "out"
sys.path.insert(0, str(ROOT / "benchmarks"))

from results_csv import record  # noqa: E402

#: The figures of results/render.csv.
FIGURES = ["rods", "shape", "points_around", "msaa", "one_actor_per_rod", "cells", "mesh_s", "build_s",
           "first_frame_s", "next_frame_s", "peak_MB"]


def _table(n: int, shape: str):
    import numpy as np

    from xraypack.rodtable import RodTable

    rng = np.random.default_rng(1)
    # Rods of 10 x 1 mm at a packing fraction ~0.3 in a cylinder with H = 2R.
    vol = n * np.pi * 0.25 * 10 / 0.3
    r = (vol / (2 * np.pi)) ** (1 / 3)
    rr, t = r * np.sqrt(rng.random(n)), rng.random(n) * 2 * np.pi
    c = np.column_stack([rr * np.cos(t), rr * np.sin(t), rng.random(n) * 2 * r])
    return RodTable(centers=c, axes=rng.normal(size=(n, 3)), lengths=np.full(n, 10.0),
                    diameters=np.full(n, 1.0), shape=shape, container_radius=r, container_height=2 * r,
                    source="synthetic")


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def case(n: int, shape: str, msaa: int, actors: bool, size: int, res: int) -> dict:
    from xraypack import render

    table = _table(n, shape)
    base = _rss_mb()
    t0 = time.perf_counter()
    if actors:  # the slow way, for comparison: one actor per rod
        import pyvista as pv

        plotter = render._new_plotter(True, (size, size))
        for i in range(n):
            plotter.add_mesh(pv.Cylinder(center=table.centers[i], direction=table.axes[i], radius=0.5,
                                         height=table.lengths[i], resolution=16), color="tan")
        render.set_camera(plotter, render._scene_bounds(table), "oblique")
        mesh_s = float("nan")
    else:
        mesh = render.rods_mesh(table, resolution=res)
        mesh_s = time.perf_counter() - t0
        n_cells = mesh.n_cells
        del mesh
        t0 = time.perf_counter()
        plotter = render.plot_rods(table, window_size=(size, size), resolution=res)
    build_s = time.perf_counter() - t0
    plotter.ren_win.SetMultiSamples(msaa)
    t1 = time.perf_counter()
    img = plotter.screenshot(None, return_img=True)
    first_s = time.perf_counter() - t1
    plotter.camera.Azimuth(30)
    t2 = time.perf_counter()
    plotter.render()
    plotter.screenshot(None, return_img=True)
    frame_s = time.perf_counter() - t2
    if n == 5000 and not actors and msaa == 0:
        from PIL import Image

        OUT.mkdir(parents=True, exist_ok=True)
        Image.fromarray(img).save(OUT / f"render_{n}_{shape}.png")
    plotter.close()
    return dict(n=n, shape=shape, res=res, msaa=msaa, actors=actors, mesh_s=mesh_s, build_s=build_s, first_s=first_s,
                frame_s=frame_s, peak_mb=_rss_mb() - base, cells=None if actors else n_cells)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--case", help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true", help="500 and 5000 rods only")
    args = ap.parse_args()
    if args.case:
        print(json.dumps(case(**json.loads(args.case))))
        return
    cases = []
    for n in (500, 5000) if args.quick else (500, 5000, 50000):
        for shape in ("cylinder", "spherocylinder"):
            cases.append(dict(n=n, shape=shape, msaa=0, actors=False, size=800, res=16))
    if not args.quick:
        cases += [dict(n=50000, shape=s, msaa=0, actors=False, size=800, res=8) for s in ("cylinder", "spherocylinder")]
    cases.append(dict(n=5000, shape="cylinder", msaa=8, actors=False, size=800, res=16))
    cases.append(dict(n=500, shape="cylinder", msaa=0, actors=True, size=800, res=16))
    if not args.quick:
        cases.append(dict(n=5000, shape="cylinder", msaa=0, actors=True, size=800, res=16))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    print("| rods | shape | points around | MSAA | one actor per rod | cells | mesh (s) | build (s) | first frame (s) "
          "| next frame (s) | peak memory (MB) |")
    print("| ---: | --- | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for c in cases:
        proc = subprocess.run([sys.executable, __file__, "--case", json.dumps(c)], env=env, capture_output=True,
                              text=True, timeout=900)
        if proc.returncode:
            print(f"| {c['n']} | {c['shape']} | failed: {proc.stderr.strip().splitlines()[-1:]} |")
            continue
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        mesh = "-" if r["mesh_s"] != r["mesh_s"] else f"{r['mesh_s']:.3f}"
        print(f"| {r['n']} | {r['shape']} | {r['res']} | {r['msaa']} | {'yes' if r['actors'] else 'no'} | "
              f"{r['cells'] or '-'} | {mesh} | {r['build_s']:.3f} | {r['first_s']:.2f} | {r['frame_s']:.2f} "
              f"| {r['peak_mb']:.0f} |", flush=True)
        record("render", FIGURES, [dict(
            scene=f"{r['n']} random rods 10 x 1 mm, phi ~0.3, cylinder H = 2R; off screen {c['size']} x {c['size']}",
            rods=r["n"], shape=r["shape"], points_around=r["res"], msaa=r["msaa"], one_actor_per_rod=r["actors"],
            cells=r["cells"], mesh_s=None if r["mesh_s"] != r["mesh_s"] else r["mesh_s"], build_s=r["build_s"],
            first_frame_s=r["first_s"], next_frame_s=r["frame_s"], peak_MB=r["peak_mb"])], quiet=True)


if __name__ == "__main__":
    main()
