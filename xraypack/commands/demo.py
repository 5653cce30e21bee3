"""``xraypack demo``: the main job on the bundled sample volume, with report.html."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import argparse

HELP = "the main job on the bundled sample volume, end to end, with report.html"
DESCRIPTION = """Run the whole pipeline on the bundled sample volume: segment the scan into a
rod table, compute the profiles and boundary layers, draw the rods in 3D, draw
the segmentation check figure, compare the rods found with the sample's true
rods, and write DIR/report.html with every figure, the summary numbers, the
time per stage and the command lines that reproduce each output.

Progress goes to stderr; the report's path to stdout. Exit status 1 if a stage
did not run (the report says which and why)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``xraypack demo`` to `parser`.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    """
    parser.add_argument("-o", "--output", default="demo_out", help="output folder (default: demo_out)")
    parser.add_argument("--no-render", action="store_true", help="skip the 3D pictures (no OpenGL needed)")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")


def run(args: argparse.Namespace) -> int:
    """Run ``xraypack demo``: the whole pipeline on the bundled sample volume.

    Parameters
    ----------
    args : argparse.Namespace
        The arguments of :func:`add_arguments`.

    Returns
    -------
    int
        Exit status: 0, or 1 if a stage did not run (the report says which).

    Raises
    ------
    InputError
        If the output folder cannot be written.
    """
    from ..demo import DemoIncomplete, run_demo
    from ..outputs import check_outputs

    check_outputs({"-o": args.output}, folders=("-o",))

    progress = None if args.quiet else (lambda m: (sys.stderr.write(f"demo: {m}\n"), sys.stderr.flush()))
    try:
        result = run_demo(args.output, progress=progress, render=not args.no_render)
    except DemoIncomplete as err:
        sys.stderr.write(f"xraypack demo: error: {err}\n")
        print(err.report)
        return 1
    print(result.report)
    return 0
