"""The simulator's stiff corners: nearly spherical rods, and narrow or tall containers.

    nice -n 10 python benchmarks/bench_sim_stiff.py [--cases alpha,containers] [--jobs 1] [--no-record]

- ``alpha``: N = 150 in a cylinder R = 3, H = 6 at alpha = 1, 1.0001, 1.001,
  1.01 and 1.1: phi_J must leave the sphere value continuously.
- ``containers``: alpha = 4 with N = 60 in R = 3, H = 6 (with FIRE and with
  CG), a narrow cylinder (N = 25, R = 1, H = 4) and a tall narrow column
  (N = 150, R = 1.5, H = 30).
- ``minimiser``: FIRE against CG on the same starts (alpha = 4, N = 60 in
  R = 3, H = 6; alpha = 2, N = 60 in R = 3, H = 6; alpha = 1.5, N = 100 in a
  periodic cube), each result relaxed again by CG (steps of at most 0.01
  diameter) at its own phi: a jammed state keeps its energy (``e_cg_relaxed``
  near ``e_per_n``), an unjammed one loses it by orders of magnitude.
- ``verdicts``: conjugate gradients with quick and with strict verdicts on
  150 rods of alpha 1.0001 and of alpha 4 in R = 3, H = 6 and 60 rods of
  alpha 4 in R = 2, H = 4: the rigid core and ``jam_status`` of each, and
  the E/N of the state written when the run relaxes it again
  (``e_per_n_recheck``; a jammed state keeps most of its energy).

Prints, per run, phi_J, the fit, contacts per rod, the rigid core (share of
the rods held in force balance, :func:`sim.contacts.balanced_core`), the
force balance of the state written, ``jam_status`` and the run time, and
appends the rows to ``benchmarks/results/sim_stiff.csv`` (``results_csv.py``).
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

from bench_sim_common import table
from results_csv import record

FIGURES = ["alpha", "n", "radius", "height", "minimiser", "phi_j", "phi_j_bisection", "fit_status", "delta",
           "z", "z_pairs", "rigid_core_pct", "z_core", "force_balance", "jam_status", "L_over_R", "L_over_H",
           "seconds", "box", "e_per_n", "e_cg_relaxed", "cg_max_move", "force_evaluations", "verdicts",
           "e_per_n_recheck", "seconds_recheck"]
#: (scene, alpha, n, R, H, minimiser[, strict])
CASES = {
    "alpha": [("near spheres", a, 150, 3.0, 6.0, "fire") for a in (1.0, 1.0001, 1.001, 1.01, 1.1)],
    "containers": [("alpha 4 baseline", 4.0, 60, 3.0, 6.0, "fire"), ("alpha 4 baseline", 4.0, 60, 3.0, 6.0, "cg"),
                   ("narrow cylinder", 4.0, 25, 1.0, 4.0, "fire"),
                   ("tall narrow column", 4.0, 150, 1.5, 30.0, "fire")],
    # radius None: a periodic cube of side `height`
    "minimiser": [(scene, alpha, n, r, h, m) for scene, alpha, n, r, h in
                  [("alpha 4 baseline", 4.0, 60, 3.0, 6.0), ("alpha 2 cylinder", 2.0, 60, 3.0, 6.0),
                   ("periodic alpha 1.5", 1.5, 100, None, 5.0)] for m in ("fire", "cg")],
    "verdicts": [(f"{scene}, {'strict' if strict else 'quick'} verdicts", alpha, n, r, h, "cg", strict)
                 for scene, alpha, n, r, h in [("near spheres", 1.0001, 150, 3.0, 6.0),
                                               ("alpha 4, 150 rods", 4.0, 150, 3.0, 6.0),
                                               ("alpha 4, 60 rods", 4.0, 60, 2.0, 4.0)]
                 for strict in (False, True)],
}


def relaxed_again(r, alpha, n, geometry):
    """E/N after a CG relaxation of the result at its own phi (steps <= 0.01 diameter) and the largest move."""
    import numpy as np

    from sim.minimise import Tolerances, cg
    from sim.scene import Scene

    m = r.table.meta
    sc = Scene(n, alpha, **geometry)
    sc.set_phi(m["phi"])
    x, u = r.table.centers, r.table.axes
    res = cg(sc, x, u, Tolerances(e_stop=1e-22, jam_test=False, max_iter=20000), max_step=0.01 * sc.sigma)
    d = x - res.x
    if sc.periodic:
        d -= sc.box * np.round(d / sc.box)
    return res.e_per_n, float(np.max(np.linalg.norm(d, axis=1)) / sc.sigma)


def one_run(case) -> dict:
    import warnings

    import sim

    scene, alpha, n, radius, height, minimiser, *strict = case
    geometry = dict(box=height) if radius is None else dict(radius=radius, height=height)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the doubtful ones are in jam_status
        r = sim.jam(alpha, n, seed=0, minimiser=minimiser, strict=bool(strict and strict[0]), **geometry)
    m = r.table.meta
    again = relaxed_again(r, alpha, n, geometry) if scene in {c[0] for c in CASES["minimiser"]} else ("", "")
    if radius is None:
        geometry = dict(box=height, radius="", height="")
    return dict(scene=scene, alpha=alpha, n=n, **geometry, minimiser=minimiser, phi_j=r.phi_j,
                phi_j_bisection=r.phi_j_bisection, fit_status=m["fit_status"].split(":")[0], delta=r.delta,
                z=m["contact_number"], z_pairs=m["contact_number_pairs"], rigid_core_pct=100 * m["rigid_core"],
                z_core=m["contact_number_core"], force_balance=m["force_balance"],
                jam_status=m["jam_status"].split(":")[0], L_over_R=m.get("L_over_R", ""),
                L_over_H=m.get("L_over_H", ""), seconds=r.seconds, e_per_n=m["e_per_n"], e_cg_relaxed=again[0],
                cg_max_move=again[1], force_evaluations=m["force_evaluations"], verdicts=m["verdicts"],
                e_per_n_recheck=m["e_per_n_recheck"], seconds_recheck=m["seconds_recheck"])


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--cases", default="alpha,containers", help="comma-separated: " + ", ".join(CASES))
    p.add_argument("--jobs", type=int, default=1, help="runs in parallel (one process each)")
    p.add_argument("--no-record", action="store_true", help="print only; do not append to results/sim_stiff.csv")
    args = p.parse_args()
    cases = [c for name in args.cases.split(",") for c in CASES[name.strip()]]
    with ProcessPoolExecutor(max_workers=max(args.jobs, 1)) as pool:
        rows = list(pool.map(one_run, cases))
    header = ["scene", "alpha", "N", "R", "H", "minimiser", "phi_J", "fit", "z", "core %", "z core",
              "force bal.", "jam status", "E/N", "E/N CG again", "moved", "E/N recheck", "s"]
    print(table([[r["scene"], f"{r['alpha']:g}", r["n"], r["radius"], r["height"] or r["box"], r["minimiser"],
                  f"{r['phi_j']:.4f}", r["fit_status"], f"{r['z']:.2f}", f"{r['rigid_core_pct']:.0f}",
                  f"{r['z_core']:.2f}", f"{r['force_balance']:.3g}", r["jam_status"], f"{r['e_per_n']:.2g}",
                  "" if r["e_cg_relaxed"] == "" else f"{r['e_cg_relaxed']:.2g}",
                  "" if r["cg_max_move"] == "" else f"{r['cg_max_move']:.4f}", f"{r['e_per_n_recheck']:.2g}",
                  f"{r['seconds']:.0f}"]
                 for r in rows], header))
    if not args.no_record:
        record("sim_stiff", FIGURES, rows, extend=True)


if __name__ == "__main__":
    main()
