"""The container frame against the truth: inner radius, floor, axis tilt and the rods' frame.

The bundled sample alpha4 (196 rods, D = 3.2 mm) is rendered as a CT-like
volume (``xraypack.synth.render_ct``: an acrylic wall and floor, cupping, air
0.1, uint8) at one setting away from a base scene at a time: 8 and 16 voxels
per diameter, PSF width 0.5 to 2 voxels, CNR 3 to 8, cupping 0 to 0.15, a
thin wall (2.5 voxels), and the container tilted by 3 degrees (the volume
turned with ``scipy.ndimage.affine_transform``; the truth is the untilted
table). Each volume goes through the segmentation's global measurements
(container, thresholds, the PSF fit, the surface fits: what
``segment_volume`` does before the slabs), so the PSF width is the fitted
one, not the rendering's:

- ``wall_vox``, ``floor_vox``: found inner radius and floor height minus the
  truth, voxels;
- ``center_vox``: the axis' distance from the truth at the floor, voxels;
- ``tilt_deg``, ``tilt_err_deg``: the axis tilt found and its standard
  error (``tilt_true_deg`` the truth);
- ``wall_res_vox``, ``floor_res_vox``: the fits' residuals (scatter of the
  sector fits about the cylinder and the plane), voxels;
- ``blur_fit``: the fitted PSF width; ``seconds``: the container stage.

    nice -n 10 python benchmarks/bench_container.py [--quick]

Appends the rows to ``benchmarks/results/container.csv``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]

from results_csv import record  # noqa: E402

FIGURES = ["vox_per_D", "blur", "cnr", "cupping", "wall_mm", "tilt_true_deg", "wall_found", "floor_found",
           "wall_vox", "floor_vox", "center_vox", "tilt_deg", "tilt_err_deg", "wall_res_vox", "floor_res_vox",
           "blur_fit", "seconds"]

BASE = dict(vpd=8.0, blur=0.8, cnr=5.0, cupping=0.15, wall=3.0, tilt=0.0)


def cases(quick: bool):
    """One setting away from the base at a time."""
    steps = [("blur", [0.5, 1.5, 2.0]), ("cnr", [3.0, 8.0]), ("cupping", [0.0]), ("wall", [1.0]),
             ("tilt", [3.0]), ("vpd", [16.0])]
    if quick:
        steps = [("wall", [1.0]), ("tilt", [3.0])]
    out = [dict(BASE)]
    for key, values in steps:
        out += [{**BASE, key: v} for v in values]
    if not quick:
        out.append({**BASE, "vpd": 16.0, "blur": 2.0, "cnr": 3.0})
    return out


def _turn(data, deg, cval):
    """`data` turned by `deg` about the x axis through its centre (trilinear)."""
    a = math.radians(deg)
    rot = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
    c = (np.array(data.shape) - 1) / 2.0
    return ndimage.affine_transform(data, rot.T, offset=c - rot.T @ c, order=1, cval=cval), rot, c


def measure(data, vs):
    """The segmentation's global measurements of `data`: its container and report."""
    from xraypack.segment.clock import clock_for_call
    from xraypack.segment.pipeline import _ScanRun

    opts = dict(rod_diameter=None, rod_length=None, top_cut=None, container_radius=None, container_center=None,
                shape="cylinder", threshold="midpoint", denoise="auto", nominal=False)
    slab = dict(chunk_size=None, overlap=None, workers=None, scheduler=None, labels=None)
    run = _ScanRun(data, vs, opts, slab, clock_for_call(None, {}))
    try:
        run.measure()
    finally:
        run.close()
    return run.cont, run.report, run.clock.timings.get("container", math.nan)


