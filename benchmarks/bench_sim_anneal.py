"""Annealed against quenched jamming on the same starts (periodic box).

    nice -n 10 python benchmarks/bench_sim_anneal.py [--alphas 8,16,32] [--n 512] [--seeds 3] [--first-seed 0] [--anneal 3] [--jobs 2]

Every start (alpha, N, seed) is jammed with ``anneal=K``: after growth the
jammed state is shaken (every centre and tip by 0.2 diameters, Gaussian) and
relaxed, up to K times, and compressed by 1 % while a shake unjams it (see
:mod:`sim.protocol`). The quench of the same start (the default protocol) is
taken from ``bench_sim_verdicts.py``'s runs (``results/verdicts_runs.csv``,
its quick verdicts) or the bulk table's (``results/phi_alpha_runs_v4.csv``),
and run here only where missing. Prints, per alpha, both
phi_J and their paired difference, phi_J (alpha - 1) beside the target at
alpha = 32, the nematic order parameter S of the annealed packings (random
axes of N = 512 rods give S ~ 0.02), the fits, the contact number, the levels
climbed and the run times. Runs go to ``results/anneal_runs.csv`` (skipped
when the script is run again); writes ``benchmarks/out/anneal.png``. When
it made new runs (or with ``--record``) it appends the table's rows to
``benchmarks/results/sim_anneal.csv`` (``results_csv.py``).
"""

from __future__ import annotations

import argparse
import math
import os
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from bench_sim_common import OUT, ROOT, append_run, box_for, fits, load_runs, machine, mean, plot_paired, table
from bench_sim_verdicts import FIELDS as QUENCH_FIELDS
from bench_sim_verdicts import RUNS as QUENCH_RUNS
from bench_sim_verdicts import one_run as quench_run
from results_csv import record

RUNS = ROOT / "benchmarks" / "results" / "anneal_runs.csv"
FIELDS = ["alpha", "n", "seed", "anneal", "phi_j", "fit_status", "delta", "contact_number", "force_balance",
          "order_S", "anneal_levels", "shakes", "undecided", "seconds", "seconds_anneal", "protocol",
          "rigid_core", "contact_number_core"]
#: The figures of results/sim_anneal.csv (the paired quench and annealed runs of one alpha and N).
RECORD_FIGURES = ["alpha", "n", "anneal", "seeds", "phi_j_quench", "phi_j_anneal", "gain_pct", "gain_err_pct",
                  "phi_alpha_minus_1_quench", "phi_alpha_minus_1_anneal", "order_S", "fits_quench", "fits_anneal",
                  "z_quench", "z_anneal", "levels", "shakes", "rigid_core_pct", "z_core", "s_per_run_quench",
                  "s_per_run_anneal"]


def order_parameter(axes: np.ndarray) -> float:
    """Nematic order parameter: the largest eigenvalue of ``<(3 u u - 1) / 2>``."""
    q = 1.5 * axes.T @ axes / len(axes) - 0.5 * np.eye(3)
    return float(np.linalg.eigvalsh(q)[-1])


def anneal_run(alpha: float, n: int, seed: int, anneal: int) -> dict:
    import sim

    r = sim.jam(alpha, n, box=box_for(n, alpha), seed=seed, anneal=anneal)
    m = r.table.meta
    return dict(alpha=alpha, n=n, seed=seed, anneal=anneal, phi_j=r.phi_j, fit_status=m["fit_status"].split(":")[0],
                delta=r.delta, contact_number=m["contact_number"], force_balance=m["force_balance"],
                order_S=order_parameter(r.table.axes), anneal_levels=m["anneal_levels"], shakes=m["shakes"],
                undecided=m["undecided"], seconds=r.seconds, seconds_anneal=m["seconds_anneal"],
                protocol=m["protocol"], rigid_core=m["rigid_core"], contact_number_core=m["contact_number_core"])


def _quench(alpha, n):
    """The quench of each seed: a quick run of bench_sim_verdicts.py or, the same
    protocol and start, a run of the bulk table (bench_sim_phi_alpha.py)."""
    from bench_sim_phi_alpha import RUNS as BULK_RUNS

    got = {int(r["seed"]): r for r in load_runs(BULK_RUNS)
           if r["minimiser"] == "fire" and float(r["alpha"]) == alpha and int(r["n"]) == n}
    got.update({int(r["seed"]): r for r in load_runs(QUENCH_RUNS)
                if r["verdicts"] == "quick" and float(r["alpha"]) == alpha and int(r["n"]) == n})
    return got


def _core(runs) -> str:
    """Mean rigid core and its contact number over the runs that recorded them (older runs did not)."""
    had = [r for r in runs if r.get("rigid_core")]
    if not had:
        return "-"
    share = np.mean([float(r["rigid_core"]) for r in had])
    z = [float(r["contact_number_core"]) for r in had if math.isfinite(float(r["contact_number_core"]))]
    return f"{100 * share:.0f} % ({np.mean(z):.2f}; {len(had)})" if z else f"{100 * share:.0f} % (-; {len(had)})"


