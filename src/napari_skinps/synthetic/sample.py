"""The bundled sample acquisition (Qt-free): a synthetic forehead patch rendered by :mod:`.rendering`.

Public objects
--------------
SAMPLE_PATH   where the sample file is installed.
load_sample   read it (or render it again when the file is missing, e.g. in a source checkout without it).
make_sample   render the sample with the documented settings and write it (used to build the bundled file).
"""

from __future__ import annotations

from pathlib import Path

from ..acquisition import Acquisition

__all__ = ["SAMPLE_PATH", "load_sample", "make_sample"]

SAMPLE_PATH = Path(__file__).parent.parent / "sample_data" / "skin_forehead.skinps.tif"


def load_sample() -> Acquisition:
    """The bundled synthetic forehead patch: 1000 × 1000 px over 65 mm, 4 lights × red, green, blue, white,
    all effects on (shadows, interreflection, subsurface scattering, specular, noise), 8-bit, with ground truth
    height and normals."""
    from ..io.native import read_acquisition

    if SAMPLE_PATH.is_file():
        return read_acquisition(SAMPLE_PATH)
    from .rendering import render_skin_sample

    return render_skin_sample()


def make_sample(path: str | Path = SAMPLE_PATH, *, overwrite: bool = False) -> Path:
    """Render the sample with the default :class:`~napari_skinps.synthetic.rendering.SkinSampleSettings` and save it."""
    from ..io.native import write_acquisition
    from .rendering import render_skin_sample

    return write_acquisition(render_skin_sample(), path, overwrite=overwrite)
