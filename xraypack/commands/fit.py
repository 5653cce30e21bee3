"""``xraypack fit``: the boundary-layer model phi(R, H) fitted to packing fractions."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import argparse

HELP = "fit the boundary-layer model phi(R, H) to packing fractions"
DESCRIPTION = """\
Fit the boundary-layer model of Freeman et al. (2019) to packing fractions
measured (or simulated) in containers of several radii R and heights H:

  phi = phi_inf [1 + 2 C_R L/R + (C_T + C_B) L/H]         (eq. fitting)

in the paper's two steps: a weighted line phi against L/R at each H, then the
intercepts against L/H (intercept phi_inf, slope phi_inf (C_T + C_B)); C_R
comes from the mean slope. Also the single-variable fit

  phi = phi_inf_iso [1 + 2 C_iso (L/R + L/H)]             (eq. fittingold)

PHI.csv has columns L,R,H,phi (a sweep's summary.csv with radius,height works
too), optionally phi_std or phi_err (the points' standard errors, 1 sigma,
e.g. phi_err of 'xraypack profiles'; used as weights 1/phi_std^2 and taken as
absolute) and alpha (one fit per aspect ratio). Without them every point
weighs the same and the noise is estimated from the scatter about the lines.
Standard errors (1 sigma) of the parameters are propagated from every point
through both steps; the reduced chi^2 says whether the given errors match
the scatter. The two-step fit needs at least two heights; --model iso fits
eq. fittingold alone.

Files: DIR/fit.csv (alpha,parameter,value,stderr with parameters phi_inf,
C_R, C_T_plus_C_B, phi_inf_iso, C_iso), DIR/fit_lines.csv (per-H lines) and
PNG plots. All are written, or none.

example:
  xraypack fit phi.csv -o fit/
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``xraypack fit`` to `parser`.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    """
    parser.add_argument("table", metavar="PHI.csv", help="packing fractions: columns L,R,H,phi[,phi_std or phi_err][,alpha]")
    parser.add_argument("-o", "--output", metavar="DIR", required=True, help="output folder (created if needed)")
    parser.add_argument("--model", choices=("both", "two-step", "iso"), default="both",
                        help="which fits to make (default both)")
    parser.add_argument("--no-plots", action="store_true", help="write the CSV files only")


def run(args: argparse.Namespace) -> int:
    """Run ``xraypack fit``: fit the model to ``PHI.csv`` and write ``fit.csv``, ``fit_lines.csv`` and the plots.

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
        If the input table or the output folder is unusable, or the data cannot determine a fit.
    """
    from ..analyse.fits import fit_phi_file, format_table, write_fits
    from .profiles import check_output_folder

    from ..outputs import check_outputs

    check_outputs({"-o": args.output}, {"the input table": args.table}, folders=("-o",))
    check_output_folder(args.output, "output folder")
    fits = fit_phi_file(args.table, model=args.model)
    write_fits(fits, args.output, plots=not args.no_plots)
    print(format_table(fits))
    print(f"written to {args.output}", file=sys.stderr)
    return 0
