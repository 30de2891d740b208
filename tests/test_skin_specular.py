"""Skin specular defaults and the fit of ρs and m to specular images of near-flat skin drawn from the textbook
Torrance–Sparrow and Fresnel formulas (tests/polarisation_truth.py)."""

from dataclasses import asdict

import numpy as np
import pytest

from napari_skinps.polarisation.separation import PolarisationError
from napari_skinps.reflectance import TorranceSparrowParams
from napari_skinps.synthetic.rendering import light_ring
from napari_skinps.synthetic.rendering_polarised import render_polarised
from polarisation_truth import fresnel_rs_rp, sinusoid_normals, ts_image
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


def test_default_is_the_lobe_the_renderer_draws():
    r = render_polarised(np.zeros((8, 8), np.float32), pixel_size_mm=0.05, light_dirs=light_ring(4), noise=False)
    assert r.acquisition.metadata.extra["render_settings"]["specular"] == asdict(SKIN_SPECULAR_DEFAULT.params)


L2 = np.concatenate([light_ring(4, 30, 0), light_ring(4, 50, 0)])   # two rings: a spread of light–normal angles
#: azimuths 0, 90, 180, 270 per ring with the LED polarisers along y: s-, p-, s-, p-polarised
STATES = ["s", "p"] * 4


def _relief(noise=0.0):
    """Normals of a gentle sinusoid (slopes ≤ 2°), from its derivatives; with noise, of a slightly rougher one."""
    n = sinusoid_normals((64, 64), 0.05, 0.01, 3.1, 2.3)
    if noise:
        n = n + noise * np.random.default_rng(1).standard_normal(n.shape) * [1, 1, 0]
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return n


def _polarised_images(normals, rho_s, m):
    """Specular images through a parallel analyser: the closed-form lobe with R_s or R_p per light, and the gain
    R_state/F that :func:`fit_torrance_sparrow` takes (F at l·h, the same for every pixel of one light)."""
    S = np.stack([ts_image(normals, L2[k:k + 1], rho_s=rho_s, m=m, n=1.38, reflectance=st)[0]
                  for k, st in enumerate(STATES)])
    half = np.arccos(np.clip((L2 + [0, 0, 1]) / np.linalg.norm(L2 + [0, 0, 1], axis=1, keepdims=True), -1, 1)[:, 2])
    R_s, R_p = fresnel_rs_rp(half, 1.38)
    gain = np.where(np.array(STATES) == "s", R_s, R_p) / ((R_s + R_p) / 2)
    return S, gain


@pytest.mark.parametrize("rho_s, m", [(0.3, 0.3), (0.8, 0.2)])
def test_fit_recovers_a_closed_form_lobe(rho_s, m):
    """Images from the textbook Torrance–Sparrow formula (tests/polarisation_truth.py), not from the package."""
    normals = _relief(noise=0.02)
    S = ts_image(normals, L2, rho_s=rho_s, m=m, n=1.38)
    fit = fit_torrance_sparrow(S, L2)                                   # flat normals: near-flat skin
    assert fit.success and abs(fit.params.rho_s / rho_s - 1) < 0.05 and abs(fit.params.m / m - 1) < 0.05, fit  # ≤ 1.9 %
    exact = fit_torrance_sparrow(S, L2, normals=normals)                # the true normals: the formula's values
    assert abs(exact.params.rho_s / rho_s - 1) < 1e-3 and abs(exact.params.m / m - 1) < 1e-3, exact
    assert exact.r2 > 0.999999


def test_fit_of_polarised_images_with_the_fresnel_gain():
    """Separated specular of s- and p-polarised LEDs: R_s/F and R_p/F per light (textbook Fresnel) as light_gain."""
    normals = _relief()
    S, gain = _polarised_images(normals, 0.3, 0.3)
    assert gain.max() / gain.min() > 1.3                                # s and p differ enough to matter
    fit = fit_torrance_sparrow(S, L2, normals=normals, light_gain=gain)
    assert abs(fit.params.rho_s / 0.3 - 1) < 1e-3 and abs(fit.params.m / 0.3 - 1) < 1e-3, fit
    assert fit.r2 > 0.999999
    # without the gain the s/p difference is left unexplained (measured R² 0.944)
    assert fit_torrance_sparrow(S, L2, normals=normals).r2 < 0.97


