"""The paper's figure scene: N = 1024 spherocylinders, alpha = 9, H = 3R = 4.05 L.

    nice -n 10 python benchmarks/bench_sim_paper.py [--n 1024] [--phi-tol 1e-4] [--minimiser fire] [--strict]

R = 1 and H = 3 give L ~ H / 4.05 at phi ~ 0.41 (the final L/R, L/H are
printed). Prints phi_J, delta, contacts and the time per stage, and writes
benchmarks/out/paper_scene.csv (the rod table).
"""

from __future__ import annotations

import argparse
import sys

from bench_sim_common import OUT, machine, table

import sim


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--n", type=int, default=1024)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--phi-tol", type=float, default=sim.Options().phi_tol)
    p.add_argument("--minimiser", default="fire", choices=("fire", "cg"))
    p.add_argument("--strict", action="store_true", help="strict (force-balance) verdicts")
    args = p.parse_args()

    def progress(stage, phi, e):
        print(f"  {stage:<12} phi {phi:.7f} E/N {e:.3e}", file=sys.stderr, flush=True)

    # keep H = 3R and the number density of the N = 1024 scene
    scale = (args.n / 1024) ** (1 / 3)
    r = sim.jam(9.0, args.n, radius=scale, height=3 * scale, seed=args.seed, phi_tol=args.phi_tol,
                minimiser=args.minimiser, progress=progress, strict=args.strict)
    m = r.table.meta
    r.table.write(OUT / f"paper_scene_n{args.n}{'_strict' if args.strict else ''}.csv")
    print(machine())
    rows = [[args.n, r.phi_j, r.phi_j_bisection, m["phi_j_fit"], m["fit_status"], r.delta, m["L_over_R"],
             m["L_over_H"], 1 / m["L_over_H"], m["contact_number"], m["verdicts"], m["undecided"],
             m["force_balance"], m["iterations"], m["force_evaluations"], r.seconds]]
    print(table(rows, ["N", "phi_J", "phi_J (bisection)", "phi_J (fit)", "fit", "delta", "L/R", "L/H", "H/L",
                       "z", "verdicts", "undecided", "force balance", "iterations", "force evaluations",
                       "seconds"]))
    print(table([[k, v, v / r.seconds] for k, v in r.stages.items()], ["stage", "seconds", "fraction"]))


if __name__ == "__main__":
    main()
