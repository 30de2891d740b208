"""The ``skinps`` command line.

Modules
-------
::

    main      the ``skinps`` parser, the core commands (reconstruct, convert, view, ...) and ``main``
    commands  the other commands, one module each (``measure``, ``correct``, ``validate``, ``capture``, ...)
"""
from .main import main

__all__ = ["main"]