def test_fit_is_independent_of_the_image_units():
    """Camera counts instead of relative radiance: the same m, ρs in counts (the amplitude is solved in closed
    form; an iterative fit started at ρs 0.15 used to stop far from ~1e4 counts)."""
    n = _relief()
    S = ts_image(n, L2, rho_s=0.15, m=0.35, n=1.38)
    a, b = fit_torrance_sparrow(S, L2, normals=n), fit_torrance_sparrow(S * 65535.0, L2, normals=n)
    assert a.success and b.success and b.params.m == pytest.approx(a.params.m, rel=1e-4)
    assert b.params.rho_s == pytest.approx(65535.0 * a.params.rho_s, rel=1e-4)
    assert a.params.m == pytest.approx(0.35, rel=1e-3)


def test_fit_reports_failure_when_the_lobe_explains_nothing_or_m_is_not_identifiable():
    from napari_skinps.polarisation.skin_specular import specular_lobe

    noise = np.random.default_rng(0).random((4, 32, 32))
    fit = fit_torrance_sparrow(noise, light_ring(4, 40, 45))            # no lobe at all: R² ≈ 0
    assert not fit.success and "R²" in fit.message
    # flat normals, every light at one elevation: all observations see the same angle, m cannot be found
    L = light_ring(4, 40, 45)
    S = ts_image(np.broadcast_to([0.0, 0.0, 1.0], (48, 48, 3)), L, rho_s=0.15, m=0.35, n=1.38)
    S = S + 1e-4 * np.random.default_rng(2).standard_normal(S.shape)
    fit = fit_torrance_sparrow(S, L)
    assert not fit.success and "hardly depends on m" in fit.message
    with pytest.raises(PolarisationError, match="fit failed: .*hardly depends on m"):
        specular_lobe(S, L, fit=True)                                   # never used silently


def test_fit_bad_input():
    with pytest.raises(ValueError, match="all zero"):
        fit_torrance_sparrow(np.zeros((4, 8, 8)), light_ring(4))
    with pytest.raises(ValueError, match=r"light_dirs must be \(4, 3\)"):
        fit_torrance_sparrow(np.ones((4, 8, 8)), light_ring(3))


def _fit_report(folder, **fit):
    """A polarisation output's report.json holding a red-channel fit (the schema specular-table reads)."""
    import json

    folder.mkdir()
    (folder / "report.json").write_text(json.dumps(
        {"command": "polarisation", "shape_from_specular": {"channels": {"red": {"fit": fit}}}}))


def test_read_fit_manifest_reads_the_fits_and_names_the_bad_line(tmp_path):
    from napari_skinps.errors import InputNotFoundError
    from napari_skinps.polarisation.lobe_tables import read_fit_manifest

    _fit_report(tmp_path / "a", rho_s=0.2, m=0.3, eta=1.4, success=True)
    _fit_report(tmp_path / "b", rho_s=0.4, m=0.5, eta=1.38, success=True)
    man = tmp_path / "m.csv"
    man.write_text(f"subject_id,skin_type,polarisation_dir\nS1,II,a\nS2,IV,{tmp_path / 'b'}\n")  # relative, absolute
    fits, types, subjects = read_fit_manifest(man, "red")
    assert [(f.rho_s, f.m, f.eta) for f in fits] == [(0.2, 0.3, 1.4), (0.4, 0.5, 1.38)]
    assert types == ["II", "IV"] and subjects == ["S1", "S2"]
    with pytest.raises(PolarisationError, match=r"m.csv, line 2: .*holds no green fit"):
        read_fit_manifest(man, "green")
    _fit_report(tmp_path / "c", rho_s=0.2, m=0.3, eta=1.4, success=False)
    man.write_text("subject_id,skin_type,polarisation_dir\nS1,II,a\nS3,II,c\n")
    with pytest.raises(PolarisationError, match="line 3: the red fit in .*did not converge"):
        read_fit_manifest(man, "red")
    man.write_bytes(b"subject_id,skin_type,polarisation_dir\nS\xff1,II,a\n")     # Latin-1, not UTF-8
    with pytest.raises(PolarisationError, match="m.csv.*not UTF-8"):
        read_fit_manifest(man, "red")
    man.write_text("subject_id,polarisation_dir\nS1,a\n")
    with pytest.raises(PolarisationError, match="m.csv: a manifest needs the columns.*missing skin_type"):
        read_fit_manifest(man, "red")
    with pytest.raises(InputNotFoundError, match="nothing.csv: no such manifest"):
        read_fit_manifest(tmp_path / "nothing.csv", "red")
