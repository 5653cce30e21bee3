"""What the voxels allow: the Cramer-Rao bound of the rods' contrast, diameter and phi_inf for a scene.

The rod-table phi is each rod's material (its calibrated grey values summed)
over the rods' contrast, so phi_inf is known no better than that contrast.
At a blur of half a rod's radius no voxel is pure rod, and the contrast, the
diameter and the PSF width trade off on the same voxels. The bound: a long
rod along z (the synth renderer, no noise) differentiated by finite steps
in its diameter, its rod level and the PSF width, over the voxels within
its radius and 3 PSF widths of its axis, with the renderer's Gaussian noise
(``(rod - air) / CNR``) per voxel; the Fisher information of one voxel
slice times the slices of all the scene's rods (``n L / voxel``), all rods
sharing one diameter, contrast and width, the air level known.

It is a lower bound on the error of any unbiased estimate from the scan:
the neighbours' overlapping blur, the air clipped at 0 in a uint8 scan and
the rods' own errors (centres, axes, lengths) only add to it. Figures:

- ``sd_contrast_pct``: the contrast's standard deviation, per cent;
- ``sd_diameter_pct``: the common diameter's;
- ``sd_sigma_vox``: the PSF width's, voxels;
- ``sd_phi_inf``: ``phi_inf * sd_contrast``, the rod-table phi_inf's from
  the contrast alone (``phi_inf`` of the true table);
- ``sd_contrast_sigma_known_pct``: the contrast's with the width known.

    python benchmarks/bench_phi_bound.py

Appends the rows to ``benchmarks/results/phi_bound.csv``; the scenes are
those of ``bench_phi_accuracy.py`` (its alpha8_narrow sample: 232 rods,
L 25.6 mm, D 3.2 mm; air at 0.1 of the rod level).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]

from results_csv import record  # noqa: E402

FIGURES = ["vox_per_D", "blur", "cnr", "rods", "phi_inf_true", "sd_contrast_pct", "sd_diameter_pct", "sd_sigma_vox",
           "sd_phi_inf", "sd_contrast_sigma_known_pct"]

#: (voxels per D, blur in voxels, CNR): the base (8, 0.8, 5) and one setting away from it at a time.
SCENES = [(8, 0.8, 5), (16, 0.8, 5), (5, 0.8, 5), (8, 0.5, 5), (8, 1.5, 5), (8, 2.0, 5), (8, 2.5, 5), (8, 0.8, 2),
          (8, 0.8, 3), (8, 0.8, 8)]
AIR = 0.1
#: Relative finite steps of the diameter, the rod level and the width.
STEP = 1e-3


def _rod_image(vpd: float, blur: float, *, side: int, diameter: float = 1.0, rod: float = 1.0) -> np.ndarray:
    """A slice across one noise-free rod of diameter `diameter` along z, half way along it (float64), voxel 1/vpd."""
    from xraypack.rodtable import RodTable
    from xraypack.synth.ct import render_ct

    vs = 1.0 / vpd
    nz = 40   # the middle slice 19 voxels from the rod's ends, beyond the blur's reach
    table = RodTable(centers=[[0.0, 0.0, 0.5 * nz * vs]], axes=[[0.0, 0.0, 1.0]], lengths=[(nz - 2) * vs],
                     diameters=[diameter], shape="cylinder", container_radius=100.0, container_height=100.0,
                     source="synthetic")
    origin = (0.0, -0.5 * side * vs + 0.013 * vs, -0.5 * side * vs + 0.029 * vs)   # the axis off the voxel grid
    vol = render_ct(table, voxel_size=vs, shape=(nz, side, side), origin=origin, blur=blur, air=AIR, rod_level=rod,
                    dtype="float32").data.astype(np.float64)
    return vol[nz // 2]


def bound(vpd: float, blur: float, cnr: float, *, slices: float) -> dict:
    """Standard deviations of the contrast, diameter and width fitted to `slices` voxel slices of rod."""
    vs = 1.0 / vpd
    side = int(np.ceil((1.0 + 8.0 * max(blur, 0.5) * vs) / vs)) + 4
    base = _rod_image(vpd, blur, side=side)
    y, x = (np.mgrid[0:side, 0:side] + 0.5 - 0.5 * side) * vs
    near = np.hypot(y - 0.013 * vs, x - 0.029 * vs) < 0.5 + 3.0 * blur * vs
    d_diameter = (_rod_image(vpd, blur, side=side, diameter=1.0 + STEP) - base) / STEP
    d_rod = (_rod_image(vpd, blur, side=side, rod=1.0 + STEP) - base) / STEP
    d_sigma = (_rod_image(vpd, blur * (1 + STEP), side=side)
               - _rod_image(vpd, blur * (1 - STEP), side=side)) / (2 * STEP * blur)
    J = np.stack([d_diameter[near], d_rod[near], d_sigma[near]], axis=1)
    noise = (1.0 - AIR) / cnr
    fisher = J.T @ J / noise ** 2 * slices
    cov = np.linalg.inv(fisher)
    contrast = 1.0 - AIR   # d(grey)/d(rod level) is d/d(contrast) with the air fixed
    known = np.linalg.inv(fisher[:2, :2])
    return {"sd_diameter": float(np.sqrt(cov[0, 0])), "sd_contrast": float(np.sqrt(cov[1, 1])) / contrast,
            "sd_sigma_vox": float(np.sqrt(cov[2, 2])), "sd_contrast_known": float(np.sqrt(known[1, 1])) / contrast}


def main(argv=None):
    from xraypack.analyse.analysis import analyse
    from xraypack.rodtable import read_rod_table
    from xraypack.samples import DATA

    truth = read_rod_table(DATA / "alpha8_narrow.csv")
    phi = float(analyse(truth, n_boot=0).phi_inf)
    d = float(np.median(truth.diameters))
    rows = []
    print(f"{'vpD':>4s} {'blur':>4s} {'cnr':>4s} {'sd c %':>7s} {'sd D %':>7s} {'sd sig':>7s} {'sd phi':>7s} "
          f"{'sd c % (sig known)':>18s}")
    for vpd, blur, cnr in SCENES:
        slices = truth.n * float(np.median(truth.lengths)) / (d / vpd)
        b = bound(vpd, blur, cnr, slices=slices)
        row = {"scene": f"alpha8_narrow vpD {vpd:g} blur {blur:g} cnr {cnr:g}", "vox_per_D": vpd, "blur": blur,
               "cnr": cnr, "rods": truth.n, "phi_inf_true": phi,
               "sd_contrast_pct": 100 * b["sd_contrast"], "sd_diameter_pct": 100 * b["sd_diameter"],
               "sd_sigma_vox": b["sd_sigma_vox"], "sd_phi_inf": phi * b["sd_contrast"],
               "sd_contrast_sigma_known_pct": 100 * b["sd_contrast_known"]}
        rows.append(row)
        print(f"{vpd:4g} {blur:4g} {cnr:4g} {row['sd_contrast_pct']:7.3f} {row['sd_diameter_pct']:7.3f} "
              f"{row['sd_sigma_vox']:7.4f} {row['sd_phi_inf']:7.4f} {row['sd_contrast_sigma_known_pct']:18.3f}")
    record("phi_bound", FIGURES, rows)


if __name__ == "__main__":
    main()
