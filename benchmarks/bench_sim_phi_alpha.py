"""Bulk phi_J against aspect ratio in the periodic box, beside the literature.

    nice -n 10 python benchmarks/bench_sim_phi_alpha.py [--seeds 5] [--jobs 2] [--budget 5400]

Runs alpha = 1, 1.25, 1.35, 1.5, 1.75, 2, 4, 8, 16, 32 in a periodic cube with the N
below: N >= 1000 everywhere, and at alpha >= 16 enough rods that the box is
at least about twice the rod length at jamming (so no rod meets its own image
and the box holds several rod lengths of bulk). Every finished run is
appended to ``benchmarks/results/phi_alpha_runs_v4.csv`` and skipped when the script
is run again (so a long benchmark can be done in pieces); the table is made
from all the runs in that file with the N asked for. Prints the table, the
annealed runs of ``bench_sim_anneal.py`` beside it, and the four bulk
targets for both (the maximum: the vertex of the parabola through the highest
alpha and its two neighbours), and writes ``benchmarks/out/phi_alpha.png``.
When it made new runs (or with ``--record``) it appends both tables to
``benchmarks/results/sim_phi_alpha.csv`` (one row per protocol and alpha) and
the targets to ``sim_targets.csv`` (``results_csv.py``).
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

from bench_sim_common import append_run, load_runs, LITERATURE, OUT, ROOT, box_for, machine, table
from results_csv import record

#: The figures of results/sim_phi_alpha.csv (protocol: quench, or annealed K = 3).
BULK_FIGURES = ["protocol", "alpha", "n", "seeds", "phi_j", "stderr", "phi_j_alpha_minus_1", "z", "median_delta",
                "fits_ok", "L_over_box", "s_per_run"]
#: The figures of results/sim_targets.csv.
TARGET_FIGURES = ["target", "protocol", "measured", "met"]
BULK_SCENE = "periodic cube (bulk)"

DEFAULT_N = {1.0: 1024, 1.25: 1024, 1.35: 1024, 1.5: 1024, 1.75: 1024, 2.0: 1024, 4.0: 1024, 8.0: 1024, 16.0: 1024, 32.0: 2048}
# one file of runs per protocol version (sim.protocol.PROTOCOL): runs of
# different protocols are never averaged together
PROTOCOL = 4
RUNS = ROOT / "benchmarks" / "results" / f"phi_alpha_runs_v{PROTOCOL}.csv"
FIELDS = ["alpha", "n", "seed", "phi_j", "phi_j_bisection", "phi_j_fit", "fit_status", "delta",
          "contact_number", "L_over_box", "seconds", "iterations", "minimiser"]


def one_run(alpha: float, n: int, seed: int, minimiser: str) -> dict:
    """Jam one periodic packing; returns a row of FIELDS."""
    import sim

    r = sim.jam(alpha, n, box=box_for(n, alpha), seed=seed, minimiser=minimiser)
    m = r.table.meta
    if m["protocol"] != PROTOCOL:
        raise RuntimeError(f"sim protocol {m['protocol']} is not the benchmark's {PROTOCOL}")
    return dict(alpha=alpha, n=n, seed=seed, phi_j=r.phi_j, phi_j_bisection=r.phi_j_bisection,
                phi_j_fit=m["phi_j_fit"], fit_status=m["fit_status"].split(":")[0], delta=r.delta,
                contact_number=m["contact_number"], L_over_box=m["L_over_box"], seconds=r.seconds,
                iterations=m["iterations"], minimiser=minimiser)


ANNEALED = ROOT / "benchmarks" / "results" / "anneal_runs.csv"  # bench_sim_anneal.py's runs


def annealed_means(k: int = 3) -> dict:
    """alpha -> (mean phi_J, its standard error, N, seeds) of the annealed runs with K = `k`, at the N with most seeds."""
    out = {}
    runs = [r for r in load_runs(ANNEALED) if int(r["anneal"]) == k]
    for a in sorted({float(r["alpha"]) for r in runs}):
        sel = [r for r in runs if float(r["alpha"]) == a]
        counts = Counter(int(r["n"]) for r in sel)
        n = max(counts, key=lambda n: (counts[n], n))  # the N with the most seeds, then the larger
        phis = np.array([float(r["phi_j"]) for r in sel if int(r["n"]) == n])
        err = float(phis.std(ddof=1) / math.sqrt(len(phis))) if len(phis) > 1 else float("nan")
        out[a] = (float(phis.mean()), err, n, len(phis))
    return out


def annealed_records(k: int = 3) -> list[dict]:
    """The annealed rows of results/sim_phi_alpha.csv: per alpha, the runs of
    :func:`annealed_means` (the N with the most seeds) with their z, fits and times."""
    runs = [r for r in load_runs(ANNEALED) if int(r["anneal"]) == k]
    out = []
    for a, (m, e, n, seeds) in sorted(annealed_means(k).items()):
        sel = [r for r in runs if float(r["alpha"]) == a and int(r["n"]) == n]
        fitted = [float(r["delta"]) for r in sel if r["fit_status"].startswith("ok")]
        out.append(dict(protocol=f"annealed K = {k}", alpha=a, n=n, seeds=seeds, phi_j=m, stderr=e,
                        phi_j_alpha_minus_1=m * (a - 1), z=float(np.mean([float(r["contact_number"]) for r in sel])),
                        median_delta=float(np.median(fitted)) if fitted else float("nan"),
                        fits_ok=f"{len(fitted)}/{len(sel)}", s_per_run=float(np.mean([float(r["seconds"]) for r in sel]))))
    return out


def target_rows(quench: dict, annealed: dict) -> list:
    """The four bulk targets against ``alpha -> (phi_J, stderr, N, seeds)`` of each protocol."""

    def sphere(d):
        if 1.0 not in d:
            return "-", "-"
        m, e, n, k = d[1.0]
        return f"{m:.4f} +- {e:.4f} (N {n}, {k} seeds)", "yes" if abs(m - 0.639) <= 0.006 else "no"

    def peak(d):
        small = {a: v for a, v in d.items() if a <= 4.0}
        if len(small) < 3:
            return "-", "-"
        grid = sorted(small)
        i = max(range(len(grid)), key=lambda i: small[grid[i]][0])
        a, m = grid[i], small[grid[i]][0]
        if not 0 < i < len(grid) - 1:
            ok = 1.3 <= a <= 1.6 and 0.69 <= m <= 0.73
            return f"{m:.4f} at alpha {a:g} (the end of the alphas run)", "yes" if ok else "no"
        # the vertex of the parabola through the highest point and its neighbours, and its
        # spread when each phi_J is drawn from its mean and standard error
        three = grid[i - 1:i + 2]
        mean = np.array([small[x][0] for x in three])
        err = np.array([small[x][1] for x in three])
        err = np.where(np.isfinite(err), err, 0.0)

        def vertex(y):
            c = np.polyfit(three, y, 2)
            if c[0] >= 0:  # no maximum between them
                return np.nan, np.nan
            v = -c[1] / (2 * c[0])
            return v, float(np.polyval(c, v))

        a, m = vertex(mean)
        draws = np.array([vertex(mean + err * z) for z in np.random.default_rng(0).standard_normal((2000, 3))])
        lo, hi = np.nanpercentile(draws[:, 0], [16, 84])  # robust: a flat top sends some vertices far
        sa = float(hi - lo) / 2
        where = (f"{m:.4f} at alpha {a:.3f} +- {sa:.3f} (parabola through "
                 f"{', '.join(f'{x:g}' for x in three)}; +- from the seeds' errors)")
        if not 0.69 <= m <= 0.73:
            return where, "no"
        if 1.3 <= a <= 1.6:
            return where, "yes"
        return where, "within its error" if 1.3 - sa <= a <= 1.6 + sa else "no"

    def at(d, alpha, lo, hi, scale):
        if alpha not in d:
            return "-", "-"
        m, e, n, k = d[alpha]
        v, ve = m * scale, e * scale
        return f"{v:.3f} +- {ve:.3f} (N {n}, {k} seeds)", "yes" if lo <= v <= hi else "no"

    rows = []
    for name, f in (("spheres 0.639 +- 0.006", sphere),
                    ("maximum at alpha in [1.3, 1.6], phi in [0.69, 0.73]", peak),
                    ("alpha = 8: phi_J 0.50 +- 0.04", lambda d: at(d, 8.0, 0.46, 0.54, 1.0)),
                    ("alpha = 32: phi_J (alpha - 1) in [4.3, 5.5]", lambda d: at(d, 32.0, 4.3, 5.5, 31.0))):
        rows.append([name, *f(quench), *f(annealed)])
    return rows


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--scale", type=float, default=1.0, help="multiply every N")
    p.add_argument("--alphas", type=str, default=",".join(str(a) for a in DEFAULT_N))
    p.add_argument("--jobs", type=int, default=2, help="runs at once (one Numba thread each when > 1)")
    p.add_argument("--minimiser", default="fire", choices=("fire", "cg"))
    p.add_argument("--budget", type=float, default=5400.0, help="stop starting runs after this many seconds")
    p.add_argument("--table-only", action="store_true", help="only print the table of the runs on file")
    p.add_argument("--record", action="store_true",
                   help="append the tables to results/sim_phi_alpha.csv and sim_targets.csv even without new runs")
    args = p.parse_args()
    alphas = [float(a) for a in args.alphas.split(",")]
    n_of = {a: int(DEFAULT_N.get(a, 1024) * args.scale) for a in alphas}
    minimiser = args.minimiser

    done = {(float(r["alpha"]), int(r["n"]), int(r["seed"]), r["minimiser"]) for r in load_runs(RUNS)}
    todo = [(a, n_of[a], s) for s in range(args.seeds) for a in alphas
            if (a, n_of[a], s, minimiser) not in done]
    t0 = time.perf_counter()
    ran = 0
    if todo and not args.table_only:
        if args.jobs > 1:
            os.environ["NUMBA_NUM_THREADS"] = "1"
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            pending = {}
            queue = list(todo)

            def submit():
                if queue and time.perf_counter() - t0 < args.budget:
                    a, n, s = queue.pop(0)
                    pending[pool.submit(one_run, a, n, s, minimiser)] = (a, n, s)

            for _ in range(args.jobs):
                submit()
            while pending:
                fut = next(as_completed(pending))
                a, n, s = pending.pop(fut)
                try:
                    row = fut.result()
                except Exception as err:  # report, keep the others
                    print(f"  alpha {a:g} N {n} seed {s}: FAILED {type(err).__name__}: {err}", flush=True)
                else:
                    append_run(RUNS, FIELDS, row)
                    ran += 1
                    print(f"  alpha {a:g} N {n} seed {s}: phi_J {row['phi_j']:.5f} ({row['fit_status']}) "
                          f"delta {row['delta']:.2f} z {row['contact_number']:.2f} "
                          f"L/box {row['L_over_box']:.2f} {row['seconds']:.0f} s", flush=True)
                submit()

    runs = [r for r in load_runs(RUNS) if r["minimiser"] == minimiser]
    rows = []
    for a in alphas:
        sel = [r for r in runs if float(r["alpha"]) == a and int(r["n"]) == n_of[a]]
        if not sel:
            continue
        phis = np.array([float(r["phi_j"]) for r in sel])
        m = float(phis.mean())
        s = float(phis.std(ddof=1) / math.sqrt(len(phis))) if len(phis) > 1 else float("nan")
        fitted = [float(r["delta"]) for r in sel if r["fit_status"].startswith("ok")]
        fits_ok = len(fitted)
        rows.append([a, n_of[a], len(sel), m, s, m * (a - 1), float(np.mean([float(r["contact_number"]) for r in sel])),
                     float(np.median(fitted)) if fitted else float("nan"), f"{fits_ok}/{len(sel)}",
                     float(np.mean([float(r["L_over_box"]) for r in sel])),
                     float(np.mean([float(r["seconds"]) for r in sel])), LITERATURE.get(a, "")])
    print(machine(), f"minimiser {minimiser}, protocol v{PROTOCOL}")
    print(table(rows, ["alpha", "N", "seeds", "phi_J", "stderr", "phi_J (alpha-1)", "z", "median delta (fits ok)",
                       "fits ok", "L/box", "s/run", "literature / target"]))
    if not rows:
        return
    quench = {r[0]: (r[3], r[4], r[1], r[2]) for r in rows}
    annealed = annealed_means()
    if annealed:
        print(f"\nAnnealed ({ANNEALED.name}, K = 3, bench_sim_anneal.py): the same starts, shaken and relaxed\n")
        print(table([[a, n, k, m, e, m * (a - 1), LITERATURE.get(a, "")] for a, (m, e, n, k) in sorted(annealed.items())],
                    ["alpha", "N", "seeds", "phi_J", "stderr", "phi_J (alpha-1)", "literature / target"]))
    print("\nThe bulk targets: the quench (this table) and the annealed packings "
          f"({ANNEALED.name}, K = 3, their own N)\n")
    targets = target_rows(quench, annealed)
    print(table(targets, ["target", "quench", "met", "annealed", "met"]))
    if ran or args.record:
        options = f"minimiser {minimiser}, protocol v{PROTOCOL}, quick verdicts"
        bulk = [dict(protocol="quench", alpha=r[0], n=r[1], seeds=r[2], phi_j=r[3], stderr=r[4],
                     phi_j_alpha_minus_1=r[5], z=r[6], median_delta=r[7], fits_ok=r[8], L_over_box=r[9],
                     s_per_run=r[10]) for r in rows]
        record("sim_phi_alpha", BULK_FIGURES, bulk, scene=BULK_SCENE, options=options)
        if annealed:
            record("sim_phi_alpha", BULK_FIGURES, annealed_records(), scene=BULK_SCENE,
                   options=f"{options}, anneal 3 ({ANNEALED.name})")
        record("sim_targets", TARGET_FIGURES,
               [dict(target=t[0], protocol=proto, measured=t[1 + 2 * i], met=t[2 + 2 * i])
                for t in targets for i, proto in enumerate(("quench", "annealed K = 3"))],
               scene=BULK_SCENE, options=options)
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(5, 3.5))
        a = np.array([r[0] for r in rows])
        ax.errorbar(a, [r[3] for r in rows], yerr=[r[4] for r in rows], fmt="o-", label="xraypack sim (box), quench")
        if annealed:
            aa = sorted(annealed)
            ax.errorbar(aa, [annealed[k][0] for k in aa], yerr=[annealed[k][1] for k in aa], fmt="D--", color="C3",
                        label="annealed (K = 3)")
        ax.axhline(0.639, color="gray", ls=":", label="spheres 0.639")
        ax.axhspan(0.695, 0.721, xmin=0.0, xmax=0.2, color="C2", alpha=0.3, label="max 0.695-0.721")
        aa = np.linspace(8, 32, 50)  # the random contact equation holds for long rods
        ax.fill_between(aa, 4.9 / (aa - 1), 5.4 / (aa - 1), color="C1", alpha=0.3, label="phi(alpha-1) = 4.9-5.4")
        ax.set_xscale("log")
        ax.set_ylim(0.0, 0.8)
        ax.set_xlabel("alpha")
        ax.set_ylabel("phi_J")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(OUT / "phi_alpha.png", dpi=120)
    except Exception as err:  # plotting is optional
        print("no plot:", err)


if __name__ == "__main__":
    main()
