"""napari sample data: the bundled synthetic forehead patch (see :mod:`napari_skinps.synthetic.sample`)."""

from __future__ import annotations

__all__ = ["skin_forehead"]


def skin_forehead() -> list[tuple]:
    """Layers of the bundled sample acquisition (rendered again when the file is not installed)."""
    from .layers import acquisition_layers
    from ..synthetic.sample import load_sample

    return acquisition_layers(load_sample())
