"""``xraypack simulate``: jam N spherocylinders in a cylinder or a periodic cube."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

from ..errors import InputError

if TYPE_CHECKING:
    import argparse

HELP = "jam N spherocylinders in a cylinder or a periodic box"
DESCRIPTION = """\
Jam N frictionless spherocylinders of aspect ratio ALPHA = (l + 2a) / 2a in a
cylinder of radius R and height H (side wall, floor and lid), or in a periodic
cube of side SIZE, and write the rod table (source: simulation, shape:
spherocylinder, phi in its metadata). Rods grow from zero size at fixed ALPHA;
phi_J is bracketed by bisection (jammed: E/N > 1e-16 after relaxation; to
1e-3, then by unloading the jammed state) and refined by fitting
E/N = A (phi - phi_J)^delta to over-compressed states.
Lengths are in arbitrary units unless --units is given. Progress (stage,
phi, E/N) goes to stderr; the summary (L, L/R, L/H, phi_J, delta, contact
number, rigid core, run time) to stdout. A result that may not be jammed
(the phi_J fit failed, or most rods are not held in force balance) is flagged
by a warning on stderr and by jam_status in the table.
The output and the memory the run needs are checked before the jam; more than
--max-memory (or than the memory available) is refused.

example: xraypack simulate --alpha 9 --n 256 --radius 3 --height 9 -o rods.csv
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``xraypack simulate`` to `parser`.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    """
    parser.add_argument("--alpha", type=float, required=True, help="aspect ratio (l + 2a) / 2a, 1 for spheres")
    parser.add_argument("--n", type=int, required=True, help="number of rods")
    parser.add_argument("--radius", type=float, help="cylinder radius R")
    parser.add_argument("--height", type=float, help="cylinder height H")
    parser.add_argument("--periodic", action="store_true", help="a periodic cube instead of a cylinder")
    parser.add_argument("--box", type=float, help="side of the periodic cube (with --periodic)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random start (default 0)")
    parser.add_argument("--minimiser", choices=("cg", "fire"), default="cg",
                        help="energy minimiser (default cg, conjugate gradients, the paper's; fire is "
                             "faster but can stall near jamming and call an unjammed state jammed)")
    parser.add_argument("--phi-tol", type=float, default=None,
                        help="relative width of the jamming bracket (default 1e-4; the fit refines it)")
    parser.add_argument("--strict", action="store_true",
                        help="jammed only on force balance in the bisection (slower; for long rods, "
                             "where a creeping state can look jammed)")
    parser.add_argument("--anneal", type=int, default=0, metavar="K",
                        help="anneal: shake the jammed state up to K times per level and compress while a "
                             "shake unjams it (a tapped packing, denser than the quench; default 0, off)")
    parser.add_argument("--threads", type=int, default=1, metavar="N",
                        help="Numba threads for the pair loops (default 1; the packing does not depend on it; "
                             "more threads than free cores slow it down many times)")
    parser.add_argument("--units", default="arbitrary", help="length unit written to the table")
    parser.add_argument("--allow-spanning", action="store_true",
                        help="allow rods as long as the container (skip the fit check)")
    parser.add_argument("--max-memory", metavar="SIZE", default=None,
                        help="refuse a run needing more memory than this, e.g. 8G or 500M "
                             "(default: the memory available now)")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")
    parser.add_argument("-o", "--output", required=True, help="rod table to write (CSV)")


def _check_args(args):
    if args.periodic:
        if args.box is None:
            raise InputError("--periodic needs --box SIZE")
        if args.radius is not None or args.height is not None:
            raise InputError("--periodic: give --box only, not --radius or --height")
        return {"box": args.box}
    if args.box is not None:
        raise InputError("--box needs --periodic (or give --radius and --height for a cylinder)")
    if args.radius is None or args.height is None:
        raise InputError("give --radius and --height for a cylinder, or --periodic --box SIZE")
    return {"radius": args.radius, "height": args.height}


#: memory of a run: a fixed part (compiled kernels, the energy history) and per rod
#: (its arrays, about 20 listed neighbours and the cell list); measured 1.8 kB per rod at 10^5 rods
RUN_BYTES, ROD_BYTES = 256 * 2**20, 4096


def run(args: argparse.Namespace) -> int:
    """Run ``xraypack simulate``: jam the rods, write the rod table and print its figures.

    Parameters
    ----------
    args : argparse.Namespace
        The arguments of :func:`add_arguments`.

    Returns
    -------
    int
        Exit status 0.

    Raises
    ------
    InputError
        If the geometry options conflict, the output is not a writable .csv file, the run would not fit in memory, or :func:`sim.jam` refuses the options.
    """
    from pathlib import Path

    from ..memory import check_fits, parse_memory
    from ..outputs import check_outputs, check_parent

    geometry = _check_args(args)
    check_outputs({"-o": args.output})
    if not args.output.lower().endswith(".csv"):
        raise InputError(f"-o {args.output}: the rod table must be a .csv file")
    check_parent(Path(args.output), "-o")
    max_memory = None if args.max_memory is None else parse_memory(args.max_memory)
    if args.n > 0:
        check_fits(f"--n {args.n}", RUN_BYTES + ROD_BYTES * float(args.n), max_memory=max_memory,
                   hint="use fewer rods")
    import sim  # imported here so that `xraypack --help` stays instant

    def progress(stage, phi, e_per_n):
        sys.stderr.write(f"  {stage:<12} phi = {phi:.8f}   E/N = {e_per_n:.3e}\n")

    options = {}
    if args.phi_tol is not None:
        options["phi_tol"] = args.phi_tol
    if args.strict:
        options["strict"] = True
    if args.anneal:
        options["anneal"] = args.anneal
    options["threads"] = args.threads
    result = sim.jam(
        args.alpha, args.n, seed=args.seed, minimiser=args.minimiser,
        progress=None if args.quiet else progress, units=args.units,
        allow_spanning=args.allow_spanning, **geometry, **options,
    )
    result.table.write(args.output)
    m = result.table.meta
    lines = [
        f"rods          {args.n}   alpha {args.alpha:g}   seed {args.seed}",
        f"L             {m['L']:.6g} {args.units}",
    ]
    if "L_over_R" in m:
        lines.append(f"L/R, L/H      {m['L_over_R']:.6g}, {m['L_over_H']:.6g}")
    else:
        lines.append(f"L/box         {m['L_over_box']:.6g}")
    lines += [
        f"phi_J         {result.phi_j:.6f}   (bisection {result.phi_j_bisection:.6f}; table phi {m['phi']:.6f})",
        f"delta         {result.delta:.3f}   (fit {m['fit_status']})",
        f"contacts      {m['contact_number']:.3f} per rod ({m['contact_number_pairs']:.3f} between rods)",
        f"rigid core    {100 * m['rigid_core']:.1f} % of the rods, {m['contact_number_core']:.3f} contacts per core rod "
        f"(rattlers removed)",
        f"jam status    {m['jam_status']}",
        f"verdicts      {m['verdicts']}"
        + (f" (force balance); undecided {m['undecided']} (out of iterations, taken as jammed)"
           if m['verdicts'] == "strict" else ""),
    ]
    if m["anneal"]:
        lines.append(f"anneal        {m['anneal']} shakes of {m['anneal_amplitude']:g} diameters per level; "
                     f"climbed {m['anneal_levels']} levels of {m['anneal_step']:g} ({m['shakes']} shakes; "
                     f"undecided {m['undecided']})")
    lines += [
        f"run time      {result.seconds:.1f} s  ("
        + ", ".join(f"{k} {v:.1f} s" for k, v in result.stages.items()) + ")",
        f"wrote         {args.output}",
    ]
    print("\n".join(lines))
    return 0
