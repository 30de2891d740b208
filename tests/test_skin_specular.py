"""Skin specular defaults and the fit of ρs and m from separated specular images of near-flat skin."""

import numpy as np
import pytest

from napari_skinps.polarisation.separation import separate_acquisition
from napari_skinps.reflectance import TorranceSparrowParams
from napari_skinps.synthetic.rendering import light_ring
from napari_skinps.synthetic.rendering_polarised import render_polarised, specular_polarisation
from napari_skinps.polarisation.skin_specular import (BUILTIN_SPECULAR_TABLE, SKIN_SPECULAR_DEFAULT, SpecularTable,
                                         SpecularTableRow, fit_torrance_sparrow, read_specular_table,
                                         skin_specular_params, specular_table_from_fits, write_specular_table)


def test_builtin_table_has_one_stated_default_and_no_per_type_values():
    d = SKIN_SPECULAR_DEFAULT
    assert d.params == TorranceSparrowParams() and (d.params.rho_s, d.params.m) == (0.15, 0.35)
    assert "renderer" in d.source and "fit_torrance_sparrow" in d.source and "§5.8" in d.source
    assert BUILTIN_SPECULAR_TABLE.skin_types == ("any",)
    assert skin_specular_params() == skin_specular_params("ANY") == d.params
    with pytest.raises(ValueError, match="built-in specular table has no values for skin type 'asian'"):
        skin_specular_params("asian")           # no unverified per-type values are made up


def test_table_from_fits_round_trips_and_selects_by_type(tmp_path):
    fits = [TorranceSparrowParams(rho_s=r, m=m) for r, m in ((0.10, 0.30), (0.14, 0.34), (0.30, 0.25))]
    table = specular_table_from_fits(fits, ["II", "II", "V"], source="study X, 2026-12-15")
    ii = table.row("ii")
    assert ii.n == 2 and ii.rho_s == pytest.approx(0.12) and ii.m == pytest.approx(0.32)
    assert ii.rho_s_sd == pytest.approx(np.std([0.10, 0.14], ddof=1)) and np.isnan(table.row("V").m_sd)
    assert ii.source == "study X, 2026-12-15 (2 fits)"
    path = write_specular_table(table, tmp_path / "lobes.csv")
    back = read_specular_table(path)
    assert back.skin_types == ("II", "V") and back.params("V") == TorranceSparrowParams(rho_s=0.3, m=0.25)
    assert skin_specular_params("ii", table=back).rho_s == pytest.approx(0.12)
    with pytest.raises(ValueError, match="no specular parameters for skin type 'III'.*II, V"):
        skin_specular_params("III", table=back)
    with pytest.raises(ValueError, match="give a skin type; this table has: II, V"):
        skin_specular_params(table=back)
    with pytest.raises(FileExistsError):
        write_specular_table(table, path)         # never over an existing table
    assert "| II | 0.1200 |" in table.to_markdown()


def test_table_bad_input(tmp_path):
    with pytest.raises(ValueError, match="needs its source"):
        SpecularTableRow("II", 0.1, 0.3)
    with pytest.raises(ValueError, match="0 < m <= 2"):
        SpecularTableRow("II", 0.1, 0.0, source="x")
    for bad_row in (dict(rho_s=float("inf")), dict(eta=float("inf")), dict(rho_s_sd=-0.1), dict(n=-3)):
        with pytest.raises(ValueError, match="skin type 'II'"):
            SpecularTableRow(**{"skin_type": "II", "rho_s": 0.1, "m": 0.3, "source": "x", **bad_row})
    row = SpecularTableRow("II", 0.1, 0.3, source="x")
    with pytest.raises(ValueError, match="repeated: ii"):
        SpecularTable((row, SpecularTableRow("ii", 0.2, 0.3, source="y")))
    with pytest.raises(ValueError, match="one skin type per fit"):
        specular_table_from_fits([TorranceSparrowParams()], ["II", "III"], source="x")
    bad = tmp_path / "bad.csv"
    bad.write_text("skin_type,rho_s,m\nII,0.1,0.3\n")
    with pytest.raises(ValueError, match="bad.csv: .*missing eta"):
        read_specular_table(bad)
    bad.write_text("skin_type,rho_s,m,eta,rho_s_sd,m_sd,n,source\nII,abc,0.3,1.38,,,1,x\n")
    with pytest.raises(ValueError, match="bad.csv, line 2"):
        read_specular_table(bad)
    ok = tmp_path / "bom.csv"                                                   # a spreadsheet's byte-order mark
    ok.write_text("\ufeffskin_type,rho_s,m,eta,rho_s_sd,m_sd,n,source\nII,0.1,0.3,1.38,,,1,x\n", encoding="utf-8")
    assert read_specular_table(ok).skin_types == ("II",)
    bad.write_text("skin_type,rho_s,m,eta,rho_s_sd,m_sd,n,source\nII,0.1,0.3\n")      # a short row
    with pytest.raises(ValueError, match="bad.csv, line 2"):
        read_specular_table(bad)


