"""The ``xraypack`` command line.

One entry point with a sub-command per pipeline stage. Each sub-command
lives in ``xraypack/commands/<name>.py`` with ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``; only the module of the
command being run is imported, so ``xraypack --help`` is instant.

Bad input raises :class:`xraypack.errors.InputError`; it is printed here as one
line on stderr and the exit status is 2. So is a write that fails for want of
room or permission (:func:`xraypack.outputs.write_error`). Ctrl-C is
"interrupted" and 130, also when a compiled loop hands it back wrapped in a
``SystemError``; stdout closed early (``xraypack ... | head -1``) ends quietly
with 141, as a process killed by SIGPIPE does.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings

from . import __version__
from .errors import InputError

#: name -> (module, one-line help)
COMMANDS = {
    "segment": ("xraypack.commands.segment", "reconstruct every rod of a CT volume; write the rod table"),
    "profiles": ("xraypack.commands.profiles", "phi(z), phi(r), S(z), S(r) and boundary layers of a rod table"),
    "fit": ("xraypack.commands.fit", "fit the boundary-layer model phi(R, H) to packing fractions"),
    "synth": ("xraypack.commands.synth", "render a rod table into a CT-like volume (the inverse of segment)"),
    "simulate": ("xraypack.commands.simulate", "jam N spherocylinders in a cylinder or a periodic box"),
    "roundtrip": ("xraypack.commands.roundtrip", "match two rod tables one to one; print recall, precision, errors"),
    "render": ("xraypack.commands.render", "draw the rods of a rod table in 3D, off screen, to PNG"),
    "demo": ("xraypack.commands.demo", "the main job on the bundled sample volume, end to end, with report.html"),
    "sweep": ("xraypack.commands.sweep", "many packings (or scans) as Dask tasks; DIR/summary.csv"),
}


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit status 2."""

    def error(self, message):  # noqa: D401 - argparse API
        sys.stderr.write(f"{self.prog}: error: {' '.join(message.split())} (see --help)\n")
        raise SystemExit(2)


def _top_parser() -> argparse.ArgumentParser:
    epilog = "commands:\n" + "\n".join(f"  {name:<10} {info[1]}" for name, info in COMMANDS.items())
    epilog += "\n\n'xraypack COMMAND --help' explains each command."
    p = OneLineParser(
        prog="xraypack",
        description="X-ray tomography of granular rod packings, and a jamming simulator.",
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"xraypack {__version__}")
    p.add_argument("command", nargs="?", help="one of: " + ", ".join(COMMANDS))
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after ``xraypack`` (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The command's status; 2 for an :class:`InputError` or an output that
        cannot be written, 130 on Ctrl-C, 141 when stdout's reader has gone.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    top = _top_parser()
    if not argv or argv[0] in ("-h", "--help"):
        top.print_help()
        return 0
    if argv[0] == "--version":
        top.parse_args(argv)
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        top.error(f"unknown command {name!r}; choose one of {', '.join(COMMANDS)}")
    module_name, help_text = COMMANDS[name]
    module = importlib.import_module(module_name)
    parser = OneLineParser(
        prog=f"xraypack {name}",
        description=getattr(module, "DESCRIPTION", help_text),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    module.add_arguments(parser)
    args = parser.parse_args(rest)

    def one_line_warning(message, category, filename, lineno, file=None, line=None):
        sys.stderr.write(f"xraypack {name}: warning: {message}\n")

    try:
        with warnings.catch_warnings():
            warnings.showwarning = one_line_warning
            status = int(module.run(args) or 0)
            sys.stdout.flush()  # a closed pipe shows here, not at exit
            return status
    except InputError as err:
        sys.stderr.write(f"xraypack {name}: error: {err}\n")
        return 2
    except BrokenPipeError:
        return _stdout_closed()
    except KeyboardInterrupt:
        sys.stderr.write(f"xraypack {name}: interrupted\n")
        return 130
    except SystemError as err:
        if not _interrupted(err):
            raise
        sys.stderr.write(f"xraypack {name}: interrupted\n")
        return 130
    except OSError as err:
        from .outputs import write_error

        if not write_error(err):
            raise
        where = f"{os.fsdecode(err.filename)}: " if err.filename is not None else ""
        sys.stderr.write(f"xraypack {name}: error: {where}cannot write it: {err.strerror or err}\n")
        return 2


def _interrupted(err: BaseException) -> bool:
    """True if `err` wraps a KeyboardInterrupt (Numba's dispatcher turns Ctrl-C into a SystemError)."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return True
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return False


def _stdout_closed() -> int:
    """Stdout's reader has gone: point stdout at /dev/null so the exit flush is quiet; 141."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    return 141


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
