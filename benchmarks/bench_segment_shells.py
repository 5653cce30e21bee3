"""The shells warning (``xraypack/segment/shells.py``) on solid rod packings and on hollow bodies.

Each case is segmented by ``segment_volume`` (no hint) and its
``report['shells']`` recorded; solid packings must give no void and no
warning, hollow bodies must warn.

- **sample**: the four bundled sample volumes (jammed by ``sim.jam``, rods at
  the wall; 8 and 12.8 voxels per diameter);
- **jammed**: ``sim.jam`` spherocylinders of alpha 1, 2, 4, 8 (and 16 unless
  ``--quick``) in small cylinders, D = 1 mm, rendered by ``render_ct`` at 8
  voxels per diameter (0.3 mm wall, blur 0.8 voxel, CNR 6, uint8);
- **deposited**: ``xraypack.synth.deposit`` beds (loose, alpha 1 to 16), the same
  rendering;
- **blurred**: the ``alpha8_narrow`` sample at 8 voxels per diameter through a
  PSF of 1.5 and 2 voxels (CNR 5, cupping 0.1, uint8, three noise draws;
  ``--quick``: blur 2, one draw), the scenes of ``bench_phi_accuracy.py``;
- **tubes**: CT-like phantoms of hollow cylinders (blur 0.8 voxel, CNR 6):
  walls 4.5 voxels thick about lumens 5.5 voxels in radius, three apart or
  touching (segmented as wedges), and walls 6 voxels about lumens 6 voxels
  (each tube taken whole), apart, touching, or one lying across;
- **nerve tubes**: the real crop ``tests/data/real/qim3d-nerve-tubes-64.tif``,
  phase dark (the tube walls) and bright.

Figures: ``expect_warning`` (1: a hollow body; 0: solid rods, or the
nerve crop's bright phase, which must not warn), ``rods``, the
measure's ``voids``, ``hollow_bodies``, ``objects``, ``labels_per_void``,
``material_share``, ``void_radius_r`` and ``void_length_r`` (medians, rod
radii), ``warned``; the margins: ``widest_hole_r`` (the widest round hole of
the labels in any slice, 0.8 to 4 rod radii, however short) and
``longest_wide_r`` (the longest run of holes at least 1.5 rod radii wide
through consecutive slices, rod radii; a void must run ``MIN_VOID_LENGTH``
= 0.75 rod radii plus ``BLUR_BRIDGE`` = 1.5 PSF widths); and
``segment_seconds``, ``shells_seconds`` (the measure alone).

    nice -n 10 python benchmarks/bench_segment_shells.py [--quick]

Appends the rows to ``benchmarks/results/segment_shells.csv``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]

from results_csv import record  # noqa: E402

FIGURES = ["expect_warning", "rods", "voids", "hollow_bodies", "objects", "labels_per_void", "material_share",
           "void_radius_r", "void_length_r", "warned", "widest_hole_r", "longest_wide_r", "segment_seconds",
           "shells_seconds"]

DATA = ROOT / "xraypack" / "data"
NERVE = ROOT / "tests" / "data" / "real" / "qim3d-nerve-tubes-64.tif"
VS = 0.125   # 8 voxels per diameter of 1 mm


def margins(labels, vs, rod_radius) -> tuple[float, float]:
    """The widest round hole (0.8 to 4 rod radii) in any slice, and the longest run of holes >= 1.5 r (rod radii)."""
    from xraypack.segment.shells import MAX_VOID_AREA, MAX_VOID_RADIUS, MIN_VOID_RADIUS, _holes

    widest = longest = 0.0
    for axis in range(3):
        lab = np.ascontiguousarray(np.moveaxis(labels, axis, 0))
        r = rod_radius / vs
        runs: dict[int, list[int]] = {}
        for _, radius, k, void in _holes(lab, 0.8 * r, MAX_VOID_RADIUS * r, MAX_VOID_AREA):
            widest = max(widest, radius / r)
            if radius >= MIN_VOID_RADIUS * r:
                runs.setdefault(void, []).append(k)
        for ks in runs.values():
            longest = max(longest, (max(ks) - min(ks) + 1) / r)
    return widest, longest


def measure(case, vol, hollow, **kw) -> dict:
    from xraypack.segment import segment_volume
    from xraypack.segment.shells import shell_voids

    t0 = time.time()
    res = segment_volume(vol, **kw)
    seconds = time.time() - t0
    sh = res.report["shells"]
    vs = res.report["voxel_size"]
    t0 = time.time()
    shell_voids(res.labels, voxel_size=vs, rod_radius=sh["rod_radius"])
    t_shells = time.time() - t0
    widest, longest = margins(res.labels, max(vs), sh["rod_radius"])
    r = sh["rod_radius"]
    row = {"scene": case, "expect_warning": int(hollow), "rods": res.table.n, "voids": sh["voids"],
           "hollow_bodies": sh["hollow_bodies"], "objects": sh["objects"], "labels_per_void": sh["labels_per_void"],
           "material_share": sh["material_share"], "void_radius_r": sh["void_radius"] / r,
           "void_length_r": sh["void_length"] / r,
           "warned": int(any("tile the shell" in w or "tiles the shell" in w for w in res.report["warnings"])),
           "widest_hole_r": widest, "longest_wide_r": longest, "segment_seconds": seconds, "shells_seconds": t_shells}
    print(" ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True)
    return row


def render(table):
    from xraypack.synth import render_ct

    return render_ct(table, voxel_size=VS, wall=0.3, blur=0.8, cnr=6.0, air=0.1, dtype="uint8", seed=2)


def blurred(quick: bool) -> list[dict]:
    """The alpha8_narrow sample at 8 voxels per diameter through a wide PSF, a row per blur and noise draw."""
    from bench_phi_accuracy import BASE
    from bench_phi_accuracy import render as render_scene

    from xraypack.rodtable import read_rod_table

    truth = read_rod_table(DATA / "alpha8_narrow.csv")
    rows = []
    for blur in (2.0,) if quick else (1.5, 2.0):
        for seed in (1,) if quick else (1, 2, 3):
            vol, vs = render_scene(truth, {**BASE, "blur": blur}, seed=seed)
            rows.append(measure(f"blurred alpha8_narrow blur {blur:g} seed {seed}", vol, False, voxel_size=vs,
                                shape=truth.shape))
    return rows


def jammed(alpha, radius, height, phi):
    """sim.jam spherocylinders scaled to D = 1 mm (``n`` from a guess of phi)."""
    import sim
    from xraypack.rodtable import RodTable

    v_rod = math.pi * 0.25 * (alpha - 1) + math.pi / 6
    n = int(phi * math.pi * radius**2 * height / v_rod)
    t = sim.jam(float(alpha), n, radius=radius, height=height, seed=5).table
    s = 1.0 / float(np.median(t.diameters))
    return RodTable(centers=t.centers * s, axes=t.axes, lengths=t.lengths * s, diameters=t.diameters * s,
                    shape="spherocylinder", container_radius=t.container_radius * s,
                    container_height=t.container_height * s, source="synthetic", units="mm")


def tube_scan(shape, tubes, *, r_out, r_in, seed=0):
    """A CT-like uint8 scan of hollow cylinders (bright walls): tubes = [(point, axis)] in voxels (z, y, x)."""
    from scipy import ndimage

    g = [(np.arange(2 * n) + 0.5) / 2 - 0.5 for n in shape]
    z, y, x = np.meshgrid(*g, indexing="ij")
    wall = np.zeros(z.shape, bool)
    for p, u in tubes:
        u = np.asarray(u, float) / np.linalg.norm(u)
        d = (z - p[0], y - p[1], x - p[2])
        r2 = sum(c * c for c in d) - sum(c * w for c, w in zip(d, u)) ** 2
        wall |= (r2 <= r_out**2) & (r2 >= r_in**2)
    f = ndimage.gaussian_filter(wall.reshape(shape[0], 2, shape[1], 2, shape[2], 2).mean(axis=(1, 3, 5)), 0.8)
    grey = 20 + 130 * f + np.random.default_rng(seed).normal(0, 130 / 6, f.shape)
    return np.clip(np.rint(grey), 0, 255).astype(np.uint8)


TUBES = {
    "tubes thin apart": ([(16, 16), (16, 46), (46, 30)], 10, 5.5),
    "tubes thin touching": ([(20, 14), (20, 35), (39, 24)], 10, 5.5),
    "tubes thick apart": ([(18, 18), (44, 46)], 12, 6),
    "tubes thick touching": ([(20, 19), (44, 29)], 12, 6),
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="leave out the alpha 16 jam and the alpha16_long sample")
    args = ap.parse_args()
    from xraypack.synth.placement import deposit
    from xraypack.volume import read_volume

    rows = []
    for name in ("alpha4", "alpha8_narrow", "spheres") + (() if args.quick else ("alpha16_long",)):
        rows.append(measure(f"sample {name}", read_volume(DATA / f"{name}.tif"), False,
                            shape="spherocylinder" if name == "spheres" else "cylinder"))
    for alpha, radius, height, phi in [(1, 3.0, 3.0, 0.6), (2, 3.0, 3.0, 0.55), (4, 4.0, 6.0, 0.5),
                                       (8, 4.5, 9.0, 0.6)] + ([] if args.quick else [(16, 8.5, 17.0, 0.6)]):
        rows.append(measure(f"jammed alpha {alpha}", render(jammed(alpha, radius, height, phi)), False,
                            shape="spherocylinder"))
    for alpha, shape, d, radius, height in [(1, "spherocylinder", 1.0, 3.0, 3.0), (2, "cylinder", 1.0, 4.0, 4.0),
                                            (4, "cylinder", 1.0, 4.0, 5.0), (8, "cylinder", 1.0, 4.5, 5.0),
                                            (16, "cylinder", 1.0, 8.5, 5.0)]:
        t = deposit(alpha=alpha, diameter=d, radius=radius, height=height, shape=shape, seed=1, trials=16,
                    max_fail=200)
        rows.append(measure(f"deposited alpha {alpha}", render(t), False, shape=shape))
    rows += blurred(args.quick)
    for case, (centres, r_out, r_in) in TUBES.items():
        tubes = [((0, *c), (1.0, 0.15 * (i == 2), 0.1 * (i == 2))) for i, c in enumerate(centres)]
        rows.append(measure(case, tube_scan((40, 64, 64), tubes, r_out=r_out, r_in=r_in), True, voxel_size=0.1))
    rows.append(measure("tubes thick across", tube_scan((40, 64, 64), [((20, 32, 32), (0, 0.2, 1))], r_out=12, r_in=6),
                        True, voxel_size=0.1))
    nerve = read_volume(NERVE, voxel_size=0.01)
    rows.append(measure("nerve tubes dark", nerve, True, phase="dark"))
    rows.append(measure("nerve tubes bright (the matrix)", nerve, False, phase="bright"))
    record("segment_shells", FIGURES, rows)


if __name__ == "__main__":
    main()
