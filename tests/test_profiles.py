"""Height profiles along polylines: analytic planes and sinusoids with known heights and ISO 4287 values."""

from __future__ import annotations

import numpy as np
import pytest

from napari_skinps.roughness.filters import ALPHA
from napari_skinps.roughness.profiles import ProfileError, profile_components, profile_roughness, sample_profile

PX = 0.05  # mm


def _grid(shape=(200, 600)):
    return np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64)


def _sine(amplitude=0.02, wavelength=1.0, shape=(200, 600)):
    """Sinusoid along the columns: z = A sin(2π x / λ), x = col · px (mm)."""
    _, c = _grid(shape)
    return amplitude * np.sin(2 * np.pi * c * PX / wavelength)


def test_plane_heights_and_distances_along_a_path():
    r, c = _grid((120, 160))
    a, b, z0 = 0.003, -0.002, 0.4  # mm per mm, mm
    plane = (a * r * PX + b * c * PX + z0).astype(np.float32)
    vertices = [(10.0, 10.0), (10.0, 70.0), (100.5, 150.25)]  # a 2-segment path, the last vertex off-grid
    prof = sample_profile(plane, vertices, pixel_size_mm=PX)
    seg = 60.0 + np.hypot(90.5, 80.25)
    assert len(prof.distance_mm) == int(seg) + 1
    np.testing.assert_allclose(np.diff(prof.distance_mm), PX)
    assert prof.length_mm == pytest.approx(int(seg) * PX)
    np.testing.assert_allclose(prof.points_px[0], vertices[0])
    np.testing.assert_allclose(prof.points_px[60], vertices[1], atol=1e-9)  # the corner is a sample
    rows, cols = prof.points_px.T
    np.testing.assert_allclose(prof.heights_mm["height"], a * rows * PX + b * cols * PX + z0, atol=1e-6)
    # the points follow the polyline: after the corner they lie on the second segment
    d = prof.points_px[61:] - np.array(vertices[1])
    direction = np.array([90.5, 80.25]) / np.hypot(90.5, 80.25)
    np.testing.assert_allclose(d[:, 0] * direction[1] - d[:, 1] * direction[0], 0.0, atol=1e-9)
    # a step in mm (2.5 px): samples every 0.125 mm on the same polyline, heights still the plane's
    coarse = sample_profile(plane, vertices, pixel_size_mm=PX, spacing_mm=0.125)
    assert coarse.spacing_mm == 0.125 and len(coarse.distance_mm) == int(seg / 2.5) + 1
    np.testing.assert_allclose(np.diff(coarse.distance_mm), 0.125)
    np.testing.assert_allclose(np.hypot(*np.diff(coarse.points_px[:25], axis=0).T), 2.5)  # first segment
    rows, cols = coarse.points_px.T
    np.testing.assert_allclose(coarse.heights_mm["height"], a * rows * PX + b * cols * PX + z0, atol=1e-6)


@pytest.mark.parametrize("vertices, slope_factor", [([(100, 10), (100, 590)], 1.0),
                                                     ([(10, 10), (190, 190)], np.sqrt(0.5))])
def test_sinusoid_parameters_match_the_analytic_values(vertices, slope_factor):
    amplitude, wavelength = 0.02, 1.0
    prof = sample_profile(_sine(amplitude, wavelength), vertices, pixel_size_mm=PX)
    res = profile_roughness(prof.heights_mm["height"], spacing_mm=prof.spacing_mm)
    # Ra = 12.7 µm lies in the ISO 4288 Table 1 row (10, 80] µm -> λc = 8 mm
    assert res.settings["cutoff_mm"] == 8.0 and res.settings["cutoff_rule"] == "ISO 4288 table (Ra)"
    assert res["Ra"] == pytest.approx(2 * amplitude / np.pi, rel=0.01)
    assert res["Rq"] == pytest.approx(amplitude / np.sqrt(2), rel=0.01)
    assert res["Rku"] == pytest.approx(1.5, abs=0.03)
    assert abs(res["Rsk"]) < 0.03
    assert res["Rz"] == pytest.approx(2 * amplitude, rel=0.02)
    # Rdq of a sine seen along a line at angle θ to its crest normal: A·2π/λ·cos θ / √2 (bilinear: -2 %)
    assert res["Rdq"] == pytest.approx(amplitude * 2 * np.pi / wavelength * slope_factor / np.sqrt(2), rel=0.025)
    assert res.units["Ra"] == "mm" and res.units["Rku"] == "1"


def test_gaussian_transmission_at_a_given_cutoff():
    """ISO 16610-21 high-pass transmits 1 - exp(-π (α λc / λ)²) of a sine's amplitude: 50 % at λ = λc."""
    amplitude, wavelength = 0.02, 1.0
    prof = sample_profile(_sine(amplitude, wavelength), [(100, 5), (100, 595)], pixel_size_mm=PX)
    for lc in (1.0, 2.5):
        res = profile_roughness(prof.heights_mm["height"], spacing_mm=PX, cutoff_mm=lc)
        transmission = 1 - np.exp(-np.pi * (ALPHA * lc / wavelength) ** 2)
        assert res["Ra"] == pytest.approx(transmission * 2 * amplitude / np.pi, rel=0.01)
        assert res.settings["cutoff_rule"] == "given" and res.settings["n_sampling"] == 5


