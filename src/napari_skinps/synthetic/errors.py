"""The errors of the synthetic stage (skin surfaces, light transport, rendering).

Public objects
--------------
SyntheticError      a bad parameter or array given to a surface generator, light-transport step or renderer.
SyntheticTypeError  an effect option that is neither a bool nor its parameter record.
"""

from __future__ import annotations

from ..errors import SkinpsError

__all__ = ["SyntheticError", "SyntheticTypeError"]


class SyntheticError(SkinpsError, ValueError):
    """A bad parameter or array given to a synthetic-surface generator, light-transport step or the renderer."""


class SyntheticTypeError(SyntheticError, TypeError):
    """An effect option (``subsurface=``, ``interreflection=``, ``noise=``) that is neither a bool nor its params."""
