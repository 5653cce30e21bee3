"""Boundary layers of the simulated container packings, against the profile bin width.

    python benchmarks/bench_sim_layers.py [--bins 10,20,40,80] [--anneal K]

Reads the packings of ``bench_sim_containers.py`` (run that first:
benchmarks/out/containers/alpha*/packings/*.csv, or containers_anneal<K>/ with
``--anneal K``) and analyses each with the
analyser at bin widths L/10 (the analyser's default), L/20, L/40 and L/80. Prints,
per packing and layer, delta_L/L, where it came from (the stretched-exponential
fit, or the default L/2 when the fit does not resolve a layer),
delta_phi/phi_inf, C = (delta_L/L)(delta_phi/phi_inf) and the bin-independent
integrated excess C_excess; then the mean over the packings of each alpha,
beside the paper's simulations (boundary length ~ 0.25 L, delta_phi/phi_inf ~
-0.32, C ~ -0.08). Saves benchmarks/out/layers.png (phi/phi_inf against the
distance to the nearest wall, in diameters, at the finest bin), and appends the
means to ``benchmarks/results/sim_layers.csv`` (``results_csv.py``).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from bench_sim_common import OUT, machine, table
from results_csv import record

#: The figures of results/sim_layers.csv: the nearest-wall layer, mean over the container sizes of one alpha.
FIGURES = ["alpha", "anneal", "bin", "packings", "fits", "delta_L_over_L", "delta_L_over_d", "dphi_over_phi_inf",
           "C", "C_excess"]

PAPER = "paper (simulations, by eye): delta_L ~ 0.25 L, delta_phi/phi_inf ~ -0.32, C ~ -0.08"


def main() -> None:
    from xraypack.analyse.analysis import analyse
    from xraypack.rodtable import RodTable

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--bins", default="10,20,40,80", help="bin widths as L over these numbers")
    p.add_argument("--anneal", type=int, default=0, help="the annealed packings (bench_sim_containers --anneal K)")
    args = p.parse_args()
    folder = OUT / (f"containers_anneal{args.anneal}" if args.anneal else "containers")
    per_l = [int(b) for b in args.bins.split(",")]
    files = sorted(folder.glob("alpha*/packings/*.csv"))
    if not files:
        raise SystemExit(f"bench_sim_layers: no packings in {folder}; "
                         "run benchmarks/bench_sim_containers.py first")
    rows, means, curves = [], {}, {}
    t0 = time.perf_counter()
    for f in files:
        t = RodTable.read(f)
        L, d = t.median_length, float(np.median(t.diameters))
        alpha = L / d
        x = L / t.container_radius + L / t.container_height
        for k in per_l:
            a = analyse(t, bin=L / k, n_boot=0)  # the layer values only; their errors are not tabled here
            for name, lay in a.layers.items():
                s = lay.summary(L)
                rows.append([f"{alpha:.0f}", t.n, f"{x:.3f}", f"L/{k}", name, f"{s['delta_L_over_L']:.3f}",
                             s["delta_L_from"], f"{s['delta_phi_over_phi_inf']:+.3f}", f"{s['C']:+.3f}",
                             f"{s['C_excess']:+.3f}"])
                if name == "nearest":
                    means.setdefault((round(alpha), k), []).append(
                        (s["delta_L_over_L"], s["delta_L_from"] == "fit", s["delta_phi_over_phi_inf"], s["C"],
                         s["C_excess"]))
                    if k == max(per_l):
                        curves.setdefault(round(alpha), []).append((t.n, lay.profile.centers / d, lay.profile.value))
    print(f"# Boundary layers of the container packings ({machine()}, {time.perf_counter() - t0:.0f} s)\n")
    print(table(rows, ["alpha", "N", "L/R+L/H", "bin", "layer", "delta_L/L", "from", "dphi/phi_inf", "C",
                       "C_excess"]))
    print("\n## Nearest-wall layer, mean over the container sizes\n")
    mrows, recs = [], []
    for (alpha, k), v in sorted(means.items()):
        v = np.array(v, dtype=float)
        recs.append(dict(scene="nearest-wall layer of the container packings (H = 3R), mean over the sizes",
                         alpha=alpha, anneal=args.anneal, bin=f"L/{k}", packings=len(v), fits=int(v[:, 1].sum()),
                         delta_L_over_L=v[:, 0].mean(), delta_L_over_d=v[:, 0].mean() * alpha,
                         dphi_over_phi_inf=v[:, 2].mean(), C=v[:, 3].mean(), C_excess=v[:, 4].mean()))
        mrows.append([alpha, f"L/{k}", f"{int(v[:, 1].sum())}/{len(v)}", f"{v[:, 0].mean():.3f}",
                      f"{v[:, 0].mean() * alpha:.2f}", f"{v[:, 2].mean():+.3f}", f"{v[:, 3].mean():+.3f}",
                      f"{v[:, 4].mean():+.3f}"])
    print(table(mrows, ["alpha", "bin", "fits", "delta_L/L", "delta_L/d", "dphi/phi_inf", "C", "C_excess"]))
    record("sim_layers", FIGURES, recs)
    print(f"\n{PAPER}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(curves), figsize=(3.4 * len(curves), 3.2), sharey=True, squeeze=False)
    for ax, (alpha, cs) in zip(axes[0], sorted(curves.items())):
        for n, dd, y in cs:
            ax.plot(dd, y, "-", lw=1, label=f"N = {n}")
        ax.axhline(1.0, color="k", lw=0.5)
        ax.set_xlim(0, min(0.5 * alpha, 8.0))
        ax.set_xlabel("distance to nearest wall / diameter")
        ax.set_title(f"alpha = {alpha}")
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("phi / phi_inf")
    fig.tight_layout()
    path = Path(OUT) / ("layers.png" if not args.anneal else f"layers_anneal{args.anneal}.png")
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")
    if not all(math.isfinite(float(r[7])) for r in rows):
        raise SystemExit("bench_sim_layers: a layer gave a non-finite delta_phi")


if __name__ == "__main__":
    main()
