"""Error against run time: tolerances, growth steps, N, CG against FIRE, and the
time per force evaluation against N.

    nice -n 10 python benchmarks/bench_sim_cost.py [--part all|tol|growth|n|minimiser|force]

phi_J errors are against the tightest run of the same scene and seed
(phi_tol = 1e-7, or 1e-6), so they measure the protocol's convergence, not
the spread between packings (given as the seed spread). Writes benchmarks/out/cost_*.csv and cost_force.png,
and appends every row to ``benchmarks/results/sim_cost.csv`` (``results_csv.py``; the column ``part``
says which sweep, and each part fills its own columns).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bench_sim_common import OUT, machine, table
from results_csv import record

import sim
from sim.minimise import Tolerances, cg
from sim.protocol import _initial_state
from sim.scene import Scene

SCENE = dict(alpha=2.0, n=64, box=10.0)  # a small bulk packing

#: The figures of results/sim_cost.csv (part: tol, growth, n, minimiser or force).
FIGURES = ["part", "alpha", "n", "phi_tol", "growth", "minimiser", "threads", "phi_j", "error", "seed_spread",
           "delta", "fit", "seconds", "seconds_tight", "seconds_per_rod", "force_evaluations", "pairs_per_rod",
           "ms_per_evaluation", "us_per_rod", "ms_per_rebuild"]
BOX_SCENE = "alpha 2, N 64, periodic box, seed 0"


def records(part, rows, threads=(1,)):
    """The rows of one part as dicts of FIGURES (with their scene)."""
    out = []
    for r in rows:
        if part == "tol":
            out.append(dict(scene=BOX_SCENE, part=part, alpha=2.0, n=64, phi_tol=r[0], phi_j=r[1], error=r[2],
                            seconds=r[3], force_evaluations=r[4]))
        elif part == "growth":
            out.append(dict(scene=BOX_SCENE, part=part, alpha=2.0, n=64, growth=r[0], phi_j=r[1], error=r[2],
                            delta=r[3], fit=r[4], seconds=r[5], force_evaluations=r[6]))
        elif part == "n":
            out.append(dict(scene=f"alpha 2, N {r[0]}, cylinder H = 2R (one number density), seeds 0-1", part=part,
                            alpha=2.0, n=r[0], phi_j=r[1], seed_spread=r[2], error=r[3], seconds=r[4],
                            seconds_per_rod=r[5], seconds_tight=r[6]))
        elif part == "minimiser":
            out.append(dict(scene=f"{r[0]}, seed 0", part=part, minimiser=r[1], phi_j=r[2], delta=r[3], fit=r[4],
                            seconds=r[5], force_evaluations=r[6]))
        elif part == "force":
            for k, t in enumerate(threads):
                ms, us, rebuild = r[3 + 3 * k:6 + 3 * k]
                out.append(dict(scene=f"alpha {r[0]:g}, N {r[1]}, periodic box at 0.6 phi_J", part=part, alpha=r[0],
                                n=r[1], threads=t, pairs_per_rod=r[2], ms_per_evaluation=ms, us_per_rod=us,
                                ms_per_rebuild=rebuild))
    return out


def run(**kw):
    args = dict(SCENE)
    if "radius" in kw or "box" in kw:  # a scene of its own
        args = {"alpha": SCENE["alpha"], "n": SCENE["n"]}
    args.update(kw)
    args.setdefault("minimiser", "fire")
    alpha, n = args.pop("alpha"), args.pop("n")
    t = time.perf_counter()
    r = sim.jam(alpha, n, **args)
    return r, time.perf_counter() - t


def part_tol(seed=0):
    ref, t_ref = run(seed=seed, phi_tol=1e-7)
    rows = [[1e-7, ref.phi_j, 0.0, t_ref, ref.table.meta["force_evaluations"]]]
    for tol in (1e-3, 1e-4, 1e-5, 1e-6):
        r, t = run(seed=seed, phi_tol=tol)
        rows.append([tol, r.phi_j, abs(r.phi_j - ref.phi_j), t, r.table.meta["force_evaluations"]])
    print(table(rows, ["phi_tol", "phi_J", "|error|", "seconds", "force evaluations"]))
    return rows


def part_growth(seed=0):
    ref, _ = run(seed=seed, growth=0.01, phi_tol=1e-6)
    rows = []
    for g in (0.01, 0.03, 0.1, 0.3):
        r, t = run(seed=seed, growth=g)
        rows.append([g, r.phi_j, abs(r.phi_j - ref.phi_j), r.delta, r.table.meta["fit_status"], t,
                     r.table.meta["force_evaluations"]])
    print(f"reference: growth 0.01, phi_tol 1e-6: phi_J = {ref.phi_j:.7f}")
    print(table(rows, ["growth step", "phi_J", "|phi_J - reference|", "delta", "fit", "seconds",
                       "force evaluations"]))
    return rows


def part_n():
    rows = []
    for n, radius, height in ((24, 1.25, 2.5), (48, 1.6, 3.2), (96, 2.0, 4.0), (192, 2.5, 5.0),
                              (384, 3.15, 6.3), (768, 4.0, 8.0)):
        phis, ts = [], []
        for seed in range(2):
            r, t = run(n=n, radius=radius, height=height, seed=seed)
            phis.append(r.phi_j)
            ts.append(t)
        tight, t_tight = run(n=n, radius=radius, height=height, seed=0, phi_tol=1e-6)
        rows.append([n, float(np.mean(phis)), float(np.std(phis)), abs(phis[0] - tight.phi_j),
                     float(np.mean(ts)), float(np.mean(ts)) / n, t_tight])
    print(table(rows, ["N", "phi_J (mean of 2 seeds)", "seed spread", "|seed 0 - its phi_tol 1e-6 run|",
                       "seconds", "seconds per rod", "seconds (phi_tol 1e-6)"]))
    return rows


def part_minimiser():
    rows = []
    for scene in (dict(alpha=1.0, n=8, radius=1.0, height=2.0), dict(alpha=1.0, n=64, box=10.0),
                  dict(alpha=4.0, n=48, radius=1.6, height=3.2), dict(alpha=8.0, n=128, radius=1.0, height=2.0)):
        for m in ("cg", "fire"):
            r, t = run(**scene, seed=0, minimiser=m)
            rows.append([str(scene), m, r.phi_j, r.delta, r.table.meta["fit_status"], t,
                         r.table.meta["force_evaluations"]])
    print(table(rows, ["scene", "minimiser", "phi_J", "delta", "fit", "seconds", "force evaluations"]))
    return rows


def part_force():
    """Time per force evaluation and per neighbour rebuild, on one thread and on all
    (the pair distances and the list search run in ``prange``; the sums do not)."""
    import numba

    most = numba.get_num_threads()
    counts = sorted({1, most})
    rows = []
    for alpha in (1.0, 9.0, 32.0):
        for n in (64, 256, 1024, 4096):
            # a periodic box at phi ~ 0.6 phi_J; skipped where the rods would not fit
            sc = Scene(n, alpha, box=1.0)
            phi = 0.6 * sim.phi_estimate(alpha)
            if 2 * alpha * sc.rod_radius_for(phi) > 0.5:
                continue
            x, u = _initial_state(sc, np.random.default_rng(0))
            sc.set_phi(phi)
            res = cg(sc, x, u, Tolerances(e_stop=1e-16, max_iter=100))
            x, u = res.x, res.u
            sc.energy(x, u)
            row = [alpha, n, None]
            for threads in counts:
                numba.set_num_threads(threads)
                sc.energy(x, u)
                k = max(5, 20000 // n)
                t = time.perf_counter()
                for _ in range(k):
                    sc.energy(x, u)
                dt = (time.perf_counter() - t) / k
                k = max(3, 2000 // n)
                t = time.perf_counter()
                for _ in range(k):
                    sc.neighbours._ref = None
                    sc.neighbours.update(x, u, sc.h, sc.sigma)
                tb = (time.perf_counter() - t) / k
                row[2] = sc.neighbours.npairs / n
                row += [dt * 1e3, dt / n * 1e6, tb * 1e3]
            numba.set_num_threads(most)
            rows.append(row)
    head = ["alpha", "N", "listed pairs per rod"]
    for threads in counts:
        head += [f"ms per force evaluation ({threads} thr)", f"us per rod ({threads} thr)",
                 f"ms per neighbour rebuild ({threads} thr)"]
    print(table(rows, head))
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(5, 3.5))
        for alpha in (1.0, 9.0, 32.0):
            rr = [r for r in rows if r[0] == alpha]
            line, = ax.plot([r[1] for r in rr], [r[4] for r in rr], "o-", label=f"alpha {alpha:g}, 1 thread")
            if len(counts) > 1:
                ax.plot([r[1] for r in rr], [r[7] for r in rr], "s--", color=line.get_color(),
                        label=f"alpha {alpha:g}, {counts[-1]} threads")
        ax.set_xscale("log")
        ax.set_xlabel("N")
        ax.set_ylabel("us per rod per force evaluation")
        ax.legend()
        fig.tight_layout()
        fig.savefig(OUT / "cost_force.png", dpi=120)
    except Exception as err:
        print("no plot:", err)
    return rows


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--part", default="all", choices=("all", "tol", "growth", "n", "minimiser", "force"))
    args = p.parse_args()
    print(machine())
    parts = {"force": part_force, "tol": part_tol, "growth": part_growth, "minimiser": part_minimiser,
             "n": part_n}
    for name, fn in parts.items():
        if args.part in ("all", name):
            print(f"\n## {name}")
            rows = fn()
            if name == "force":
                import numba

                threads = sorted({1, numba.get_num_threads()})
            else:
                threads = (1,)
            record("sim_cost", FIGURES, records(name, rows, threads), options=f"--part {name}, FIRE unless stated")
            np.savetxt(OUT / f"cost_{name}.csv", np.array([[str(v) for v in r] for r in rows]), fmt="%s",
                       delimiter=";")


if __name__ == "__main__":
    main()
