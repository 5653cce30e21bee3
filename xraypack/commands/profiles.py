"""``xraypack profiles``: phi(z), phi(r), S(z), S(r) and the boundary layers of a rod table."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import argparse
    import os

HELP = "phi(z), phi(r), S(z), S(r) and boundary layers of a rod table"
DESCRIPTION = """\
Local packing fraction and orientational order of a rod packing, from its rod
table (written by 'xraypack segment' or 'xraypack simulate').

phi is the volume of rod material (exact cylinder or spherocylinder shape of
every rod, not just its centre) in each bin's region over the region's volume:
  phi(z): slabs of height BIN from the floor, restricted to r < R - 0.3 L;
  phi(r): annuli of width BIN from the axis, restricted to L/2 < z < H - L/2.
S = <(3 cos^2 theta - 1)/2> over the rods whose centre is in the bin, theta the
angle to the vertical: 1 all vertical, 0 isotropic, -1/2 all horizontal.
L is the median rod length; lengths are in the table's units (mm).

Also written: phi/phi_inf against the distance to each wall (side, bottom, top,
nearest) with a stretched-exponential fit, the boundary-layer values delta_L,
delta_phi/phi_inf and C = (delta_L/L)(delta_phi/phi_inf) per layer
(boundary_layers.csv), S against the nearest wall's normal, summary.json, and
PNG plots. phi_inf is phi of the container minus a shell of L/2 at every wall.
A periodic-box table has no walls: only the global phi and S are reported.

Every number comes with its standard error (1 sigma), printed as "+-" and
written in *_err columns and keys. For phi(z), phi(r), phi_inf and the layer
values it is the standard deviation over BOOTSTRAP resamples of the rods
(drawn with replacement, default 200, seeded by --seed: the same command gives
the same errors); each resample is analysed again, fits included. For S it is
the rods' scatter in the bin over sqrt(n), for the global phi the scatter of
the rod volumes (0 for equal rods). Rods are taken as independent: in a jammed
packing the material of a region fluctuates several times less from packing
to packing than that (docs/rod-table.md), so read the phi errors as those of
an estimate from this many independent rods; the slab scatter printed beside
phi_inf keeps the packing's correlations. Segmentation biases are in none.

With --volume SCAN (the scan the table was made from, or rendered to: its
shape and voxel size must be the table's volume_shape and voxel_size, and the
table must give volume_origin), phi(z), phi(r) and phi_inf are also measured
from the grey values alone, without the rods: every voxel's material fraction
(g - air)/(rod - air) with the two levels measured locally in the scan, averaged
over the same regions (columns phi_grey, phi_grey_err; grey_* keys; and
phi_z_grey.png, phi_r_grey.png). Its errors are the scan's noise and the
calibration's. When the two phi_inf differ by more than twice their combined
errors, a line on stderr says so. Method and limits: docs/analysis.md.

Files: DIR/phi_z.csv (z,phi,...,phi_err), phi_r.csv (r,phi,...,phi_err),
S_z.csv (z,S,n,...,S_err), S_r.csv (r,S,n,...,S_err), S_wall.csv,
phi_wall_*.csv (...,phi_over_phi_inf_err), boundary_layers.csv (...,C_err,...),
summary.json, *.png. All are written, or none.

example:
  xraypack profiles rods.csv -o profiles/ --bin 2.5
"""


def _pair(text: str) -> tuple[float, float]:
    import argparse

    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers 'Z0,Z1', got {text!r}") from None
    return a, b


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``xraypack profiles`` to `parser`.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    """
    parser.add_argument("rods", metavar="RODS.csv", help="rod table (format: docs/rod-table.md)")
    parser.add_argument("-o", "--output", metavar="DIR", required=True, help="output folder (created if needed)")
    parser.add_argument("--bin", type=float, metavar="MM", help="bin width in the table's units (default L/10)")
    parser.add_argument("--r-max", type=float, metavar="MM",
                        help="phi(z) and top/bottom layers use only r < R_MAX (default R - 0.3 L)")
    parser.add_argument("--z-range", type=_pair, metavar="Z0,Z1",
                        help="phi(r) and the side layer use only Z0 < z < Z1 (default L/2,H-L/2)")
    parser.add_argument("--volume", metavar="SCAN",
                        help="the scan of the table: add the grey-value phi(z), phi(r) and phi_inf")
    parser.add_argument("--bulk-margin", type=float, metavar="MM",
                        help="phi_inf is phi farther than this from every wall (default L/2)")
    parser.add_argument("--accuracy", type=int, metavar="N", default=None,
                        help="quadrature planes across each rod (default 16; more is slower and more exact)")
    parser.add_argument("--bootstrap", type=int, metavar="N", default=None,
                        help="bootstrap resamples of the rods for the errors (default 200; 0: none, then only "
                             "the errors of S and of the global phi, and the slab error of phi_inf)")
    parser.add_argument("--seed", type=int, metavar="S", default=None, help="seed of the resamples (default 0)")
    parser.add_argument("--print-bins", action="store_true",
                        help="also print every bin of phi(z), phi(r), S(z) and S(r) with its error")
    parser.add_argument("--no-plots", action="store_true", help="write the CSV and JSON files only")