def summarise(runs, alphas, n, anneal, records=None):
    """The table of paired runs (text) and the pairs; appends one dict a row to `records` if given."""
    rows, pairs = [], {}
    for a in alphas:
        quench = _quench(a, n)
        got = {int(r["seed"]): r for r in runs
               if float(r["alpha"]) == a and int(r["n"]) == n and int(r["anneal"]) == anneal}
        seeds = sorted(s for s in got if s in quench)
        if not seeds:
            continue
        q = [quench[s] for s in seeds]
        an = [got[s] for s in seeds]
        pq = np.array([float(r["phi_j"]) for r in q])
        pa = np.array([float(r["phi_j"]) for r in an])
        pairs[a] = (pq, pa)

        d = (pa - pq) / pq
        err = 100 * d.std(ddof=1) / math.sqrt(len(d)) if len(d) > 1 else 0.0
        rows.append([a, len(seeds), f"{pq.mean():.4f}", f"{pa.mean():.4f}", f"{100 * d.mean():+.2f} +- {err:.2f}",
                     f"{pq.mean() * (a - 1):.3f} / {pa.mean() * (a - 1):.3f}", f"{mean(an, 'order_S'):.3f}",
                     fits(q), fits(an), f"{mean(q, 'contact_number'):.2f} / {mean(an, 'contact_number'):.2f}",
                     f"{mean(an, 'anneal_levels'):.1f} ({mean(an, 'shakes'):.0f})",
                     _core(an), f"{mean(q, 'seconds'):.0f} / {mean(an, 'seconds'):.0f}"])
        if records is not None:
            had = [r for r in an if r.get("rigid_core")]
            zc = [float(r["contact_number_core"]) for r in had if math.isfinite(float(r["contact_number_core"]))]
            records.append(dict(
                alpha=a, n=n, anneal=anneal, seeds=len(seeds), phi_j_quench=float(pq.mean()),
                phi_j_anneal=float(pa.mean()), gain_pct=100 * float(d.mean()), gain_err_pct=float(err),
                phi_alpha_minus_1_quench=float(pq.mean()) * (a - 1), phi_alpha_minus_1_anneal=float(pa.mean()) * (a - 1),
                order_S=mean(an, "order_S"), fits_quench=fits(q), fits_anneal=fits(an),
                z_quench=mean(q, "contact_number"), z_anneal=mean(an, "contact_number"),
                levels=mean(an, "anneal_levels"), shakes=mean(an, "shakes"),
                rigid_core_pct=100 * float(np.mean([float(r["rigid_core"]) for r in had])) if had else None,
                z_core=float(np.mean(zc)) if zc else None,
                s_per_run_quench=mean(q, "seconds"), s_per_run_anneal=mean(an, "seconds")))
    header = ["alpha", "seeds", "phi_J quench", "phi_J anneal", "anneal - quench (%)", "phi (alpha-1) q / a",
              "S anneal", "fits q", "fits a", "z q / a", "levels (shakes)", "rigid core a (z core; runs)",
              "s/run q / a"]
    return table(rows, header), pairs


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--alphas", default="8,16,32")
    p.add_argument("--n", type=int, default=512)
    p.add_argument("--seeds", type=int, default=3, help="seeds 0 .. SEEDS - 1")
    p.add_argument("--first-seed", type=int, default=0, help="start at this seed (to split the seeds between runs)")
    p.add_argument("--anneal", type=int, default=3, help="shakes per level")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--table-only", action="store_true")
    p.add_argument("--record", action="store_true", help="append the table to results/sim_anneal.csv without new runs")
    args = p.parse_args()
    alphas = [float(a) for a in args.alphas.split(",")]
    done = {(float(r["alpha"]), int(r["n"]), int(r["seed"]), int(r["anneal"])) for r in load_runs(RUNS)}
    seeds = range(args.first_seed, args.seeds)
    todo = [("anneal", (a, args.n, s, args.anneal)) for a in alphas for s in seeds
            if (a, args.n, s, args.anneal) not in done]
    todo += [("quench", (a, args.n, s, False)) for a in alphas for s in seeds
             if s not in _quench(a, args.n)]
    ran = bool(todo and not args.table_only)
    if ran:
        if args.jobs > 1:
            os.environ["NUMBA_NUM_THREADS"] = "1"
        todo.sort(key=lambda t: -t[1][0])  # longest first
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            futures = {pool.submit(anneal_run if kind == "anneal" else quench_run, *t): kind for kind, t in todo}
            for f in as_completed(futures):
                row = f.result()
                if futures[f] == "anneal":
                    append_run(RUNS, FIELDS, row)
                else:
                    append_run(QUENCH_RUNS, QUENCH_FIELDS, row)
                print(f"  done {futures[f]} alpha {row['alpha']:g} seed {row['seed']}: phi_J {row['phi_j']:.5f} "
                      f"({row['seconds']:.0f} s)", flush=True)
    records = []
    text, pairs = summarise(load_runs(RUNS), alphas, args.n, args.anneal, records)
    if ran or args.record:
        record("sim_anneal", RECORD_FIGURES, records, scene="periodic cube (bulk), paired starts",
               options=f"anneal {args.anneal}, FIRE, quench from {QUENCH_RUNS.name} or the bulk runs")
    print(f"\nAnnealed (anneal = {args.anneal}) against quenched jamming, periodic box, N = {args.n} ({machine()})\n")
    print(text)
    if pairs:
        plot_paired(pairs, OUT / "anneal.png", ("quench", "annealed"), (("o", "C0"), ("D", "C2")))
        print(f"\nwrote {OUT / 'anneal.png'}")


if __name__ == "__main__":
    main()
