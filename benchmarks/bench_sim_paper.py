"""The paper's figure scene: N = 1024 spherocylinders, alpha = 9, H = 3R = 4.05 L
(or, with ``--scene reference``, the reference scene: N = 128, alpha = 8, R = 1, H = 2).

    nice -n 10 python benchmarks/bench_sim_paper.py [--scene paper|reference] [--n 1024] [--phi-tol 1e-4]
        [--minimiser fire] [--strict] [--anneal K] [--threads N]

R = 1 and H = 3 give L ~ H / 4.05 at phi ~ 0.41 (the final L/R, L/H are
printed). Prints phi_J, delta, contacts and the time per stage, writes
benchmarks/out/paper_scene_n<N>.csv (the rod table) and appends the row to
``benchmarks/results/sim_scenes.csv`` (``results_csv.py``).
"""

from __future__ import annotations

import argparse
import sys

from bench_sim_common import OUT, machine, table
from results_csv import record

import sim

#: The figures of results/sim_scenes.csv (one jam of one scene; phi_j_reference and
#: error: an exact value or a tighter run of the same start, where there is one).
FIGURES = ["container", "n", "alpha", "seed", "minimiser", "verdicts", "anneal", "threads", "phi_tol", "phi_j",
           "phi_j_bisection", "phi_j_fit", "phi_j_reference", "error", "fit_status", "delta", "z", "rigid_core_pct",
           "z_core", "L_over_R", "L_over_H", "undecided", "force_balance", "iterations", "force_evaluations",
           "seconds", "growth_s", "anneal_s", "bisection_s", "compression_s"]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--scene", default="paper", choices=("paper", "reference"),
                   help="paper: N = 1024, alpha = 9, H = 3R; reference: N = 128, alpha = 8, R = 1, H = 2")
    p.add_argument("--n", type=int, default=None, help="rods (default 1024 for the paper scene, 128 for the reference)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--phi-tol", type=float, default=sim.Options().phi_tol)
    p.add_argument("--minimiser", default="fire", choices=("fire", "cg"))
    p.add_argument("--strict", action="store_true", help="strict (force-balance) verdicts")
    p.add_argument("--anneal", type=int, default=0, help="shakes per level (0: the quench)")
    p.add_argument("--threads", type=int, default=1, help="Numba threads of the jam")
    args = p.parse_args()

    def progress(stage, phi, e):
        print(f"  {stage:<12} phi {phi:.7f} E/N {e:.3e}", file=sys.stderr, flush=True)

    if args.scene == "paper":
        # keep H = 3R and the number density of the N = 1024 scene
        n = args.n or 1024
        alpha, scale, aspect = 9.0, (n / 1024) ** (1 / 3), 3.0
    else:  # the reference scene, xraypack simulate --alpha 8 --n 128 --radius 1 --height 2
        n = args.n or 128
        alpha, scale, aspect = 8.0, (n / 128) ** (1 / 3), 2.0
    args.n = n
    r = sim.jam(alpha, n, radius=scale, height=aspect * scale, seed=args.seed, phi_tol=args.phi_tol,
                minimiser=args.minimiser, progress=progress, strict=args.strict, anneal=args.anneal,
                threads=args.threads)
    m = r.table.meta
    suffix = ("_strict" if args.strict else "") + (f"_anneal{args.anneal}" if args.anneal else "")
    r.table.write(OUT / f"{args.scene}_scene_n{n}{suffix}.csv")
    print(machine())
    rows = [[args.n, r.phi_j, r.phi_j_bisection, m["phi_j_fit"], m["fit_status"], r.delta, m["L_over_R"],
             m["L_over_H"], 1 / m["L_over_H"], m["contact_number"], m["verdicts"], m["undecided"],
             m["force_balance"], m["iterations"], m["force_evaluations"], r.seconds]]
    print(table(rows, ["N", "phi_J", "phi_J (bisection)", "phi_J (fit)", "fit", "delta", "L/R", "L/H", "H/L",
                       "z", "verdicts", "undecided", "force balance", "iterations", "force evaluations",
                       "seconds"]))
    print(table([[k, v, v / r.seconds] for k, v in r.stages.items()], ["stage", "seconds", "fraction"]))
    name = {"paper": "paper scene (alpha 9, H = 3R)", "reference": "reference scene (alpha 8, H = 2R)"}[args.scene]
    record("sim_scenes", FIGURES, [dict(
        scene=name, container=f"cylinder R {scale:.4g} H {aspect * scale:.4g}", n=n, alpha=alpha, seed=args.seed,
        minimiser=args.minimiser, verdicts=m["verdicts"], anneal=args.anneal, threads=args.threads,
        phi_tol=args.phi_tol, phi_j=r.phi_j, phi_j_bisection=r.phi_j_bisection, phi_j_fit=m["phi_j_fit"],
        fit_status=m["fit_status"], delta=r.delta, z=m["contact_number"],
        rigid_core_pct=100 * m["rigid_core"] if m.get("rigid_core") is not None else None,
        z_core=m.get("contact_number_core"), L_over_R=m["L_over_R"], L_over_H=m["L_over_H"],
        undecided=m["undecided"], force_balance=m["force_balance"], iterations=m["iterations"],
        force_evaluations=m["force_evaluations"], seconds=r.seconds, growth_s=r.stages.get("growth"),
        anneal_s=r.stages.get("anneal"), bisection_s=r.stages.get("bisection"),
        compression_s=r.stages.get("compression"))])


if __name__ == "__main__":
    main()
