"""The ``skinps`` command line.

Modules
-------
::

    app       the ``skinps`` parser, the core commands (reconstruct, convert, view, ...) and ``main``
    commands  the other commands, one module each (``measure``, ``correct``, ``validate``, ``capture``, ...)
"""
from .app import main

__all__ = ["main"]
