"""``xraypack roundtrip``: compare a found rod table with the truth."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import argparse

HELP = "match two rod tables one to one; print recall, precision, errors"
DESCRIPTION = """Match the rods of FOUND.csv to those of TRUTH.csv one to one (Hungarian
assignment on centre distance, pairs closer than the gate, default L/4 of the
true median length) and print recall, precision and the centre, axis, length
and diameter errors (median and 95th percentile)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add the arguments of ``xraypack roundtrip`` to `p`.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The command's parser.
    """
    p.add_argument("truth", help="true rod table")
    p.add_argument("found", help="found rod table (e.g. from xraypack segment)")
    p.add_argument("--gate", type=float, help="largest centre distance of a pair (default L/4)")
    p.add_argument("--voxel-size", type=float, help="also give centre errors in voxels")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace) -> int:
    """Run ``xraypack roundtrip``: match the found rods to the true ones and print the summary.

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
        If ``--voxel-size`` is not a positive length, or a rod table is unusable.
    """
    import json
    import math

    from ..compare import format_summary, match_rods
    from ..rodtable import read_rod_table

    from ..errors import InputError

    if args.voxel_size is not None and not (math.isfinite(args.voxel_size) and args.voxel_size > 0):
        raise InputError(f"--voxel-size: must be a positive length in mm, got {args.voxel_size!r}")
    truth = read_rod_table(args.truth)
    found = read_rod_table(args.found)
    vs = args.voxel_size
    if vs is None:
        try:
            vs = float(found.meta.get("voxel_size"))
        except (TypeError, ValueError):
            vs = None
    s = match_rods(truth, found, gate=args.gate).summary(vs)
    print(json.dumps(s, indent=2) if args.json else format_summary(s, truth.units))
    return 0
