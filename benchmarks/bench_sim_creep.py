"""What a quick "jammed" verdict hides: the returned state of long rods, relaxed on.

    nice -n 10 python benchmarks/bench_sim_creep.py [--alpha 32] [--n 512] [--seed 0] [--budget 200000]

Jams a periodic box with the default (quick) verdicts, then relaxes the
returned state with FIRE from rest, at its own phi and compressed by 0.1 %
and 1 %, with no verdict but E/N < 1e-16 (unjammed) or force balance to
1e-4 of the mean contact force (jammed), for up to ``--budget`` iterations.
Prints E/N, the contact number and the largest net force or torque (over the
mean contact force sqrt(2E/N)) every 10^4 iterations. A state that was
jammed keeps its energy and balances its forces; one that was creeping loses
its overlaps. Every printed row is appended to
``benchmarks/results/sim_creep.csv`` (``results_csv.py``).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from bench_sim_common import box_for, machine, table
from results_csv import record

#: The figures of results/sim_creep.csv: one row per 10^4 iterations of one relaxation
#: (compression: the relative compression of the quick jam's returned state).
FIGURES = ["alpha", "n", "seed", "phi_j_quick", "compression", "phi", "iterations", "e_per_n", "z",
           "force_balance", "status", "seconds"]


def balance(scene, x, u):
    e, gx, gq = scene.energy(x.copy(), u)
    f = np.sum(gx**2, axis=1) + (np.sum(gq**2, axis=1) if gq is not None else 0.0)
    return e / scene.n, float(scene.sigma * math.sqrt(f.max()) / math.sqrt(2.0 * e / scene.n)) if e > 0 else 0.0


def main():
    import sim
    from sim.minimise import Tolerances, minimise
    from sim.scene import Scene

    p = argparse.ArgumentParser()
    p.add_argument("--alpha", type=float, default=32.0)
    p.add_argument("--n", type=int, default=512)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--budget", type=int, default=200000)
    args = p.parse_args()
    box = box_for(args.n, args.alpha)
    t0 = time.perf_counter()
    r = sim.jam(args.alpha, args.n, box=box, seed=args.seed)
    m = r.table.meta
    print(f"quick jam: phi_J {r.phi_j:.6f} (phi (alpha - 1) {r.phi_j * (args.alpha - 1):.3f}), returned state "
          f"E/N {m['e_per_n']:.2e}, force balance {m['force_balance']:.1e}, fit {m['fit_status']}, "
          f"{time.perf_counter() - t0:.0f} s ({machine()})")
    rows, recs = [], []
    chunk = 10000
    tol = Tolerances(e_stop=1e-16, e_limit=0.0, jam_test=False, f_rel=1e-4, max_iter=chunk)
    for eps in (0.0, 1e-3, 1e-2):
        scene = Scene(args.n, args.alpha, box=box)
        scene.set_phi(float(m["phi"]) * (1.0 + eps))
        x, u = r.table.centers.copy(), r.table.axes.copy()
        it, status, t = 0, "max_iter", time.perf_counter()
        while status == "max_iter" and it < args.budget:
            res = minimise(scene, x, u, tol, method="fire")
            x, u, it, status = res.x, res.u, it + res.iterations, res.status
            e, f = balance(scene, x, u)
            z = scene.contacts(x, u).sum() / scene.n
            rows.append([f"{eps:g}", it, f"{e:.3e}", f"{z:.2f}", f"{f:.1e}", status])
            recs.append(dict(scene=f"periodic box, alpha {args.alpha:g}, N {args.n}, seed {args.seed}: "
                                   "the quick jam's state relaxed on with FIRE",
                             alpha=args.alpha, n=args.n, seed=args.seed, phi_j_quick=r.phi_j, compression=eps,
                             phi=scene.phi, iterations=it, e_per_n=e, z=z, force_balance=f, status=status,
                             seconds=time.perf_counter() - t))
        verdict = {"zero": "unjammed", "converged": "jammed (force balance)"}.get(status, status)
        print(f"  phi x (1 + {eps:g}) = {scene.phi:.6f}: {verdict} after {it} iterations, "
              f"{time.perf_counter() - t:.0f} s", flush=True)
    record("sim_creep", FIGURES, recs)
    print()
    print(table(rows, ["compression", "iterations", "E/N", "z", "force balance", "status"]))


if __name__ == "__main__":
    main()
