"""CLI commands beyond the core ones in :mod:`napari_skinps.cli.app`, one module per command.

Each module defines ``add_parser(subparsers)`` (adds its sub-parser; the command name is the module name, ``a_b``
is ``a-b``) and ``run(args) -> int`` (exit code); heavy imports go inside ``run``. Options are spelled alike
across commands through the helpers of :mod:`napari_skinps.cli.app`: ``parents=[quiet_parent()]`` for
``-q/--quiet`` on every command that prints progress, ``Progress(args.quiet)`` for the progress lines,
``add_mm_option(p, "--pixel-size-mm", old=(...))`` for lengths in mm (an old spelling stays as a hidden alias);
``choices=`` come from the registries. Errors are the stage's :class:`~napari_skinps.errors.SkinpsError`
subclasses (:class:`~napari_skinps.errors.UsageError` for a bad option) or ``OSError``, with a message naming
the input; ``cli.main`` prints them on one line and returns 1.
"""
