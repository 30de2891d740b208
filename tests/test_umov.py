"""Umov effect: P per light/region/channel (Tables 5.1–5.2 layout) and the inverse fit against albedo."""

import csv

import numpy as np
import pytest

from napari_skinps.polarisation.separation import separate_acquisition
from napari_skinps.polarisation.umov import dop_table, umov_fit, write_dop_table
from napari_skinps.reflectance import TorranceSparrowParams
from napari_skinps.synthetic.rendering import light_ring
from napari_skinps.synthetic.rendering_polarised import render_polarised
from polarisation_truth import fresnel_rs_rp

TS = TorranceSparrowParams(rho_s=0.5, m=0.3)
SLANT = 40.0
#: azimuths 0, 90, 180, 270 with the polariser axis y: s-, p-, s-, p-polarised LEDs (no specular in the crossed
#: image, Malus at 90°), so the plate's light has the closed form of _p_true
L = light_ring(4, SLANT, 0)


@pytest.fixture(scope="module")
def plate():
    """Flat plate, albedo rising from 0.2 (left) to 0.7 (right), red/green/blue scaled like skin."""
    H, W = 48, 64
    ramp = np.tile(np.linspace(0.2, 0.7, W, dtype=np.float32), (H, 1))
    albedo = {"red": ramp, "green": 0.8 * ramp, "blue": 0.6 * ramp}
    r = render_polarised(np.zeros((H, W), np.float32), pixel_size_mm=0.05, light_dirs=L, albedo=albedo,
                         specular=TS, noise=False, bit_depth=None, interreflection=False, subsurface=False,
                         polariser_axis=(0, 1, 0))
    return separate_acquisition(r.acquisition), albedo


def _p_lights(rho):
    """(K, N) P = S/(S + ρ cos θ) per light on the flat plate: S = ρs R exp(−tan²(θ/2)/m²)/(m² cos⁴(θ/2)) with
    R = R_s or R_p (textbook Fresnel at incidence θ/2), ρ cos θ the Lambertian diffuse light."""
    half = np.deg2rad(SLANT / 2)
    lobe = TS.rho_s * np.exp(-np.tan(half) ** 2 / TS.m ** 2) / (TS.m ** 2 * np.cos(half) ** 4)
    S = lobe * np.array(fresnel_rs_rp(half, TS.eta))[[0, 1, 0, 1]]
    return S[:, None] / (S[:, None] + np.ravel(rho)[None] * np.cos(np.deg2rad(SLANT)))


def _p_true(rho):
    return _p_lights(rho).mean(axis=0)


def _r2_bound(rho):
    """Largest R² any function of the albedo reaches: s- and p-lights give different P at the same albedo."""
    P = _p_lights(rho)
    return 1 - ((P - P.mean(axis=0)) ** 2).sum() / ((P - P.mean()) ** 2).sum()


def test_dop_decreases_with_albedo_and_fits_inverse_law(plate):
    sep, albedo = plate
    fits = umov_fit(sep)
    for ch, fit in fits.items():
        bound = _r2_bound(albedo[ch])                       # ≈ 0.79 in every channel; fits 0.788–0.790
        assert fit.a > 0 and 0.97 * bound < fit.r2 <= bound + 1e-6, (ch, fit, bound)
        rho = np.linspace(0.2, 0.7, 50) * {"red": 1.0, "green": 0.8, "blue": 0.6}[ch]
        p_true = _p_true(rho)
        err = np.abs(fit.a / rho + fit.b - p_true).max()
        # P = S/(S + ρ c) is not exactly a/ρ + b: the fit's largest departure, well below P's range
        assert err < 0.02 and err < 0.1 * np.ptp(p_true), (ch, err)  # measured 0.006 / 0.008 / 0.012 (R/G/B)
        dop = sep.dop[..., sep.channels.index(ch)]
        np.testing.assert_allclose(np.nanmean(dop, axis=(0, 1)), _p_true(albedo[ch][0]), rtol=1e-4)
    assert fits["blue"].mean_dop > fits["green"].mean_dop > fits["red"].mean_dop
    # PS albedo of D = 2 I_per: no specular light leaks into the crossed images of s/p LEDs, so D is ρ cos θ
    np.testing.assert_allclose(fits["red"].mean_albedo, albedo["red"].mean(), rtol=1e-3)


def test_table_rows_and_files(plate, tmp_path):
    sep, _ = plate
    left = np.zeros(sep.dop.shape[1:3], bool)
    left[:, :20] = True
    rows = dop_table(sep, rois={"dark side": left, "bright side": ~left})
    assert len(rows) == 4 * 2 * 3
    assert all(abs(r.phase_angle_deg - 40.0) < 1e-6 for r in rows)
    r = next(r for r in rows if r.light == 2 and r.region == "dark side" and r.channel == "blue")
    ref = sep.dop[2, :, :20, sep.channels.index("blue")]
    assert r.n_pixels == ref.size and abs(r.mean - ref.mean()) < 1e-6 and abs(r.sd - ref.std(ddof=1)) < 1e-6
    dark = {x.channel: x.mean for x in rows if x.light == 0 and x.region == "dark side"}
    bright = {x.channel: x.mean for x in rows if x.light == 0 and x.region == "bright side"}
    assert all(dark[c] > bright[c] for c in dark)
    csv_path, md_path = write_dop_table(rows, tmp_path)
    back = list(csv.DictReader(csv_path.open()))
    assert len(back) == len(rows) and float(back[0]["mean_dop"]) == pytest.approx(rows[0].mean, abs=1e-4)
    assert "| Light | Phase angle (°) | Region | red light | green light | blue light |" in md_path.read_text()
    with pytest.raises(FileExistsError):
        write_dop_table(rows, tmp_path)
    with pytest.raises(ValueError, match="ROI 'x' must be"):
        dop_table(sep, rois={"x": np.ones((3, 3), bool)})
