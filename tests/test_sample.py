"""The bundled sample is what the renderer makes with the documented default settings (no silent drift)."""

import numpy as np

from napari_skinps.synthetic.rendering import SkinSampleSettings, render_skin_sample
from napari_skinps.synthetic.sample import SAMPLE_PATH, load_sample


def test_bundled_sample_matches_the_renderer():
    assert SAMPLE_PATH.is_file(), "the sample file is part of the package"
    shipped = load_sample()
    fresh = render_skin_sample(SkinSampleSettings())
    assert shipped.images.shape == (4, 1000, 1000, 4) and shipped.images.dtype == np.uint8
    assert shipped.pixel_size_mm == 0.065 and shipped.channels == ("red", "green", "blue", "white")
    # identical here; allow ±1 count on another numpy/BLAS build (8-bit rounding of float renders)
    diff = np.abs(shipped.images.astype(np.int16) - fresh.images.astype(np.int16))
    assert diff.max() <= 1 and diff.mean() < 0.01
    np.testing.assert_allclose(shipped.ground_truth.height_mm, fresh.ground_truth.height_mm, atol=1e-6)
    assert shipped.metadata.subject_id == "SYNTH-0001"
    # red > green > blue albedo, as in skin
    means = shipped.images.reshape(-1, 4).mean(axis=0)
    assert means[0] > means[1] > means[2]