def run_case(c):
    from xraypack.rodtable import read_rod_table
    from xraypack.samples import DATA
    from xraypack.synth.ct import render_ct
    from xraypack.synth.grid import default_grid

    truth = read_rod_table(DATA / "alpha4.csv")
    vs = float(np.median(truth.diameters)) / c["vpd"]
    dtype = "float32" if c["tilt"] else "uint8"
    vol = render_ct(truth, voxel_size=vs, wall=c["wall"], cupping=c["cupping"], blur=c["blur"], cnr=c["cnr"],
                    air=0.1, dtype=dtype, seed=1)
    data = np.asarray(vol.data)
    origin = np.array(default_grid(truth, vs, wall=c["wall"]).origin)  # (z0, y0, x0): the volume's corner
    true_o = -origin  # the frame's origin, mm from the volume's corner (z, y, x)
    true_u = np.array([1.0, 0.0, 0.0])
    if c["tilt"]:
        pad = int(math.ceil(data.shape[0] * math.tan(math.radians(c["tilt"])))) + 2
        data = np.pad(data, ((0, 0), (pad, pad), (pad, pad)), constant_values=0.1)
        true_o = true_o + np.array([0.0, pad * vs, pad * vs])
        data, rot, cen = _turn(data, c["tilt"], 0.1)
        cut = int(math.ceil(0.5 * data.shape[1] * math.tan(math.radians(c["tilt"])))) + 1
        data = np.ascontiguousarray(data[:-cut])  # the top slices lose part of the wall to the turn
        # a point p (voxel index) of the upright volume is at rot (p - c) + c after the turn
        true_o = (rot @ (true_o / vs - 0.5 - cen) + cen + 0.5) * vs
        true_u = rot @ true_u
    t0 = time.perf_counter()
    cont, report, t_cont = measure(data, vs)
    dt = time.perf_counter() - t0
    o = cont.origin
    # the found origin against the true axis: the distance across it, and the height along it
    w = o - true_o
    along = float(w @ true_u)
    across = float(np.linalg.norm(w - along * true_u))
    f = cont.fits
    return {"vox_per_D": c["vpd"], "blur": c["blur"], "cnr": c["cnr"], "cupping": c["cupping"], "wall_mm": c["wall"],
            "tilt_true_deg": c["tilt"], "wall_found": int(cont.wall_found), "floor_found": int(cont.floor_found),
            "wall_vox": (cont.radius - truth.container_radius) / vs, "floor_vox": along / vs,
            "center_vox": across / vs, "tilt_deg": cont.tilt, "tilt_err_deg": f.get("axis_tilt_err_deg", math.nan),
            "wall_res_vox": f.get("wall_fit_residual", math.nan) / vs,
            "floor_res_vox": f.get("floor_fit_residual", math.nan) / vs,
            "blur_fit": report.get("blur", {}).get("sigma", math.nan), "seconds": t_cont if t_cont == t_cont else dt}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two cases only")
    args = ap.parse_args(argv)
    rows = []
    print(f"{'vpD':>4s} {'blur':>4s} {'cnr':>4s} {'cup':>4s} {'wall':>4s} {'tilt':>4s} {'wall_vox':>8s} "
          f"{'floor_vox':>9s} {'ctr_vox':>7s} {'tilt':>6s} {'+-':>5s} {'blur_fit':>8s} {'s':>5s}")
    for c in cases(args.quick):
        r = run_case(c)
        rows.append(r)
        print(f"{r['vox_per_D']:4.0f} {r['blur']:4.1f} {r['cnr']:4.0f} {r['cupping']:4.2f} {r['wall_mm']:4.1f} "
              f"{r['tilt_true_deg']:4.1f} {r['wall_vox']:+8.3f} {r['floor_vox']:+9.3f} {r['center_vox']:7.3f} "
              f"{r['tilt_deg']:6.3f} {r['tilt_err_deg']:5.3f} {r['blur_fit']:8.2f} {r['seconds']:5.1f}", flush=True)
    record("container", FIGURES, [{**r, "scene": f"alpha4 vpD {r['vox_per_D']:g} blur {r['blur']:g} cnr "
                                   f"{r['cnr']:g} cupping {r['cupping']:g} wall {r['wall_mm']:g} mm tilt "
                                   f"{r['tilt_true_deg']:g}"} for r in rows])


if __name__ == "__main__":
    main()
