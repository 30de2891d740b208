"""End to end on the project's renderer: acquisition → per-channel normals and heights vs ground truth."""

import numpy as np
import pytest
from scipy import ndimage

from napari_skinps.reconstruction import pipeline
from napari_skinps.synthetic.rendering import SkinSampleSettings, render_skin_sample, skin_surface_for

from analytic import sphere_acquisition

OFF = dict(shadows=False, interreflection=False, subsurface=False, specular=False, noise=False)


def _settings(**kw):
    base = dict(shape=(256, 256), pixel_size_mm=0.065, channels=("red", "green", "blue"), bit_depth=None)
    base.update(kw)
    return SkinSampleSettings(**base)


def _relief(h, pixel_size_mm, sigma_mm=1.0):
    """Height minus its Gaussian-smoothed form: the wrinkle/microrelief part, in mm."""
    return h - ndimage.gaussian_filter(h, sigma_mm / pixel_size_mm, mode="reflect")


@pytest.mark.parametrize("integrator", ["fft", "dct", "lsq"])
def test_effects_off_recovers_normals_and_height(integrator):
    acq = render_skin_sample(_settings(**OFF))
    rec = pipeline.reconstruct(acq, integrator=integrator)
    ev = pipeline.evaluate(rec)
    truth = acq.ground_truth.height_mm
    relief_true = _relief(truth, 0.065)
    for ch in ("red", "green", "blue"):
        assert ev[ch]["mean_angular_error_deg"] < 0.5, ev[ch]
        # Height RMS vs truth (piston removed), mm. Measured 2.8 µm (fft), 3.7 µm (dct, lsq) for a relief of
        # 23.6 µm RMS: the truth's normals are central differences, blind to the Nyquist band where the
        # 0.1 mm-wide secondary lines (1.5 px) live, so that part of the relief cannot come back.
        assert ev[ch]["height_rms"] < 0.005, ev[ch]
        relief = _relief(rec[ch].height, 0.065)
        rms = np.sqrt(np.mean((relief - relief_true)[8:-8, 8:-8] ** 2))
        assert rms < 0.2 * relief_true.std(), (ch, rms, relief_true.std())


def _depth_ratio(height, reference, wrinkles):
    """Least-squares slope of ``height``'s relief on ``reference``'s over wrinkle pixels (< 1: shallower)."""
    r = _relief(height, 0.065)[wrinkles]
    t = _relief(reference, 0.065)[wrinkles]
    return float(np.dot(r, t) / np.dot(t, t))


def test_interreflection_makes_wrinkles_shallower_more_for_higher_albedo():
    wrinkles = ndimage.binary_erosion(skin_surface_for(_settings()).wrinkle_mask, iterations=1)
    clean = render_skin_sample(_settings(**OFF))
    clean_rec = pipeline.reconstruct(clean, integrator="dct")
    # without interreflection the wrinkles come back at 0.94 of their true depth (the Nyquist-band lines
    # inside them are lost, see above): the reference for the interreflection effect is that reconstruction.
    assert abs(_depth_ratio(clean_rec["red"].height, clean.ground_truth.height_mm, wrinkles) - 1) < 0.08
    acq = render_skin_sample(_settings(**dict(OFF, interreflection=True)))
    rec = pipeline.reconstruct(acq, integrator="dct")
    ratios = {ch: _depth_ratio(rec[ch].height, clean_rec[ch].height, wrinkles) for ch in ("red", "green", "blue")}
    # albedo red 0.55 > green 0.38 > blue 0.30 → more interreflection → shallower recovered wrinkles.
    assert ratios["red"] < 0.97, ratios
    assert ratios["red"] < ratios["green"] < ratios["blue"] < 1.0, ratios


