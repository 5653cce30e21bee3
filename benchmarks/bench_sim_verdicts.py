"""Quick against strict jam verdicts on the same starts (periodic box).

    nice -n 10 python benchmarks/bench_sim_verdicts.py [--alphas 8,16,32] [--n 512] [--seeds 3] [--jobs 2]

Every start (alpha, N, seed) is jammed twice: with the quick verdicts (the
default: a levelling-off or extrapolated decrease counts as jammed) and with
``strict=True`` (the bisection and the unloading need force balance). Prints,
per alpha, phi_J of both and their paired difference, phi_J (alpha - 1), the
fits and their delta, the contact number, the force balance of the returned
state (largest net force or torque over the mean contact force), the
relaxations taken as jammed unbalanced (``undecided``) and the run times.
Runs are appended to ``benchmarks/results/verdicts_runs.csv`` and skipped when
the script is run again; writes ``benchmarks/out/verdicts.png``. When it made
new runs (or with ``--record``) it appends the table's rows to
``benchmarks/results/sim_verdicts.csv`` (``results_csv.py``).
"""

from __future__ import annotations

import argparse
import math
import os
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from bench_sim_common import OUT, ROOT, append_run, box_for, fits, load_runs, machine, mean, plot_paired, table
from results_csv import record

RUNS = ROOT / "benchmarks" / "results" / "verdicts_runs.csv"
FIELDS = ["alpha", "n", "seed", "verdicts", "phi_j", "fit_status", "delta", "contact_number",
          "force_balance", "undecided", "L_over_box", "seconds", "iterations", "protocol"]
#: The figures of results/sim_verdicts.csv (the paired quick and strict runs of one alpha and N).
RECORD_FIGURES = ["alpha", "n", "seeds", "phi_j_quick", "phi_j_strict", "diff_pct", "diff_err_pct",
                  "phi_alpha_minus_1_quick", "phi_alpha_minus_1_strict", "fits_quick", "fits_strict", "z_quick",
                  "z_strict", "force_balance_quick", "force_balance_strict", "undecided_strict", "s_per_run_quick",
                  "s_per_run_strict"]


def one_run(alpha: float, n: int, seed: int, strict: bool) -> dict:
    import sim

    r = sim.jam(alpha, n, box=box_for(n, alpha), seed=seed, strict=strict)
    m = r.table.meta
    return dict(alpha=alpha, n=n, seed=seed, verdicts=m["verdicts"], phi_j=r.phi_j,
                fit_status=m["fit_status"].split(":")[0], delta=r.delta, contact_number=m["contact_number"],
                force_balance=m["force_balance"], undecided=m["undecided"], L_over_box=m["L_over_box"],
                seconds=r.seconds, iterations=m["iterations"], protocol=m["protocol"])


def summarise(runs, alphas, n, records=None):
    """The table of paired runs (text) and the pairs; appends one dict a row to `records` if given."""
    rows, pairs = [], {}
    for a in alphas:
        got = {(int(r["seed"]), r["verdicts"]): r for r in runs
               if float(r["alpha"]) == a and int(r["n"]) == n}
        seeds = sorted(s for s, v in got if v == "quick" and (s, "strict") in got)
        if not seeds:
            continue
        q = [got[(s, "quick")] for s in seeds]
        st = [got[(s, "strict")] for s in seeds]
        pq = np.array([float(r["phi_j"]) for r in q])
        ps = np.array([float(r["phi_j"]) for r in st])
        pairs[a] = (pq, ps)

        d = (ps - pq) / pq
        rows.append([a, len(seeds), f"{pq.mean():.4f}", f"{ps.mean():.4f}",
                     f"{100 * d.mean():+.2f} +- {100 * d.std(ddof=1) / math.sqrt(len(d)) if len(d) > 1 else 0:.2f}",
                     f"{pq.mean() * (a - 1):.3f} / {ps.mean() * (a - 1):.3f}", fits(q), fits(st),
                     f"{mean(q, 'contact_number'):.2f} / {mean(st, 'contact_number'):.2f}",
                     f"{np.median([float(r['force_balance']) for r in q]):.1e} / "
                     f"{np.median([float(r['force_balance']) for r in st]):.1e}",
                     f"{mean(st, 'undecided'):.1f}",
                     f"{mean(q, 'seconds'):.0f} / {mean(st, 'seconds'):.0f}"])
        if records is not None:
            records.append(dict(
                alpha=a, n=n, seeds=len(seeds), phi_j_quick=float(pq.mean()), phi_j_strict=float(ps.mean()),
                diff_pct=100 * float(d.mean()),
                diff_err_pct=100 * float(d.std(ddof=1)) / math.sqrt(len(d)) if len(d) > 1 else 0.0,
                phi_alpha_minus_1_quick=float(pq.mean()) * (a - 1), phi_alpha_minus_1_strict=float(ps.mean()) * (a - 1),
                fits_quick=fits(q), fits_strict=fits(st), z_quick=mean(q, "contact_number"),
                z_strict=mean(st, "contact_number"),
                force_balance_quick=float(np.median([float(r["force_balance"]) for r in q])),
                force_balance_strict=float(np.median([float(r["force_balance"]) for r in st])),
                undecided_strict=mean(st, "undecided"), s_per_run_quick=mean(q, "seconds"),
                s_per_run_strict=mean(st, "seconds")))
    header = ["alpha", "seeds", "phi_J quick", "phi_J strict", "strict - quick (%)", "phi (alpha-1) q / s",
              "fits quick", "fits strict", "z q / s", "force balance q / s (median)", "undecided (strict)",
              "s/run q / s"]
    return table(rows, header), pairs


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--alphas", default="8,16,32")
    p.add_argument("--n", type=int, default=512)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--verdicts", default="quick,strict", help="which of quick, strict to run")
    p.add_argument("--table-only", action="store_true")
    p.add_argument("--record", action="store_true", help="append the table to results/sim_verdicts.csv without new runs")
    args = p.parse_args()
    alphas = [float(a) for a in args.alphas.split(",")]
    done = {(float(r["alpha"]), int(r["n"]), int(r["seed"]), r["verdicts"]) for r in load_runs(RUNS)}
    kinds = [k.strip() for k in args.verdicts.split(",")]
    todo = [(a, args.n, s, k == "strict") for a in alphas for s in range(args.seeds) for k in kinds
            if (a, args.n, s, k) not in done]
    ran = bool(todo and not args.table_only)
    if ran:
        if args.jobs > 1:
            os.environ["NUMBA_NUM_THREADS"] = "1"
        # longest first, so the two workers finish together
        todo.sort(key=lambda t: (-t[0], not t[3]))
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            futures = {pool.submit(one_run, *t): t for t in todo}
            for f in as_completed(futures):
                row = f.result()
                append_run(RUNS, FIELDS, row)
                print(f"  done alpha {row['alpha']:g} seed {row['seed']} {row['verdicts']}: phi_J {row['phi_j']:.5f} "
                      f"({row['seconds']:.0f} s)", flush=True)
    records = []
    text, pairs = summarise(load_runs(RUNS), alphas, args.n, records)
    if ran or args.record:
        record("sim_verdicts", RECORD_FIGURES, records, scene="periodic cube (bulk), paired starts",
               options=f"FIRE, protocol 4, verdicts {args.verdicts}")
    print(f"\nQuick against strict verdicts, periodic box, N = {args.n} ({machine()})\n")
    print(text)
    if pairs:
        plot_paired(pairs, OUT / "verdicts.png", ("quick", "strict"))
        print(f"\nwrote {OUT / 'verdicts.png'}")


if __name__ == "__main__":
    main()
