"""Command-line wrappers, one module per ``xraypack`` sub-command.

Each module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``. They parse options, call the library and print; no
computation lives here.
"""