def check_output_folder(path: str | os.PathLike, what: str) -> None:
    """Fail early, before any computation, if `path` cannot become an output folder.

    Parameters
    ----------
    path : str or os.PathLike
        The output folder (it may not exist yet).
    what : str
        How the folder is named in the message.

    Raises
    ------
    InputError
        If `path` exists and is not a folder, its parent is not an existing
        folder, or the folder that would hold it is not writable.
    """
    import os
    from pathlib import Path

    from ..errors import InputError

    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise InputError(f"{what} {path}: exists and is not a folder")
        target = path
    else:
        target = path.parent if str(path.parent) else Path(".")
        if not target.is_dir():
            raise InputError(f"{what} {path}: {target} is not an existing folder")
    if not os.access(target, os.W_OK):
        raise InputError(f"{what} {path}: folder {target} is not writable")


#: The analyser's keywords and the options that give them.
OPTIONS = {"bin": "--bin", "z_range": "--z-range", "bulk_margin": "--bulk-margin"}


def _named(err: Exception) -> str:
    """The message of an analyser error, with the keyword it starts with replaced by its option."""
    text = str(err)
    key, sep, rest = text.partition(":")
    return f"{OPTIONS[key]}:{rest}" if sep and key in OPTIONS else text


def _pm(value, err, fmt: str = ".6g", efmt: str = ".2g") -> str:
    """``value +- err``, or the value alone when the error is unknown (:func:`~xraypack.report.error_text`)."""
    from ..report import error_text

    text = f"{value:{fmt}}"
    e = None if err is None else error_text(float(value), float(err), efmt)
    if e is None:
        return text
    return f"{text} {e}" if e.startswith("(") else f"{text} +- {e}"


def _print_bins(a) -> None:
    L = a.L
    for name, coord, what in (("phi_z", "z", "phi"), ("phi_r", "r", "phi"), ("S_z", "z", "S"), ("S_r", "r", "S")):
        p = a.profiles[name]
        err = p.err if p.err is not None else [None] * len(p.value)
        print(f"{name}: {coord}/L, {what} +- standard error" + (", rods" if p.n is not None else ""))
        for k, (x, v, e) in enumerate(zip(p.centers / L, p.value, err)):
            tail = f"  {p.n[k]}" if p.n is not None else ""
            print(f"  {x:8.4g}  {_pm(v, e, '.5g'):>22}{tail}")