def test_default_is_what_the_renderer_draws():
    """A render with the renderer's own specular (``specular=True``) fits back to SKIN_SPECULAR_DEFAULT."""
    y, x = np.mgrid[0:64, 0:64] * 0.05
    h = (0.01 * np.sin(x * 3.1) * np.sin(y * 2.3)).astype(np.float32)
    L = np.concatenate([light_ring(4, 30, 0), light_ring(4, 50, 45)])
    r = render_polarised(h, pixel_size_mm=0.05, light_dirs=L, bit_depth=None, exposure=0.8, seed=2,
                         interreflection=False)
    sep = separate_acquisition(r.acquisition, channels="green")
    f_par, f_cr = specular_polarisation(L)
    fit = fit_torrance_sparrow(sep.specular[..., 0], L, normals=r.acquisition.ground_truth.normals,
                               light_gain=f_par - f_cr)
    ref = SKIN_SPECULAR_DEFAULT.params
    assert fit.success and abs(fit.params.rho_s / ref.rho_s - 1) < 0.05 and abs(fit.params.m / ref.m - 1) < 0.05


@pytest.mark.parametrize("rho_s, m", [(0.3, 0.3), (0.8, 0.2)])
def test_fit_recovers_rendered_lobe(rho_s, m):
    rng = np.random.default_rng(1)
    H = W = 64
    y, x = np.mgrid[0:H, 0:W] * 0.05
    h = (0.01 * np.sin(x * 3.1) * np.sin(y * 2.3) + 0.002 * rng.standard_normal((H, W))).astype(np.float32)
    L = np.concatenate([light_ring(4, 30, 0), light_ring(4, 50, 45)])
    r = render_polarised(h, pixel_size_mm=0.05, light_dirs=L, specular=TorranceSparrowParams(rho_s=rho_s, m=m),
                         bit_depth=None, exposure=0.8, seed=2, interreflection=False)
    sep = separate_acquisition(r.acquisition, channels="green")
    f_par, f_cr = specular_polarisation(L)
    fit = fit_torrance_sparrow(sep.specular[..., 0], L, light_gain=f_par - f_cr)
    assert fit.success
    assert abs(fit.params.rho_s - rho_s) / rho_s < 0.1 and abs(fit.params.m - m) / m < 0.1, fit
    # with the true normals the fit is tighter
    fit_n = fit_torrance_sparrow(sep.specular[..., 0], L, normals=r.acquisition.ground_truth.normals,
                                 light_gain=f_par - f_cr)
    assert abs(fit_n.params.rho_s - rho_s) / rho_s < 0.05 and abs(fit_n.params.m - m) / m < 0.05, fit_n


def test_fit_is_independent_of_the_image_units():
    """Camera counts instead of relative radiance: the same m, ρs in counts (the amplitude is solved in closed
    form; an iterative fit started at ρs 0.15 used to stop far from ~1e4 counts)."""
    y, x = np.mgrid[0:64, 0:64] * 0.05
    h = (0.01 * np.sin(x * 3.1) * np.sin(y * 2.3)).astype(np.float32)
    L = np.concatenate([light_ring(4, 30, 0), light_ring(4, 50, 45)])
    r = render_polarised(h, pixel_size_mm=0.05, light_dirs=L, bit_depth=None, exposure=0.8, seed=2,
                         interreflection=False)
    S = separate_acquisition(r.acquisition, channels="green").specular[..., 0]
    n = r.acquisition.ground_truth.normals
    a, b = fit_torrance_sparrow(S, L, normals=n), fit_torrance_sparrow(S * 65535.0, L, normals=n)
    assert a.success and b.success and b.params.m == pytest.approx(a.params.m, rel=1e-4)
    assert b.params.rho_s == pytest.approx(65535.0 * a.params.rho_s, rel=1e-4)


def test_fit_reports_failure_when_the_lobe_explains_nothing_or_m_is_not_identifiable():
    from napari_skinps.polarisation.skin_specular import specular_lobe

    noise = np.random.default_rng(0).random((4, 32, 32))
    fit = fit_torrance_sparrow(noise, light_ring(4, 40, 45))            # no lobe at all: R² ≈ 0
    assert not fit.success and "R²" in fit.message
    # flat normals, every light at one elevation: all observations see the same angle, m cannot be found
    r = render_polarised(np.zeros((48, 48), np.float32), pixel_size_mm=0.05, light_dirs=light_ring(4, 40, 45),
                         bit_depth=None, exposure=0.8, seed=2, interreflection=False)
    S = separate_acquisition(r.acquisition, channels="green").specular[..., 0]
    fit = fit_torrance_sparrow(S, light_ring(4, 40, 45))
    assert not fit.success and "hardly depends on m" in fit.message
    with pytest.raises(ValueError, match="fit failed: .*hardly depends on m"):
        specular_lobe(S, light_ring(4, 40, 45), fit=True)               # never used silently


def test_fit_bad_input():
    with pytest.raises(ValueError, match="all zero"):
        fit_torrance_sparrow(np.zeros((4, 8, 8)), light_ring(4))
    with pytest.raises(ValueError, match=r"light_dirs must be \(4, 3\)"):
        fit_torrance_sparrow(np.ones((4, 8, 8)), light_ring(3))
