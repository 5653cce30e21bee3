"""Jammed packings in cylinders of several sizes: phi against L/R + L/H (the paper's Fig. phisim).

    nice -n 10 python benchmarks/bench_sim_containers.py [--alphas 4,9,16] [--scale 1] [--workers 2] [--anneal K]

For every alpha, N spherocylinders are jammed in a cylinder with H = 3R for
several N (a larger N gives smaller rods, so a smaller L/R + L/H), each as a
task of ``xraypack sweep`` (so the run resumes where it stopped). The summary
of each alpha is fitted with eq. (fittingold), phi = phi_inf [1 + 2C (L/R + L/H)];
the paper finds C ~ -0.08 for the simulations. Prints a table and writes
benchmarks/out/containers/<alpha>/ (rod tables, summary.csv, fit/) and
benchmarks/out/containers.png; with ``--anneal K`` (annealed packings, see
:func:`sim.jam`), benchmarks/out/containers_anneal<K>/ and containers_anneal<K>.png.
Every packing and every alpha's fit are appended to
``benchmarks/results/sim_containers.csv`` (``results_csv.py``).
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import bench_sim_common  # noqa: F401  (puts the project on sys.path, as for the other benchmarks)
from results_csv import record

#: The figures of results/sim_containers.csv: a packing fills alpha .. seconds, a fit
#: of one alpha's packings (scene "fit ...") alpha, anneal and phi_inf .. wall_s.
FIGURES = ["alpha", "n", "seed", "anneal", "L_over_R_plus_L_over_H", "phi", "seconds", "phi_inf", "phi_inf_err",
           "C", "C_err", "packings", "wall_s"]

OUT = Path(__file__).resolve().parent / "out" / "containers"
#: N per alpha: four container sizes with L/R + L/H from about 1 (alpha 4) or 1.4
#: (alpha 9) or 1.6 (alpha 16) down to 0.55, 0.8 and 1.0 (N ~ alpha-dependent / x^3);
#: the paper's containers reach smaller x, which needs N ~ 10^4 here.
DEFAULT_N = {4.0: [273, 500, 800, 1600], 9.0: [370, 600, 1024, 2000], 16.0: [500, 800, 1200, 2000]}


def main() -> None:
    from xraypack.analyse import fits
    from xraypack.sweep import run_sweep

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--alphas", default="4,9,16")
    p.add_argument("--scale", type=float, default=1.0, help="multiply every N")
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--minimiser", default="fire", choices=("cg", "fire"))
    p.add_argument("--anneal", type=int, default=0, help="shakes per level (0: the quench)")
    args = p.parse_args()
    out = OUT.with_name(f"containers_anneal{args.anneal}") if args.anneal else OUT
    rows = []
    for alpha in (float(a) for a in args.alphas.split(",")):
        ns = [max(2, int(round(n * args.scale))) for n in DEFAULT_N.get(alpha, [64, 128, 256])]
        folder = out / f"alpha{alpha:g}"
        folder.mkdir(parents=True, exist_ok=True)
        spec = folder / "spec.toml"
        spec.write_text(f"alpha = [{alpha}]\nradius = [1.0]\nheight = [3.0]\nn = {ns}\n"
                        f"seeds = {list(range(args.seeds))}\nminimiser = '{args.minimiser}'\nanneal = {args.anneal}\n")
        t0 = time.perf_counter()
        res = run_sweep(spec, folder, workers=args.workers, fit=True,
                        progress=lambda s: print(s, flush=True))
        wall = time.perf_counter() - t0
        fit = None
        if len(res.rows) >= 3:
            fit = fits.fit_phi_file(res.summary_path, model="iso")[0]
        for r in sorted(res.rows, key=lambda r: r["n"]):
            x = r["L_over_R"] + r["L_over_H"]
            rows.append((alpha, r["n"], r["seed"], r["phi"], x, r["seconds"]))
            print(f"alpha {alpha:g}  N {r['n']:5d}  L/R+L/H {x:.3f}  phi {r['phi']:.4f}  {r['seconds']:.0f} s")
        options = f"minimiser {args.minimiser}, anneal {args.anneal}, workers {args.workers}"
        record("sim_containers", FIGURES, [dict(
            scene=f"cylinder H = 3R, N {r['n']}", alpha=alpha, n=r["n"], seed=r["seed"], anneal=args.anneal,
            L_over_R_plus_L_over_H=r["L_over_R"] + r["L_over_H"], phi=r["phi"], seconds=r["seconds"])
            for r in sorted(res.rows, key=lambda r: r["n"])], options=options)
        if fit is not None:
            (pi, pe), (c, ce) = fit.params["phi_inf_iso"], fit.params["C_iso"]
            record("sim_containers", FIGURES, [dict(
                scene="fit phi = phi_inf [1 + 2C (L/R + L/H)] over the sizes (H = 3R)", alpha=alpha,
                anneal=args.anneal, phi_inf=pi, phi_inf_err=pe, C=c, C_err=ce, packings=len(res.rows), wall_s=wall)],
                options=options)
            print(f"alpha {alpha:g}: phi_inf = {pi:.4f} +- {pe:.4f}, C = {c:.3f} +- {ce:.3f} "
                  f"({len(res.rows)} packings, {wall:.0f} s wall)")
        for name, err in res.failures.items():
            print(f"alpha {alpha:g}: {name} failed: {err.splitlines()[-1]}")
    with open(out / "containers.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("alpha", "n", "seed", "phi", "L_over_R_plus_L_over_H", "seconds"))
        w.writerows(rows)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.6))
    for alpha in sorted({r[0] for r in rows}):
        pts = [(r[4], r[3]) for r in rows if r[0] == alpha]
        ax.plot(*zip(*pts), "o", label=f"alpha = {alpha:g}")
    ax.set_xlabel("L/R + L/H")
    ax.set_ylabel("phi")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out.parent / f"{out.name}.png", dpi=120)
    print(f"wrote {out / 'containers.csv'} and {out.parent / (out.name + '.png')}")


if __name__ == "__main__":  # the guard Dask's local cluster needs
    main()
