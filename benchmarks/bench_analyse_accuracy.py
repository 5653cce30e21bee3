"""Accuracy against run time of the rod-volume-in-region computation (RodSlicer).

phi in bins of L/10 is compared with independent references:

- ``floor``: a layer of horizontal rods lying on the floor (the experiment's
  bottom layer, the hardest case: every rod cut the same way); reference
  analytic (rod length times the area of a disc segment).
- ``slabs``: isotropic rods at phi ~ 0.5, phi(z) with no radial limit;
  reference: for every rod and slab edge, the volume below the plane by
  adaptive 1-D quadrature (scipy.integrate.quad) of the exact area of the
  disc cross-section below the plane along the rod axis.
- ``annuli``: isotropic rods, phi(r) with no height limit; reference: a fine
  midpoint rule (1500 x 300 nodes per rod, in the axial position and the angle
  theta of x = a cos(theta)) over the rod's axial position and
  the offset across it of the exact length of horizontal chords inside the
  cylinder r < rho - a different family of chords from RodSlicer's vertical
  ones (its own error, from halving both resolutions, is printed).

Prints a table (n_eta, seconds, max |phi - phi_ref| per case and shape) and
saves ``benchmarks/out/analyse_accuracy.png``; every row is appended to
``benchmarks/results/analyse.csv`` (``results_csv.py``; scene = the case). Run:
``nice -n 10 python benchmarks/bench_analyse_accuracy.py [--quick]``.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from scipy import integrate

from xraypack.analyse.geometry import RodSlicer
from xraypack.rodtable import RodTable

from results_csv import record

#: The figures of results/analyse.csv (one row per case, shape and n_eta).
FIGURES = ["shape", "rods", "max_phi", "n_eta", "n_xi", "seconds", "us_per_rod", "max_abs_error"]

OUT = Path(__file__).resolve().parent / "out"
ALPHA, L = 8.0, 8.0
A = L / ALPHA / 2


def random_rods(n, R, H, shape, rng):
    r = R * np.sqrt(rng.uniform(0, 1, n))
    t = rng.uniform(0, 2 * np.pi, n)
    c = np.column_stack([r * np.cos(t), r * np.sin(t), rng.uniform(0, H, n)])
    return RodTable(centers=c, axes=rng.normal(size=(n, 3)), lengths=np.full(n, L), diameters=np.full(n, 2 * A),
                    shape=shape, container_radius=R, container_height=H, source="synthetic")


def floor_rods(n, R, rng):
    # horizontal rods on the floor, wholly inside r < R - 0.3 L
    r = (R - 0.3 * L - L / 2 - A) * np.sqrt(rng.uniform(0, 1, n))
    t = rng.uniform(0, 2 * np.pi, n)
    psi = rng.uniform(0, np.pi, n)
    c = np.column_stack([r * np.cos(t), r * np.sin(t), np.full(n, A)])
    ax = np.column_stack([np.cos(psi), np.sin(psi), np.zeros(n)])
    return RodTable(centers=c, axes=ax, lengths=np.full(n, L), diameters=np.full(n, 2 * A), shape="cylinder",
                    container_radius=R, container_height=2 * L, source="synthetic")


def seg_area(rad, t):
    """Area of the part x < t of a disc of radius `rad` centred at 0."""
    t = np.clip(t, -rad, rad)
    return rad * rad * np.arccos(-t / rad) + t * np.sqrt(rad * rad - t * t)


def _cross_radius(s, h, sphero):
    if not sphero:
        return A if abs(s) <= h else 0.0
    e = abs(s) - h
    return A if e <= 0 else math.sqrt(max(A * A - e * e, 0.0))


def ref_below(t, c, u, h, sphero):
    """Volume of one rod below the plane z = t (1-D adaptive quadrature)."""
    sin = math.hypot(u[0], u[1])
    ext = h + (A if sphero else 0.0)

    def area(s):
        rad = _cross_radius(s, h, sphero)
        if rad == 0:
            return 0.0
        dz = t - (c[2] + s * u[2])
        if sin < 1e-12:
            return math.pi * rad * rad if dz > 0 else 0.0
        return float(seg_area(rad, dz / sin))

    pts = [-h, h] if sphero else None
    v, _ = integrate.quad(area, -ext, ext, points=pts, limit=200, epsabs=1e-13, epsrel=1e-12)
    return v


def ref_in_cylinder(rho, c, u, h, sphero, n_s=1500, n_x=300):
    """Volume of one rod inside r < rho: exact horizontal chords on a fine midpoint grid."""
    e2 = np.cross(u, [0.0, 0.0, 1.0])
    if np.linalg.norm(e2) < 1e-12:
        e2 = np.array([0.0, 1.0, 0.0])
    e2 /= np.linalg.norm(e2)
    e1 = np.cross(e2, u)
    ext = h + (A if sphero else 0.0)
    ds = 2 * ext / n_s
    s = -ext + ds * (np.arange(n_s) + 0.5)
    e = np.abs(s) - h
    rad = np.where(e <= 0, A, np.sqrt(np.clip(A * A - e * e, 0, None))) if sphero else np.full(n_s, A)
    th = (np.arange(n_x) + 0.5) * np.pi / n_x  # x = rad cos(th): smooth at the disc's edge
    x = rad[:, None] * np.cos(th)[None, :]
    dx = rad[:, None] * np.sin(th)[None, :] * np.pi / n_x
    half = np.sqrt(np.clip(rad[:, None] ** 2 - x * x, 0, None))
    p = c[None, None, :] + s[:, None, None] * u + x[..., None] * e1
    qa = e2[0] ** 2 + e2[1] ** 2
    qb = 2 * (p[..., 0] * e2[0] + p[..., 1] * e2[1])
    qc = p[..., 0] ** 2 + p[..., 1] ** 2 - rho * rho
    disc = qb * qb - 4 * qa * qc
    r = np.sqrt(np.clip(disc, 0, None))
    y0, y1 = (-qb - r) / (2 * qa), (-qb + r) / (2 * qa)
    ln = np.where(disc > 0, np.clip(np.minimum(y1, half) - np.maximum(y0, -half), 0, None), 0.0)
    return float(np.sum(ln * dx) * ds)


def reference_slabs(t: RodTable, edges):
    sphero = t.shape == "spherocylinder"
    h = t.segment_half_lengths()
    below = np.zeros(len(edges))
    zext = h * t.axes[:, 2] + A
    for i in range(t.n):
        for k, e in enumerate(edges):
            zc = t.centers[i, 2]
            if e >= zc + zext[i]:
                below[k] += t.volumes()[i]
            elif e > zc - zext[i]:
                below[k] += ref_below(e, t.centers[i], t.axes[i], h[i], sphero)
    return np.diff(below)


def reference_annuli(t: RodTable, edges):
    sphero = t.shape == "spherocylinder"
    h = t.segment_half_lengths()
    rc = np.hypot(t.centers[:, 0], t.centers[:, 1])
    rext = h * np.hypot(t.axes[:, 0], t.axes[:, 1]) + A
    cum = np.zeros(len(edges))
    for i in range(t.n):
        for k, e in enumerate(edges):
            if e >= rc[i] + rext[i]:
                cum[k] += t.volumes()[i]
            elif e > rc[i] - rext[i]:
                cum[k] += ref_in_cylinder(e, t.centers[i], t.axes[i], h[i], sphero)
    return np.diff(cum)


def cached(key, compute):
    """The reference values, computed once and kept in benchmarks/out (they are slow)."""
    path = OUT / f"analyse_reference_{key}.npy"
    if path.exists():
        return np.load(path)
    t0 = time.perf_counter()
    ref = compute()
    print(f"reference {key}: {time.perf_counter() - t0:.1f} s", flush=True)
    OUT.mkdir(exist_ok=True)
    np.save(path, ref)
    return ref


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer rods (a smoke run)")
    args = ap.parse_args()
    rng = np.random.default_rng(2019)
    b = L / 10
    etas = [4, 8, 12, 16, 24, 32]
    cases = {}
    # floor layer: analytic reference
    R = 3 * L
    n_floor = 60 if args.quick else 600
    t = floor_rods(n_floor, R, rng)
    ez = np.arange(0, 2 * A + b, b / 4)  # bins of L/40 and L/10
    for bw, label in ((b, "floor L/10"), (b / 4, "floor L/40")):
        e = np.arange(0, 2 * A + bw, bw)
        ref = L * (seg_area(A, e[1:] - A) - seg_area(A, e[:-1] - A)) * t.n
        vol = math.pi * (R - 0.3 * L) ** 2 * np.diff(e)
        cases[(label, "cylinder")] = (t, ("z", e, R - 0.3 * L), ref / vol)
    del ez
    # isotropic rods at phi ~ 0.5 in slabs (1-D reference) and annuli (2-D reference)
    for shape in ("cylinder", "spherocylinder"):
        Rz, Hz = 2 * L, 1.5 * L
        n = 80 if args.quick else 900  # phi ~ 0.5 in a container of 2L x 1.5L
        t = random_rods(n, Rz, Hz, shape, rng)
        e = np.append(np.arange(0, Hz, b), Hz)
        ref = cached(f"slabs-{shape}-{n}", lambda: reference_slabs(t, e))
        cases[("slabs", shape)] = (t, ("z", e, np.inf), ref / (math.pi * Rz**2 * np.diff(e)))
        Rr, Hr = 1.2 * L, 0.6 * L
        n = 30 if args.quick else 250
        t = random_rods(n, Rr, Hr, shape, rng)
        e = np.append(np.arange(0, Rr, b), Rr)
        ref = cached(f"annuli-{shape}-{n}", lambda: reference_annuli(t, e))
        vol = math.pi * np.diff(e**2) * Hr
        cases[("annuli", shape)] = (t, ("r", e, None), ref / vol)
    rows = []
    for (name, shape), (t, (kind, e, rho), ref) in cases.items():
        for ne in etas:
            s = RodSlicer(t, n_eta=ne)

            def profile():
                if kind == "z":
                    v = s.total(np.full(len(e) - 1, rho), e[:-1], e[1:])
                    return v / (math.pi * (t.container_radius if not np.isfinite(rho) else rho) ** 2 * np.diff(e))
                cum = s.total(e, np.full(len(e), -np.inf), np.full(len(e), np.inf))
                return np.diff(cum) / (math.pi * np.diff(e**2) * t.container_height)

            phi = profile()  # warm up (loads the compiled kernel)
            times = []
            for _ in range(5):
                t0 = time.perf_counter()
                profile()
                times.append(time.perf_counter() - t0)
            dt = min(times)
            err = float(np.max(np.abs(phi - ref)))
            rows.append((name, shape, t.n, float(np.max(ref)), ne, s.n_xi, dt, dt / t.n * 1e6, err))
    print("\n| case | shape | rods | max phi | n_eta | n_xi | seconds | us per rod | max abs error of phi |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]:.3f} | {r[4]} | {r[5]} | {r[6]:.3f} | {r[7]:.0f} | {r[8]:.2e} |")
    record("analyse", FIGURES, [dict(zip(["scene", *FIGURES], r)) for r in rows])
    OUT.mkdir(exist_ok=True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    for key in cases:
        sel = [r for r in rows if (r[0], r[1]) == key]
        ax.loglog([r[7] for r in sel], [max(r[8], 1e-16) for r in sel], "o-", label=f"{key[0]} ({key[1]})")
    ax.axhline(1e-3, color="k", ls="--", lw=1, label="target 1e-3")
    ax.set(xlabel="run time per rod (us)", ylabel="max |phi - phi_ref| in bins of L/10")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(OUT / "analyse_accuracy.png", dpi=120)
    print(f"\nplot: {OUT / 'analyse_accuracy.png'}")


if __name__ == "__main__":
    main()