def test_sphere_four_lights_every_integrator_close():
    acq = sphere_acquisition(shape=(96, 96))
    for integrator in ("fft", "dct", "lsq"):
        rec = pipeline.reconstruct(acq, channels="red", integrator=integrator)
        ev = pipeline.evaluate(rec)["red"]
        span = float(np.ptp(acq.ground_truth.height_mm[acq.mask]))
        assert ev["mean_angular_error_deg"] < 0.01  # measured 0.0008° (16-bit quantisation)
        # measured: lsq 0.03 %, fft/dct 0.48 % of the height span (they integrate the zero-padded rectangle)
        limit = 0.002 if integrator == "lsq" else 0.01
        assert ev["height_rms"] < limit * span, (integrator, ev["height_rms"], span)


def test_progress_reports_monotonic_fractions():
    seen = []
    pipeline.reconstruct(sphere_acquisition(), progress=lambda m, f: seen.append(f))
    assert seen[0] == 0.0 and seen[-1] == 1.0 and seen == sorted(seen)


def test_unknown_integrator_lists_valid_names():
    with pytest.raises(ValueError, match="dct"):
        pipeline.reconstruct(sphere_acquisition(), integrator="poisson")


def test_settings_object_keywords_override_it():
    acq = sphere_acquisition(shape=(64, 64))
    settings = pipeline.ReconstructionSettings(channels=["red"], integrator="lsq")
    rec = pipeline.reconstruct(acq, settings)
    assert rec.settings == settings and rec.settings.channels == ("red",) and rec.channels == ("red",)
    assert rec.parameters["integrators_used"] == {"red": "lsq"} and rec.parameters["ps_method"] == "lsq"
    over = pipeline.reconstruct(acq, settings, integrator="fft", robust=True)
    assert over.settings.channels == ("red",) and over.parameters["integrators_used"] == {"red": "fft"}
    assert over.parameters["ps_method"] == "robust"
    for r in (rec, over):  # both against the sphere's true normals (16-bit quantisation: ~0.001°)
        assert pipeline.evaluate(r)["red"]["mean_angular_error_deg"] < 0.01
    # the defaults: "auto" picks masked least squares on the sphere's partial mask
    assert pipeline.reconstruct(acq, channels="red").parameters["integrators_used"] == {"red": "lsq"}


def test_settings_refuse_bad_values_before_any_work():
    from napari_skinps.errors import SkinpsError
    from napari_skinps.reconstruction.integration import IntegrationError
    from napari_skinps.reconstruction.photometric_stereo import PhotometricStereoError

    with pytest.raises(IntegrationError, match="choose one of") as err:
        pipeline.ReconstructionSettings(integrator="poisson")
    assert isinstance(err.value, SkinpsError)
    for bad in (1.0, -0.1, float("nan")):
        with pytest.raises(PhotometricStereoError, match="dark_fraction"):
            pipeline.ReconstructionSettings(dark_fraction=bad)
    with pytest.raises(TypeError, match="robst"):
        pipeline.reconstruct(sphere_acquisition(), robst=True)
    with pytest.raises(PhotometricStereoError, match="'magic' is unknown; choose one of \\['lsq', 'robust'\\]"):
        pipeline.ReconstructionSettings(ps_method="magic")


def test_ps_method_names_the_estimator_and_robust_is_its_alias():
    from napari_skinps.reconstruction.photometric_stereo import PS_METHOD_CHOICES, PS_METHODS

    # the choices are the registry's estimators, each once (its aliases are accepted and named canonically)
    assert set(PS_METHOD_CHOICES) <= set(PS_METHODS) and len(PS_METHOD_CHOICES) == len(set(PS_METHODS.values()))
    S = pipeline.ReconstructionSettings
    assert S().ps_method == "lsq" and not S().robust
    assert S(robust=True) == S(ps_method="robust") == S(ps_method="trimmed_irls_Tukey")
    assert S(robust=True).ps_method == "robust" and S(ps_method="robust").robust
    assert S(ps_method="Woodham1980").ps_method == "lsq"
    # reconstruct(ps_method=...) changes the method of robust settings (robust=True is not carried over)
    acq = sphere_acquisition(shape=(32, 32))
    assert pipeline.reconstruct(acq, S(robust=True), ps_method="lsq").parameters["ps_method"] == "lsq"
    assert pipeline.reconstruct(acq, S(), ps_method="robust").parameters["ps_method"] == "robust"
