"""Grey-value phi against the truth: the bundled samples and rendered volumes over blur, CNR and cupping.

For each scene the true table is analysed (:func:`xraypack.analyse.analyse`)
and the grey-value phi is measured from the volume on the same bins
(:func:`xraypack.analyse.greyphi.grey_for_analysis`). Figures: the error of
phi_inf and of the whole container's phi, the median and largest error of
the phi(z) and phi(r) bins (L/10), the reported phi_inf error, and the
calibration's PSF width and reach.

    python benchmarks/bench_grey_phi.py                 # samples + 12 rendered volumes, 8 voxels per diameter
    python benchmarks/bench_grey_phi.py --vpd 16        # the rendered ones at 16 voxels per diameter
    python benchmarks/bench_grey_phi.py --no-samples --blur 1.5 --cnr 4

The rendered volumes are the alpha = 4 sample's true table with a 2 mm wall,
air 0.1 and uint8 grey values (noise clipped at 0, as in the samples).
Rows go to ``benchmarks/results/grey_phi.csv``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from results_csv import record  # noqa: E402

from xraypack.analyse import analyse  # noqa: E402
from xraypack.analyse.greyphi import ContainerFrame, grey_for_analysis, read_scan_for_table  # noqa: E402
from xraypack.errors import InputError  # noqa: E402
from xraypack.rodtable import read_rod_table  # noqa: E402
from xraypack.samples import SAMPLES  # noqa: E402
from xraypack.synth import default_grid, render_ct  # noqa: E402

FIGURES = ["vox_per_d", "blur", "cnr", "cupping", "dtype", "phi_inf_true", "phi_inf_grey", "err_phi_inf",
           "phi_inf_grey_err", "err_phi", "phi_z_median", "phi_z_max", "phi_r_median", "phi_r_max",
           "psf_sigma_vox", "reach_over_sigma", "seconds"]


def row(scene, a, data, frame, opts):
    t0 = time.perf_counter()
    try:
        g = grey_for_analysis(a, data, frame)
    except InputError as err:
        print(f"{scene}: {err}")
        return dict(scene=scene, **opts, phi_inf_true=a.phi_inf, notes=str(err)[:120])
    sec = time.perf_counter() - t0
    dz = np.abs(g.profiles["phi_z"].value - a.profiles["phi_z"].value)
    dr = np.abs(g.profiles["phi_r"].value - a.profiles["phi_r"].value)
    out = dict(scene=scene, **opts, phi_inf_true=a.phi_inf, phi_inf_grey=g.phi_inf,
               err_phi_inf=g.phi_inf - a.phi_inf, phi_inf_grey_err=g.phi_inf_err, err_phi=g.phi - a.phi,
               phi_z_median=np.nanmedian(dz), phi_z_max=np.nanmax(dz), phi_r_median=np.nanmedian(dr),
               phi_r_max=np.nanmax(dr), psf_sigma_vox=g.levels.sigma / min(frame.voxel_size),
               reach_over_sigma=g.levels.reach_factor, seconds=sec)
    print(f"{scene:<16} {opts}  phi_inf {a.phi_inf:.4f} grey {g.phi_inf:.4f} ({out['err_phi_inf']:+.4f} "
          f"+- {g.phi_inf_err:.4f})  phi {out['err_phi']:+.4f}  bins z {out['phi_z_median']:.4f}/"
          f"{out['phi_z_max']:.3f} r {out['phi_r_median']:.4f}/{out['phi_r_max']:.3f}  {sec:.1f} s", flush=True)
    return out


def samples():
    rows = []
    for name, s in SAMPLES.items():
        t = read_rod_table(s.rods)
        a = analyse(t, n_boot=0)
        render = dict(kv.split("=") for kv in str(t.meta.get("render", "")).split())
        vpd = float(np.median(t.diameters)) / float(t.meta["voxel_size"])
        opts = dict(vox_per_d=vpd, blur=float(render.get("blur", 0)), cnr=float(render.get("cnr", 0)),
                    cupping=float(render.get("cupping", 0)), dtype=render.get("dtype", ""))
        rows.append(row(f"sample {name}", a, *read_scan_for_table(t, s.volume), opts))
    return rows


def rendered(vpd, blurs, cnrs, cuppings, seed):
    t = read_rod_table(SAMPLES["alpha4"].rods)
    a = analyse(t, n_boot=0)
    vs = float(np.median(t.diameters)) / vpd
    grid = default_grid(t, vs, wall=2.0)
    frame = ContainerFrame((vs,) * 3, grid.origin, t.container_radius, t.container_height)
    rows = []
    for blur in blurs:
        for cnr in cnrs:
            for cup in cuppings:
                vol = render_ct(t, voxel_size=vs, wall=2.0, blur=blur, cnr=cnr, air=0.1, cupping=cup,
                                dtype="uint8", seed=seed)
                opts = dict(vox_per_d=vpd, blur=blur, cnr=cnr, cupping=cup, dtype="uint8")
                rows.append(row("rendered alpha4", a, np.asarray(vol.data), frame, opts))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vpd", type=float, default=8.0, help="voxels per rod diameter of the rendered volumes")
    ap.add_argument("--blur", type=float, nargs="+", default=[0.5, 1.5, 2.5], help="PSF sigmas, voxels")
    ap.add_argument("--cnr", type=float, nargs="+", default=[2.0, 8.0])
    ap.add_argument("--cupping", type=float, nargs="+", default=[0.0, 0.15])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-samples", action="store_true")
    ap.add_argument("--dry-run", action="store_true", help="print, do not record")
    args = ap.parse_args(argv)
    rows = [] if args.no_samples else samples()
    rows += rendered(args.vpd, args.blur, args.cnr, args.cupping, args.seed)
    if not args.dry_run:
        record("grey_phi", FIGURES, rows)


if __name__ == "__main__":
    main()
