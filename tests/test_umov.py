"""Umov effect: P per light/region/channel (Tables 5.1–5.2 layout) and the inverse fit against albedo."""

import csv

import numpy as np
import pytest

from napari_skinps.polarisation.separation import separate_acquisition
from napari_skinps.reflectance import TorranceSparrowParams, torrance_sparrow
from napari_skinps.synthetic.rendering import light_ring
from napari_skinps.synthetic.rendering_polarised import render_polarised, specular_polarisation
from napari_skinps.polarisation.umov import dop_table, umov_fit, write_dop_table

TS = TorranceSparrowParams(rho_s=0.5, m=0.3)
L = light_ring(4, 40, 45)


@pytest.fixture(scope="module")
def plate():
    """Flat plate, albedo rising from 0.2 (left) to 0.7 (right), red/green/blue scaled like skin."""
    H, W = 48, 64
    ramp = np.tile(np.linspace(0.2, 0.7, W, dtype=np.float32), (H, 1))
    albedo = {"red": ramp, "green": 0.8 * ramp, "blue": 0.6 * ramp}
    r = render_polarised(np.zeros((H, W), np.float32), pixel_size_mm=0.05, light_dirs=L, albedo=albedo,
                         specular=TS, noise=False, bit_depth=None, interreflection=False, subsurface=False)
    return separate_acquisition(r.acquisition), albedo


def test_dop_decreases_with_albedo_and_fits_inverse_law(plate):
    sep, albedo = plate
    fits = umov_fit(sep)
    # analytic: P = S/(S + 2 S_cr + rho cos θ) with S, S_cr the plate's specular through the analysers
    f_par, f_cr = specular_polarisation(L, eta=TS.eta)
    ts = torrance_sparrow(np.array([0, 0, 1.0]), L, rho_s=TS.rho_s, m=TS.m)
    S, S_cr = ts * (f_par - f_cr), ts * f_cr
    for ch, fit in fits.items():
        assert fit.a > 0 and fit.r2 > 0.97, (ch, fit)
        rho = np.linspace(0.2, 0.7, 50) * {"red": 1.0, "green": 0.8, "blue": 0.6}[ch]
        p_true = np.mean(S[:, None] / (S[:, None] + 2 * S_cr[:, None] + rho * np.cos(np.deg2rad(40))), axis=0)
        err = np.abs(fit.a / rho + fit.b - p_true).max()
        assert err < 0.03 and err < 0.15 * np.ptp(p_true), (ch, err)  # measured 0.010 / 0.014 / 0.022 (R/G/B)
        dop = sep.dop[..., sep.channels.index(ch)]
        assert np.all(np.diff(np.nanmean(dop, axis=(0, 1))) < 0)  # along the albedo ramp
    assert fits["blue"].mean_dop > fits["green"].mean_dop > fits["red"].mean_dop
    # PS albedo of D = 2 I_per, which holds the little crossed specular leak: 1.2 % high
    np.testing.assert_allclose(fits["red"].mean_albedo, albedo["red"].mean(), rtol=0.02)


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