def test_components_split_tilt_waviness_and_roughness():
    x = np.arange(1200) * PX  # 60 mm
    sine = 0.02 * np.sin(2 * np.pi * x / 0.5)
    wave = 0.1 * np.sin(2 * np.pi * x / 20.0)
    parts = profile_components(0.003 * x + 0.2 + wave + sine, spacing_mm=PX, cutoff_mm=2.5)
    centre = slice(100, -100)  # λc / 2 = 50 samples of run-in at each end
    np.testing.assert_allclose(parts["primary"], parts["waviness"] + parts["roughness"], atol=1e-12)
    # high-pass transmission 1 - exp(-π (α λc / λ)²): 1 - 3e-8 for the 0.5 mm sine, 1.08 % for the 20 mm wave;
    # the removed line (and the linear part of the wave) passes nothing
    t_wave = 1 - np.exp(-np.pi * (ALPHA * 2.5 / 20.0) ** 2)
    np.testing.assert_allclose(parts["roughness"][centre], (sine + t_wave * wave)[centre], atol=1e-4)
    assert abs(np.polyfit(x, parts["primary"], 1)[0]) < 1e-9  # the tilt is gone


def test_short_line_falls_back_to_the_largest_fitting_cutoff():
    amplitude, wavelength, px = 0.02, 0.5, 0.0125  # 40 samples per period, 5 periods per 2.5 mm
    _, c = _grid((60, 700))
    z = amplitude * np.sin(2 * np.pi * c * px / wavelength)
    prof = sample_profile(z, [(30, 20), (30, 612)], pixel_size_mm=px)  # 7.4 mm
    res = profile_roughness(prof.heights_mm["height"], spacing_mm=px)
    # the table asks for 8 mm; the 7.4 mm line holds one 2.5 mm sampling length plus λc/2 margins
    assert res.settings["cutoff_mm"] == 2.5 and res.settings["n_sampling"] == 1
    assert res.settings["cutoff_rule"] == "largest ISO 4288 cut-off fitting the line"
    transmission = 1 - np.exp(-np.pi * (ALPHA * 2.5 / wavelength) ** 2)  # 1 - 3e-8
    assert res["Ra"] == pytest.approx(transmission * 2 * amplitude / np.pi, rel=0.01)


def test_nan_pixels_give_nan_samples_only_where_the_interpolation_reads_them():
    z = _sine()
    z[:, 300:305] = np.nan
    prof = sample_profile({"red": z, "green": _sine()}, [(100, 10), (100, 590)], pixel_size_mm=PX)
    cols = prof.points_px[:, 1]
    nan = np.isnan(prof.heights_mm["red"])
    np.testing.assert_array_equal(nan, (cols > 299) & (cols < 305))
    assert not np.isnan(prof.heights_mm["green"]).any()
    red = profile_roughness(prof.heights_mm["red"], spacing_mm=PX)
    assert red["Ra"] == pytest.approx(2 * 0.02 / np.pi, rel=0.01)  # the 5 NaN samples are left out
    # a line leaving the map: the outside samples are NaN
    out = sample_profile(_sine(), [(100, 550), (100, 650)], pixel_size_mm=PX)
    np.testing.assert_array_equal(np.isnan(out.heights_mm["height"]), out.points_px[:, 1] > 599)
    green = profile_roughness(prof.heights_mm["green"], spacing_mm=PX)
    assert list(green.values) == ["Ra", "Rq", "Rsk", "Rku", "Rp", "Rv", "Rz", "Rt", "Rdq", "Rsm"]
    assert green["Ra"] == pytest.approx(red["Ra"], rel=0.005)  # 5 of 580 samples less change little


def test_bad_input_is_refused_with_clear_messages():
    z = _sine(shape=(50, 60))
    with pytest.raises(ProfileError, match="K >= 2"):
        sample_profile(z, [(1, 1)], pixel_size_mm=PX)
    with pytest.raises(ProfileError, match="pixel_size_mm"):
        sample_profile(z, [(1, 1), (5, 5)], pixel_size_mm=0)
    with pytest.raises(ProfileError, match="same pixel grid|one pixel grid"):
        sample_profile({"a": z, "b": z[:10]}, [(1, 1), (5, 5)], pixel_size_mm=PX)
    with pytest.raises(ProfileError, match=r"0.025 mm \(0.5 px\) long, shorter than spacing_mm=0.05 mm"):
        sample_profile(z, [(1, 1), (1, 1.5)], pixel_size_mm=PX)
    with pytest.raises(ProfileError, match=r"shorter than spacing_mm=1 mm"):
        sample_profile(z, [(1, 1), (1, 15)], pixel_size_mm=PX, spacing_mm=1.0)  # 0.7 mm
    with pytest.raises(ProfileError, match="spacing_mm must be a positive finite number, got -0.1"):
        sample_profile(z, [(1, 1), (5, 5)], pixel_size_mm=PX, spacing_mm=-0.1)
    with pytest.raises(ProfileError, match="order"):
        sample_profile(z, [(1, 1), (5, 5)], pixel_size_mm=PX, order=3)
    prof = sample_profile(z, [(10, 0), (10, 59)], pixel_size_mm=PX)  # 2.95 mm
    with pytest.raises(ProfileError, match="longer than the profile"):
        profile_roughness(prof.heights_mm["height"], spacing_mm=PX, cutoff_mm=8.0)
    with pytest.raises(ProfileError, match="valid sample"):
        profile_roughness(np.full(100, np.nan), spacing_mm=PX)
    with pytest.raises(ProfileError, match="fits no ISO 4288 cut-off"):
        profile_roughness(np.zeros(14), spacing_mm=0.15)  # 2.1 mm: 0.8 mm has 5 samples, 2.5 mm is too long
