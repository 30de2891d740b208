"""CLI commands beyond the core ones in :mod:`napari_skinps.cli.main`, one module per command.

Each module defines ``add_parser(subparsers)`` (adds its sub-parser; the command name is the module name) and
``run(args) -> int`` (exit code). Errors are raised as ``ValueError``/``OSError`` with a message naming the input;
``cli.main`` prints them on one line and returns 1.
"""
