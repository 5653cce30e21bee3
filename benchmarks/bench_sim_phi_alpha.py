"""Bulk phi_J against aspect ratio in the periodic box, beside the literature.

    nice -n 10 python benchmarks/bench_sim_phi_alpha.py [--seeds 3] [--budget 1800]

Runs alpha = 1, 1.25, 1.5, 2, 4, 8, 16, 32 with the N below (the issue asks for
N >= 1000 at alpha <= 2 and >= 5 seeds; on the shared 2-core machine the
default is smaller: see the printed table), prints a table and writes
benchmarks/out/phi_alpha.csv and phi_alpha.png.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from bench_sim_common import LITERATURE, OUT, box_for, machine, table

import sim

# The box must exceed the rod length: N grows with alpha.
DEFAULT_N = {1.0: 128, 1.25: 128, 1.5: 128, 2.0: 128, 4.0: 128, 8.0: 128, 16.0: 256, 32.0: 400}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--scale", type=float, default=1.0, help="multiply every N")
    p.add_argument("--alphas", type=str, default=",".join(str(a) for a in DEFAULT_N))
    p.add_argument("--budget", type=float, default=3000.0, help="stop starting runs after this many seconds")
    p.add_argument("--minimiser", default="fire", choices=("fire", "cg"))
    args = p.parse_args()
    alphas = [float(a) for a in args.alphas.split(",")]
    t0 = time.perf_counter()
    rows, raw = [], []
    for alpha in alphas:
        n = int(DEFAULT_N.get(alpha, 128) * args.scale)
        phis, secs, zs, deltas = [], [], [], []
        for seed in range(args.seeds):
            if time.perf_counter() - t0 > args.budget:
                break
            r = sim.jam(alpha, n, box=box_for(n, alpha), seed=seed, minimiser=args.minimiser)
            phis.append(r.phi_j)
            secs.append(r.seconds)
            zs.append(r.table.meta["contact_number"])
            deltas.append(r.delta)
            raw.append((alpha, n, seed, r.phi_j, r.phi_j_bisection, r.delta, zs[-1], r.seconds))
            print(f"  alpha {alpha:g} N {n} seed {seed}: phi_J {r.phi_j:.5f} delta {r.delta:.2f} "
                  f"z {zs[-1]:.2f} {r.seconds:.0f} s", flush=True)
        if not phis:
            continue
        m = float(np.mean(phis))
        s = float(np.std(phis, ddof=1) / math.sqrt(len(phis))) if len(phis) > 1 else float("nan")
        rows.append([alpha, n, len(phis), m, s, m * (alpha - 1), float(np.mean(zs)), float(np.mean(deltas)),
                     float(np.mean(secs)), LITERATURE.get(alpha, "")])
    print(machine())
    print(table(rows, ["alpha", "N", "seeds", "phi_J", "stderr", "phi_J (alpha-1)", "z", "delta",
                       "s/run", "literature"]))
    np.savetxt(OUT / "phi_alpha.csv", np.array(raw), delimiter=",",
               header="alpha,n,seed,phi_j,phi_j_bisection,delta,contact_number,seconds", comments="")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(5, 3.5))
        a = np.array([r[0] for r in rows])
        ax.errorbar(a, [r[3] for r in rows], yerr=[r[4] for r in rows], fmt="o-", label="xraypack sim (box)")
        ax.axhline(0.639, color="gray", ls=":", label="spheres 0.639")
        aa = np.linspace(4, 32, 50)
        ax.fill_between(aa, 4.9 / (aa - 1), 5.4 / (aa - 1), color="C1", alpha=0.3, label="phi(alpha-1) = 4.9-5.4")
        ax.set_xscale("log")
        ax.set_xlabel("alpha")
        ax.set_ylabel("phi_J")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(OUT / "phi_alpha.png", dpi=120)
    except Exception as err:  # plotting is optional
        print("no plot:", err)


if __name__ == "__main__":
    main()
