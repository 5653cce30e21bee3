"""``xraypack render``: draw the rods of a rod table in 3D."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

from ..errors import InputError

if TYPE_CHECKING:
    import argparse

HELP = "draw the rods of a rod table in 3D, off screen, to PNG (or write them as a .vtp/.vtk mesh)"
DESCRIPTION = """Draw every rod of a rod table in 3D (cylinders, or capsules for
spherocylinders, of their true size) inside a translucent container, off screen
to a PNG file, or in an interactive window with --show. With -o RODS.vtp (or
.vtk) the rods are written as one PolyData for ParaView or PyVista instead,
with per-rod cell data (id, axis, length, diameter and the table's numeric
columns such as quality); this needs no OpenGL.

Colourings: uz (|u_z|, 0 horizontal .. 1 vertical), direction (|u_x|,|u_y|,|u_z|
as RGB), height (z of the centre), label (one colour per rod id), none, or the
name of any extra per-rod column of the table.

The memory the rods' mesh needs (it grows with --resolution) is estimated
first; more than --max-memory (or than the memory available) is refused before
anything is built. Rods far outside the container (more than ten container
sizes away) are left out of the picture with a warning.

Exit status 3 if off-screen rendering does not work on this machine (on
Debian/Ubuntu install libegl1 and libgl1-mesa-dri)."""


def _size(text: str) -> tuple[int, int]:
    parts = text.lower().replace("x", ",").split(",")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise InputError(f"--size: expected W,H in pixels (e.g. 800,800), got {text!r}") from None
    return w, h


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``xraypack render`` to `parser`.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    """
    parser.add_argument("rods", help="rod table (CSV)")
    parser.add_argument("-o", "--output", help="PNG file to write, or a .vtp/.vtk mesh (required unless --show)")
    parser.add_argument("--color-by", default="uz",
                        help="uz, direction, height, label, none, or a column name (default: uz)")
    parser.add_argument("--camera", default="oblique", choices=("oblique", "top", "side"),
                        help="camera preset (default: oblique)")
    parser.add_argument("--cutaway", action="store_true", help="hide rods with y < 0 to see inside")
    parser.add_argument("--no-container", action="store_true", help="do not draw the container")
    parser.add_argument("--size", default="800,800", help="image size W,H in pixels (default: 800,800)")
    parser.add_argument("--resolution", type=int, default=None,
                        help="points around each rod, 3 to 4096 (default: 16 up to 10000 rods, 8 beyond)")
    parser.add_argument("--show", action="store_true", help="open an interactive window (needs a display)")
    parser.add_argument("--max-memory", metavar="SIZE", default=None,
                        help="refuse a mesh needing more memory than this, e.g. 8G or 500M "
                             "(default: the memory available now)")


def run(args: argparse.Namespace) -> int:
    """Run ``xraypack render``: draw the rods to a PNG file, save them as a mesh, or show them.

    Parameters
    ----------
    args : argparse.Namespace
        The arguments of :func:`add_arguments`.

    Returns
    -------
    int
        Exit status: 0, or 3 when no OpenGL rendering is available.

    Raises
    ------
    InputError
        If no output is given, its suffix is not .png, .vtp or .vtk, or an option or the rod table is unusable.
    """
    from .. import render
    from ..memory import parse_memory
    from ..rodtable import read_rod_table

    if not args.output and not args.show:
        raise InputError("-o/--output: give a PNG file name to write (or --show for a window)")
    from ..outputs import check_outputs

    check_outputs({"-o": args.output}, {"the input rod table": args.rods})
    if args.output and not args.output.lower().endswith((".png",) + render.MESH_SUFFIXES):
        raise InputError(f"-o {args.output}: expected a .png image, or a .vtp or .vtk mesh")
    size = _size(args.size)
    if args.resolution is not None:
        render.glyph_size("cylinder", args.resolution)  # 3 to MAX_RESOLUTION, before reading anything
    max_memory = None if args.max_memory is None else parse_memory(args.max_memory)
    table = read_rod_table(args.rods)
    opts = dict(color_by=args.color_by, camera=args.camera, cutaway=args.cutaway,
                container=not args.no_container, window_size=size, resolution=args.resolution,
                max_memory=max_memory)
    if args.output and args.output.lower().endswith(render.MESH_SUFFIXES):
        print(render.save_rods_mesh(table, args.output, resolution=args.resolution, max_memory=max_memory))
        if not args.show:
            return 0
        args.output = None
    try:
        if args.output:
            path = render.render_png(table, args.output, **opts)
            print(path)
        if args.show:
            render.plot_rods(table, off_screen=False, **opts).show()
    except render.RenderingUnavailable as err:
        sys.stderr.write(f"xraypack render: error: {err}\n")
        return 3
    return 0
