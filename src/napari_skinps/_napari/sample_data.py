"""napari sample data: the bundled synthetic forehead patch (see :mod:`napari_skinps.synthetic.sample`), a
photograph of a ColorChecker chart for the Calibration dock (:mod:`napari_skinps.synthetic.chart_photo`) and a
polarised capture for the Polarisation dock (:mod:`napari_skinps.synthetic.rendering_polarised`).

The last two are rendered on demand (deterministic, a few seconds), not stored.
"""

from __future__ import annotations

__all__ = ["POLARISED_SAMPLE", "chart_photo", "polarised_skin", "polarised_sample", "skin_forehead"]

#: The polarised sample: a 256 × 256 px (16.6 mm) forehead patch of the bundled sample's surface model, four
#: lights at 40° slant, parallel and crossed analyser, 16-bit.
POLARISED_SAMPLE = dict(shape=(256, 256), pixel_size_mm=0.065, slant_deg=40.0, azimuth0_deg=45.0, seed=3)


def skin_forehead() -> list[tuple]:
    """Layers of the bundled sample acquisition (rendered again when the file is not installed)."""
    from .layers import acquisition_layers
    from ..synthetic.sample import load_sample

    return acquisition_layers(load_sample())


def chart_photo() -> list[tuple]:
    """A photograph of a ColorChecker 24 (linear camera RGB, float in [0, 1]) under perspective and a lamp's
    fall-off, with noise, on a grey table: the Calibration dock's "Detect chart" finds it."""
    from ..synthetic.chart_photo import render_chart_photo

    photo = render_chart_photo()
    return [(photo.image, {"name": "ColorChecker photo", "rgb": True, "contrast_limits": (0.0, 1.0),
                           "gamma": 1 / 2.2, "metadata": {"corners_rc": photo.corners.tolist()}}, "image")]


def polarised_sample():
    """The polarised sample's :class:`~napari_skinps.acquisition.Acquisition` (parallel images, then crossed)."""
    from ..synthetic.rendering import light_ring
    from ..synthetic.rendering_polarised import render_polarised
    from ..synthetic.skin_surface import skin_height_field

    s = POLARISED_SAMPLE
    surface = skin_height_field(s["shape"], pixel_size_mm=s["pixel_size_mm"], seed=s["seed"])
    return render_polarised(surface.height_mm, pixel_size_mm=s["pixel_size_mm"],
                            light_dirs=light_ring(4, s["slant_deg"], s["azimuth0_deg"]), bit_depth=16,
                            seed=s["seed"], metadata={"subject_id": "SYNTH-POL-0001",
                                                      "body_site": "forehead (synthetic, polarised)"}).acquisition


def polarised_skin() -> list[tuple]:
    """Layers of :func:`polarised_sample`, as the plugin's reader shows a polarised acquisition."""
    from .layers import acquisition_layers

    return acquisition_layers(polarised_sample(), name="polarised skin")


def pigmented_skin() -> list[tuple]:
    """Layers of :func:`napari_skinps.synthetic.chromophores.pigmented_sample` (red, green, blue; nevi and
    erythema of known melanin and haemoglobin), for the Pigmentation dock after a reconstruction."""
    from .layers import acquisition_layers
    from ..synthetic.chromophores import pigmented_sample

    return acquisition_layers(pigmented_sample().acquisition, name="pigmented skin")