def run(args: argparse.Namespace) -> int:
    """Run ``xraypack profiles``: analyse a rod table, write the outputs and print the figures.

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
        If an option, the rod table, the volume or the output folder is unusable.
    """
    import warnings

    from ..analyse import analyse
    from ..analyse.geometry import DEFAULT_N_ETA, check_accuracy
    from ..analyse.greylevels import REACH_SIGMAS
    from ..analyse.greyphi import grey_for_analysis, read_scan_for_table, thin_rods_of_table
    from ..analyse.uncertainty import DEFAULT_N_BOOT, DEFAULT_SEED
    from ..errors import InputError
    from ..rodtable import read_rod_table

    from ..outputs import check_outputs

    check_outputs({"-o": args.output}, {"the input rod table": args.rods, "the volume": args.volume},
                  folders=("-o",))
    check_output_folder(args.output, "output folder")
    n_eta = DEFAULT_N_ETA if args.accuracy is None else args.accuracy
    try:
        check_accuracy(n_eta)
    except InputError as err:
        raise InputError(f"--accuracy {args.accuracy}: {err}") from None
    table = read_rod_table(args.rods)
    scan = read_scan_for_table(table, args.volume) if args.volume is not None else None
    try:
        a = analyse(table, bin=args.bin, r_max=args.r_max, z_range=args.z_range, bulk_margin=args.bulk_margin,
                    n_eta=n_eta, n_boot=DEFAULT_N_BOOT if args.bootstrap is None else args.bootstrap,
                    seed=DEFAULT_SEED if args.seed is None else args.seed, where=f"rod table {args.rods}")
    except InputError as err:
        raise InputError(_named(err)) from None
    if scan is not None:
        a.grey = grey_for_analysis(a, *scan, table=table, where=f"volume {args.volume}")
    a.write(args.output, plots=not args.no_plots)
    for w in a.warnings:
        warnings.warn(w, stacklevel=1)
    thin = thin_rods_of_table(table) if a.grey is not None else None
    if thin:
        warnings.warn(f"grey-value phi: {thin}: its rod level is read through the rods' image (their PSF width "
                      "blur_sigma_rods_vox), so it checks where the material lies, not the rod level "
                      "(docs/analysis.md)", stacklevel=1)
    elif a.grey is not None and a.grey.levels.reach_factor < REACH_SIGMAS[0]:
        warnings.warn(f"grey-value phi: pure rod and air voxels were found only {a.grey.levels.reach_factor:g} PSF "
                      "widths from the other material (the blur is wide for the rods), so the rod level is low "
                      "and the grey-value phi biased high (docs/analysis.md)", stacklevel=1)
    s = a.summary()
    u = table.units
    how = (f"{s['bootstrap_resamples']} bootstrap resamples of the rods, seed {s['bootstrap_seed']}"
           if s["bootstrap_resamples"] else "no bootstrap")
    print(f"rods            {s['n_rods']}")
    print(f"L (median)      {s['L']:.6g} {u}   bin {s['bin']:.6g} {u}")
    print(f"errors          +- one standard error ({how}; S: bin statistics)")
    print(f"phi (global)    {_pm(s['phi'], s['phi_err'])}")
    print(f"S (global)      {_pm(s['S'], s['S_err'])}")
    if not a.has_walls:
        print("periodic box: no walls, so no profiles or boundary layers")
        return 0
    slabs = "" if s["phi_inf_err_slabs"] is None else "; error: scatter over slabs of height L"
    if s.get("phi_inf_err_bootstrap") is not None:
        slabs += f"; bootstrap over rods +- {s['phi_inf_err_bootstrap']:.2g}"
    if a.window is not None and not any(a.walls.values()):
        # no wall bounds the region: phi_inf is phi of the whole region, no shell left out
        print(f"phi_inf         {_pm(s['phi_inf'], s['phi_inf_err'])}   (over the whole region: {s['note']}{slabs})")
        return _tail(a, args, table)
    print(f"phi_inf         {_pm(s['phi_inf'], s['phi_inf_err'])}   "
          f"(farther than {s['bulk_margin']:.4g} {u} from every wall{slabs})")
    if not a.has_side_wall:
        print(f"skipped         {s['note']}")
    print(f"{'layer':<8} {'delta_L/L':>20} {'dphi/phi_inf':>20} {'C':>20} {'C_excess':>20}  delta_L from")
    for name in ("side", "bottom", "top", "nearest"):
        if name not in a.layers:
            continue
        p = f"{name}_"
        cells = [_pm(s[p + k], s.get(p + k + "_err"), ".4g", ".2g")
                 for k in ("delta_L_over_L", "delta_phi_over_phi_inf", "C", "C_excess")]
        print(f"{name:<8} " + " ".join(f"{c:>20}" for c in cells) + f"  {s[p + 'delta_L_from']}")
    return _tail(a, args, table)


def _tail(a, args, table) -> int:
    """The grey-value lines, the bins (``--print-bins``) and the closing line on stderr."""
    from ..analyse.greyphi import disagreement

    if a.grey is not None:
        g = a.grey
        slabs = "" if g.phi_inf_err_slabs is None else f"; slab scatter +- {g.phi_inf_err_slabs:.2g}"
        print(f"grey values     phi {_pm(g.phi, g.phi_err)}   phi_inf {_pm(g.phi_inf, g.phi_inf_err)}   "
              f"(errors: noise and calibration{slabs})")
        line = disagreement(a)
        if line:
            print(f"xraypack profiles: {line}", file=sys.stderr)
    if args.print_bins:
        _print_bins(a)
    print(f"xraypack profiles: {table.n} rods ({table.shape}) from {args.rods}; written to {args.output}",
          file=sys.stderr)
    return 0
