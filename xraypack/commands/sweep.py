"""``xraypack sweep``: many packings as Dask tasks."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import argparse

HELP = "many packings (or scans) as Dask tasks; DIR/summary.csv"
DESCRIPTION = """\
Run every packing of a sweep spec as a task on Dask: a local cluster on this
machine (--workers, loopback only) or an existing cluster (--scheduler ADDRESS).

SPEC.toml lists alpha, radius, height and seeds (lists) and n (an integer or a
list); every combination is one packing, e.g.

    alpha = [4, 8]
    radius = [3.0, 4.5]
    height = [9.0]
    n = 200
    seeds = [0, 1]

Each packing writes DIR/packings/<name>.csv when it finishes; rerunning the
sweep skips packings whose table is already there, so an interrupted sweep
resumes where it stopped. DIR/summary.csv has one row per packing
(alpha,n,radius,height,seed,phi,L,L_over_R,L_over_H,seconds,path) and is what
'xraypack fit' reads; the fits of the summary go to DIR/fit/. Failed packings
are listed in DIR/failures.csv without losing the others (exit status 1).

A spec with 'scans' instead segments many CT stacks, one task each (paths or
globs relative to the spec; options of 'xraypack segment' in a [segment] table):

    scans = ["scans/*.tif"]
    [segment]
    voxel_size = 0.2
    top_cut = 60.0

Tables go to DIR/scans/<name>.csv; DIR/summary.csv has scan,n_rods,phi,
container_radius,container_height,rod_length,rod_diameter,seconds,path.
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the arguments of ``xraypack sweep`` to `p`.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The command's parser.
    """
    p.add_argument("spec", metavar="SPEC.toml", help="the sweep spec")
    p.add_argument("-o", "--output", metavar="DIR", required=True, help="output folder")
    p.add_argument("--workers", type=int, default=2, help="local Dask workers (default 2)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="address of an existing Dask scheduler")
    p.add_argument("--no-fit", action="store_true", help="do not fit the summary at the end")


def run(args: argparse.Namespace) -> int:
    """Run ``xraypack sweep``: every packing of the spec, then ``summary.csv`` and the fit.

    Parameters
    ----------
    args : argparse.Namespace
        The arguments of :func:`add_arguments`.

    Returns
    -------
    int
        Exit status: 0, or 1 if any packing failed.

    Raises
    ------
    InputError
        If the spec or the output folder is unusable.
    """
    from ..outputs import check_folder, check_outputs
    from ..sweep import run_sweep

    check_outputs({"-o": args.output}, {"the sweep spec": args.spec}, folders=("-o",))
    check_folder(args.output, "-o")  # a full disk is found before hours of jams, not after

    result = run_sweep(args.spec, args.output, workers=args.workers, scheduler=args.scheduler,
                       fit=not args.no_fit, progress=lambda s: print(s, file=sys.stderr, flush=True))
    print(f"{len(result.rows)} packings in {result.summary_path} ({result.skipped} were already done, "
          f"{len(result.failures)} failed) in {result.seconds:.1f} s")
    return 1 if result.failures else 0
