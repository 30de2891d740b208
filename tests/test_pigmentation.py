"""Pigmentation maps (issue 20) against independent truths: renders of a wrinkled relief whose albedo comes from
independent melanin and blood maps through the published spectra (synthetic/chromophores.py), reconstructed by
photometric stereo; the analysis sees only the reconstruction.

These renders' albedo is the Beer–Lambert model the linear methods invert, so the separation tests run ``"ica"``
explicitly (:data:`ICA`); the default ``"layered"`` (a Kubelka–Munk model) is scored on independent Kubelka–Munk
renders in tests/test_pigmentation_bench.py and misses here (docs/pigmentation.md "Layered model")."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from napari_skinps import cli
from napari_skinps.errors import SkinpsError
from napari_skinps.pigmentation import PigmentationError, PigmentationSettings, run_pigmentation, write_pigmentation
from napari_skinps.reconstruction.pipeline import reconstruct, write_reconstruction
from napari_skinps.roi import RoiError
from napari_skinps.synthetic.chromophores import (ChromophoreOptics, chromophore_maps, pigmented_albedo,
                                                  render_pigmented_skin)
from napari_skinps.synthetic.rendering import light_ring
from napari_skinps.synthetic.skin_surface import skin_height_field

N, PS, SEED = 128, 0.065, 3
#: The linear method with the stage's other defaults (low-pass, interreflection correction).
ICA = PigmentationSettings(method="ica")
RGB = ("red", "green", "blue")
#: Absorption vectors of the rendered skin ±20 % per channel from the published ones (melanin, blood).
PERTURBED = [({"red": 1.2, "blue": 0.8}, {"red": 0.8, "green": 1.2}),
             ({"red": 0.8, "blue": 1.2}, {"green": 0.8, "blue": 1.2}),
             ({"green": 1.2}, {"red": 1.2, "blue": 0.8}),
             ({"blue": 1.2}, {"green": 1.2, "blue": 0.8})]


def _r(a, b, mask):
    return float(np.corrcoef(a[mask], b[mask])[0, 1])


def _scene(seed):
    """A strongly wrinkled relief (four deep wrinkles, deep microrelief) and independent chromophore maps of the
    generator's defaults (ordinary light skin: red-albedo SD/mean 7–10 %), not a contrast chosen to pass."""
    surf = skin_height_field((N, N), pixel_size_mm=PS, seed=seed, n_wrinkles=4, wrinkle_depth_mm=(0.2, 0.3),
                             primary_depth_mm=(0.05, 0.08))
    maps = chromophore_maps((N, N), pixel_size_mm=PS, seed=seed)
    high_pass = surf.height_mm - gaussian_filter(surf.height_mm, 1.0 / PS)
    return surf.height_mm, maps, high_pass


@pytest.fixture(scope="module")
def scene():
    return _scene(SEED)


def _render(scene, optics=ChromophoreOptics(), **options):
    h, maps, _ = scene
    # shadows, interreflection, specular highlights and camera noise on; subsurface spread off (it blurs each
    # channel's albedo differently, docs/pigmentation.md "Where it fails")
    sk = render_pigmented_skin(h, pixel_size_mm=PS, light_dirs=light_ring(4, 40, 45), maps=maps, optics=optics,
                               seed=5, subsurface=False, bit_depth=16, **options)
    return sk, reconstruct(sk.acquisition, channels=RGB)


@pytest.fixture(scope="module")
def published(scene):
    return _render(scene)


def _check_separation(res, maps, own=0.95):
    m = res.mask
    r = (_r(res.melanin, maps.melanin, m), _r(res.haemoglobin, maps.haemoglobin, m),
         _r(res.melanin, maps.haemoglobin, m), _r(res.haemoglobin, maps.melanin, m))
    assert min(r[:2]) >= own and max(abs(r[2]), abs(r[3])) <= 0.2, r


def test_the_truths_are_independent(scene):
    _, maps, hp = scene
    everywhere = np.ones(maps.melanin.shape, bool)
    assert abs(_r(maps.melanin, maps.haemoglobin, everywhere)) < 0.05
    assert abs(_r(maps.melanin, hp, everywhere)) < 0.05 and abs(_r(maps.haemoglobin, hp, everywhere)) < 0.05


def test_maps_match_their_truth_on_published_skin(published, scene):
    # measured: ica 0.991 / 0.998 (cross −0.03, 0.08; without the low-pass and interreflection correction 0.970 /
    # 0.995). (Before review this scene had maps of more than the
    # generator's contrast, variation 0.5 and 6 nevi, on seed 3: with them seed 4 gives melanin 0.924.)
    res = run_pigmentation(published[1], PigmentationSettings(method="ica"))
    _check_separation(res, scene[1])
    assert res.melanin.dtype == np.float32 and res.melanin.shape == (N, N)


def test_fixed_vectors_are_an_approximation(published, scene):
    """The published vectors on skin rendered with the published spectra miss the target (the LED bands' average
    bends −ln ρ): measured melanin 0.959 (cross with blood −0.22), haemoglobin 0.999; ICA does better."""
    fixed = run_pigmentation(published[1], PigmentationSettings(method="fixed"))
    ica = run_pigmentation(published[1], PigmentationSettings(method="ica"))
    maps, m = scene[1], fixed.mask
    assert _r(fixed.melanin, maps.melanin, m) >= 0.9 and _r(fixed.haemoglobin, maps.haemoglobin, m) >= 0.95
    assert abs(_r(fixed.melanin, maps.haemoglobin, m)) > abs(_r(ica.melanin, maps.haemoglobin, m))


@pytest.mark.parametrize("seed", [4, 11])
def test_ica_on_other_skins(seed):
    # other reliefs and maps of the same generator; measured melanin 0.997, 0.992, haemoglobin 0.999, 0.986
    h, maps, _ = _scene(seed)
    sk = render_pigmented_skin(h, pixel_size_mm=PS, light_dirs=light_ring(4, 40, 45), maps=maps, seed=5,
                               subsurface=False, bit_depth=16)
    _check_separation(run_pigmentation(reconstruct(sk.acquisition, channels=RGB), ICA), maps)


@functools.lru_cache(maxsize=None)
def _perturbed(k):
    """(reconstruction, truth maps) of the default scene rendered with absorption vectors PERTURBED[k]."""
    scene = _scene(SEED)
    optics = ChromophoreOptics(melanin_scale=PERTURBED[k][0], haemoglobin_scale=PERTURBED[k][1])
    return _render(scene, optics)[1], scene[1]


@pytest.mark.parametrize("k", range(len(PERTURBED)))
def test_ica_does_not_need_the_absorption_vectors(k):
    """What plain ICA (no low-pass, no interreflection correction) reaches with vectors ±20 % off (measured melanin
    0.925, 0.942, 0.971, 0.987; haemoglobin ≥ 0.985; |cross| ≤ 0.09): above 0.9 on every skin; the fixed vectors
    on the first: melanin 0.35, −0.92 with blood."""
    rec, maps = _perturbed(k)
    _check_separation(run_pigmentation(rec, PigmentationSettings(method="ica", smoothing_px=0,
                                                                        interreflection_correction=False)),
                      maps, own=0.9)
    if k == 0:  # the same skin defeats the published vectors: melanin mixed with blood
        fixed = run_pigmentation(rec, PigmentationSettings(method="fixed"))
        assert _r(fixed.melanin, maps.melanin, fixed.mask) < 0.8


@pytest.mark.parametrize("k", range(len(PERTURBED)))
def test_ica_perturbed_vectors_reach_the_target(k):
    """The issue's target (≥ 0.95 with vectors ±20 %) with the defaults (1 px low-pass of the density, interreflection
    correction): measured melanin 0.992, 0.970, 0.993, 0.993, haemoglobin ≥ 0.992, |cross| ≤ 0.09. Plain ICA gives
    0.925 and 0.942 on the first two: the camera noise the unmixing amplifies (noise-free renders 0.988, 0.971);
    the low-pass alone 0.981, 0.969."""
    rec, maps = _perturbed(k)
    _check_separation(run_pigmentation(rec, PigmentationSettings(method="ica")), maps)


def test_maps_are_shading_free(published, scene):
    _, maps, hp = scene
    res = run_pigmentation(published[1], ICA)
    m = res.mask
    for est, truth in ((res.melanin, maps.melanin), (res.haemoglobin, maps.haemoglobin)):
        assert abs(_r(est, hp, m)) <= 0.1                          # measured +0.026, +0.004
        assert abs(_r(est, hp, m) - _r(truth, hp, m)) <= 0.05      # beyond the truth's own


def test_faint_pigmentation_is_shading_free():
    """Skin with little pigment contrast (variation 0.15, no nevi, red albedo SD/mean 2 %). Interreflection raises
    the PS albedo in grooves by 1 + kρ per channel, an OD shift along the albedo ρ, 9° from melanin's direction:
    without the correction melanin correlates −0.195 with the relief's high-pass (truth −0.048; plain ICA −0.17,
    r 0.78 with its truth). Measured with it: −0.027 and +0.073 (truths −0.048, +0.065), melanin 0.963,
    haemoglobin 0.997, cross ≤ 0.14."""
    h, _, hp = _scene(SEED)
    maps = chromophore_maps((N, N), pixel_size_mm=PS, seed=SEED, variation=0.15, n_nevi=0, n_erythema=2)
    sk = render_pigmented_skin(h, pixel_size_mm=PS, light_dirs=light_ring(4, 40, 45), maps=maps, seed=5,
                               subsurface=False, bit_depth=16)
    rec = reconstruct(sk.acquisition, channels=RGB)
    res = run_pigmentation(rec, ICA)
    m = res.mask
    for est, truth in ((res.melanin, maps.melanin), (res.haemoglobin, maps.haemoglobin)):
        assert abs(_r(est, hp, m)) <= 0.1 and abs(_r(est, hp, m) - _r(truth, hp, m)) <= 0.05
    _check_separation(res, maps)
    assert res.corrections["interreflection"]["unexplained_grey_rms_od"] > 0
    uncorrected = run_pigmentation(rec, PigmentationSettings(method="ica", interreflection_correction=False))
    assert _r(uncorrected.melanin, hp, m) < -0.15                  # what the correction removes


def test_ica_is_deterministic(published):
    a = run_pigmentation(published[1], ICA)
    b = run_pigmentation(published[1], ICA)
    assert np.array_equal(a.melanin, b.melanin, equal_nan=True)
    assert a.vectors.angle_to_published_deg["melanin"] < 15 and a.vectors.angle_to_published_deg["haemoglobin"] < 15


def test_masks_are_respected(scene):
    h, maps, _ = scene
    mask = np.ones((N, N), bool)
    mask[40:60, 50:90] = False                                       # a hole in the acquisition's mask
    sk = render_pigmented_skin(h, pixel_size_mm=PS, light_dirs=light_ring(4, 40, 45), maps=maps, seed=5,
                               subsurface=False, bit_depth=8, exposure=1.6)   # over-exposed: highlights clip
    acq = sk.acquisition.replace(mask=mask)
    saturated = np.any([acq.saturated(c).any(axis=0) for c in RGB], axis=0)
    assert saturated[mask].sum() > 20
    res = run_pigmentation(reconstruct(acq, channels=RGB), PigmentationSettings())
    for name in ("melanin", "haemoglobin", "residual"):
        assert np.isnan(res.map(name)[~mask]).all()
        assert np.isnan(res.map(name)[saturated]).all()              # no albedo from a clipped highlight
        assert np.isfinite(res.map(name)[res.mask]).all()
    assert res.excluded["shadow_or_highlight"] >= saturated[mask].sum()
    kept = run_pigmentation(reconstruct(acq, channels=RGB), PigmentationSettings(exclude_rejected=False))
    assert np.isfinite(kept.melanin[saturated & mask]).any()


def test_colour_correction_from_the_calibration(published):
    from napari_skinps.calibration.colour_correction import ColourCorrection
    from napari_skinps.calibration.file import Calibration

    # a diagonal CCM scales each channel: OD shifts by −ln(gain), the ICA directions stay, the maps shift by a
    # constant that the published geometry gives (without the interreflection correction, which uses the albedo's
    # colour, i.e. the gains, by design)
    gains = np.array([0.8, 1.0, 1.25])
    cal = Calibration(colour_correction=ColourCorrection(np.diag(gains), "Cheung 2004", {"terms": 3}))
    settings = PigmentationSettings(method="ica", interreflection_correction=False)
    plain = run_pigmentation(published[1], settings)
    corrected = run_pigmentation(published[1], settings, calibration=cal)
    assert corrected.colour_corrected and not plain.colour_corrected
    from napari_skinps.pigmentation.vectors import plane_basis

    mixing = np.stack([plain.vectors.melanin, plain.vectors.haemoglobin], axis=1)
    shift = np.linalg.solve(mixing, plane_basis() @ -np.log(gains))
    m = plain.mask
    assert np.allclose(corrected.melanin[m] - plain.melanin[m], shift[0], atol=1e-3)
    assert np.allclose(corrected.haemoglobin[m] - plain.haemoglobin[m], shift[1], atol=1e-3)


def test_roi_statistics(published):
    res = run_pigmentation(published[1], PigmentationSettings(thresholds={"melanin": 0.3}),
                           rois=["a=rect:0,0,2,3", "b=rect:4,4,8,8"])
    rows = {(r["roi"], r["chromophore"], r["statistic"]): r for r in res.statistics}
    assert {k[0] for k in rows} == {"a", "b"} and {k[1] for k in rows} == {"melanin", "haemoglobin"}
    assert set(rows[("a", "melanin", "mean")]) == {"roi", "chromophore", "statistic", "value", "unit"}
    # rectangle a: rows 0..2 mm → pixels 0..30 (centres at i·0.065 ≤ 2), columns 0..46
    block = res.melanin[0:31, 0:47]
    assert rows[("a", "melanin", "mean")]["value"] == pytest.approx(float(np.nanmean(block)), rel=1e-5)
    assert rows[("a", "melanin", "relative_variation")]["value"] == pytest.approx(
        float(np.nanstd(block) / np.nanmean(block)), rel=1e-4)
    area = rows[("a", "melanin", "area_above_threshold")]
    assert area["unit"] == "mm²" and area["value"] == pytest.approx(float((block > 0.3).sum()) * PS ** 2)
    assert rows[("a", "melanin", "threshold")]["value"] == 0.3


def test_cli_end_to_end(published, tmp_path, capsys):
    from napari_skinps.io.native import read_height_tiff

    rec_dir = write_reconstruction(published[1], tmp_path / "rec")
    out = tmp_path / "pig"
    assert cli.main(["pigmentation", str(rec_dir), "-o", str(out), "--roi", "cheek=rect:1,1,5,5", "-q"]) == 0
    printed = capsys.readouterr().out
    assert "cheek: melanin: mean" in printed and "cheek: haemoglobin" in printed
    assert sorted(p.name for p in out.iterdir()) == ["haemoglobin.tif", "melanin.tif", "pigmentation.json",
                                                     "residual.tif"]
    mel, ps, unit = read_height_tiff(out / "melanin.tif", height_unit="mm")
    assert mel.dtype == np.float32 and ps == pytest.approx(PS) and mel.shape == (N, N)
    in_memory = run_pigmentation(published[1], PigmentationSettings())  # the folder gives what memory gives
    assert np.allclose(mel, in_memory.melanin, equal_nan=True, atol=1e-4)
    report = json.loads((out / "pigmentation.json").read_text())  # strict JSON (no NaN tokens)
    stats = {(r["roi"], r["chromophore"], r["statistic"]): r["value"] for r in report["statistics"]}
    assert stats[("cheek", "melanin", "mean")] == pytest.approx(float(np.nanmean(mel[16:77, 16:77])), rel=1e-4)
    assert report["vectors"]["method"] == "layered" and report["map_unit"] == "volume fraction"
    # the same folder again needs --overwrite; the fixed method then replaces it
    assert cli.main(["pigmentation", str(rec_dir), "-o", str(out), "-q"]) == 1
    assert cli.main(["pigmentation", str(rec_dir), "-o", str(out), "--method", "fixed", "--overwrite", "-q",
                     "--smoothing-px", "0", "--no-interreflection-correction"]) == 0
    report = json.loads((out / "pigmentation.json").read_text())
    assert report["vectors"]["method"] == "fixed" and report["corrections"] == {"smoothing_px": 0.0}
    # never into the input
    assert cli.main(["pigmentation", str(rec_dir), "-o", str(rec_dir / "pig"), "-q"]) == 1


def test_bad_input(published, tmp_path, capsys):
    rec = published[1]
    with pytest.raises(PigmentationError, match="method 'pca' is unknown"):
        PigmentationSettings(method="pca")
    with pytest.raises(PigmentationError, match="smoothing_px must be between 0 and 50"):
        PigmentationSettings(smoothing_px=-1)
    with pytest.raises(PigmentationError, match="unknown chromophore"):
        PigmentationSettings(thresholds={"carotene": 0.1})
    with pytest.raises(PigmentationError, match="no blue channel"):
        run_pigmentation(reconstruct(published[0].acquisition, channels=("red", "green")))
    with pytest.raises(RoiError, match="outside"):
        run_pigmentation(rec, rois=["far=rect:50,50,60,60"])
    flat = render_pigmented_skin(np.zeros((48, 48), np.float32), pixel_size_mm=PS,
                                 light_dirs=light_ring(4, 40, 45), seed=1, noise=False, specular=False,
                                 maps=chromophore_maps((48, 48), pixel_size_mm=PS, seed=1, n_nevi=0,
                                                       n_erythema=0, variation=0.0))
    with pytest.raises(PigmentationError, match="one colour direction"):  # uniform skin: nothing to separate
        run_pigmentation(reconstruct(flat.acquisition, channels=RGB), ICA)
    for exc in (PigmentationError, RoiError):
        assert issubclass(exc, SkinpsError) and issubclass(exc, ValueError)
    assert cli.main(["pigmentation", str(tmp_path / "missing"), "-o", str(tmp_path / "o"), "-q"]) == 1
    assert "missing" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["pigmentation", str(tmp_path), "-o", str(tmp_path / "o"), "--method", "pca"])


def test_albedo_model_follows_the_published_spectra():
    # more melanin darkens blue most, more blood darkens green most (Jacques 1998, Prahl 1999)
    base = chromophore_maps((8, 8), pixel_size_mm=PS, seed=0, n_nevi=0, n_erythema=0, variation=0.0)
    more_m = type(base)(base.melanin * 3, base.haemoglobin)
    more_h = type(base)(base.melanin, base.haemoglobin * 3)
    a0, am, ah = (pigmented_albedo(m) for m in (base, more_m, more_h))
    dm = {c: np.log(a0[c] / am[c]).mean() for c in RGB}
    dh = {c: np.log(a0[c] / ah[c]).mean() for c in RGB}
    assert dm["blue"] > dm["green"] > dm["red"] > 0
    assert dh["green"] > dh["red"] > 0 and dh["green"] > 3 * dh["red"]
    assert 0.45 < a0["red"].mean() < 0.65 and a0["red"].mean() > a0["green"].mean() > a0["blue"].mean()


def test_write_pigmentation_from_memory(published, tmp_path):
    from napari_skinps.errors import OutputExistsError
    from napari_skinps.io.native import read_height_tiff

    res = run_pigmentation(published[1], PigmentationSettings(), rois=None)
    out = write_pigmentation(res, tmp_path / "pig")
    hb, ps, _ = read_height_tiff(out / "haemoglobin.tif", height_unit="mm")
    assert ps == pytest.approx(PS) and np.array_equal(hb, res.haemoglobin, equal_nan=True)
    record = json.loads((out / "pigmentation.json").read_text())
    assert record["statistics"] == json.loads(json.dumps(res.statistics))
    assert {r["roi"] for r in record["statistics"]} == {"whole map"}
    with pytest.raises(OutputExistsError):
        write_pigmentation(res, out)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("keep me")
    with pytest.raises(OutputExistsError):                              # never replaces a folder not ours
        write_pigmentation(res, tmp_path / "other", overwrite=True)
    assert (tmp_path / "other" / "notes.txt").read_text() == "keep me"


def test_cli_uses_the_calibration_colour_matrix(published, tmp_path):
    from napari_skinps.calibration.colour_correction import ColourCorrection
    from napari_skinps.calibration.file import Calibration, write_calibration

    cal = write_calibration(Calibration(colour_correction=ColourCorrection(np.diag([0.8, 1.0, 1.25]), "Cheung 2004",
                                                                           {"terms": 3})), tmp_path / "cal.json")
    rec_dir = write_reconstruction(published[1], tmp_path / "rec")
    out = tmp_path / "pig"
    assert cli.main(["pigmentation", str(rec_dir), "-o", str(out), "--calibration", str(cal), "-q"]) == 0
    assert json.loads((out / "pigmentation.json").read_text())["colour_corrected"] is True


def test_kubelka_layer_against_its_analytic_limits():
    """Kubelka's layer (pigmentation/layered.py) against closed forms: a non-absorbing layer remits Sd/(1 + Sd)
    and transmits 1/(1 + Sd) (Kubelka 1948, K → 0); a thick one remits R∞ = a − √(a² − 1); energy: R + T ≤ 1."""
    from napari_skinps.pigmentation.layered import _layer

    s, d = np.array([0.5, 2.0, 3.5]), np.array([0.06, 0.1, 1.0])
    r, t = _layer(1e-9 * s, s, d)
    assert np.allclose(r, s * d / (1 + s * d), rtol=1e-4) and np.allclose(t, 1 / (1 + s * d), rtol=1e-4)
    k = np.array([0.3, 3.0, 12.0])
    r, t = _layer(k, s, 50.0)
    a = 1 + k / s
    assert np.allclose(r, a - np.sqrt(a * a - 1), rtol=1e-6) and np.all(t < 1e-6)
    r, t = _layer(k, s, d)
    assert np.all((r > 0) & (t > 0) & (r + t < 1))


def test_layered_inversion_with_unknown_gains_and_interreflection():
    """The layered model's own albedo of independent maps (smooth fields + spots), times unknown per-channel
    gains (0.8, 1.0, 1.25) and a one-bounce interreflection 1 + kρ (k up to 0.3 in grooves): the maps correlate
    ≥ 0.99 with their truths (measured 0.99996, 0.997), the gains change them by < 1e-3 of their range (measured
    2e-6: the median pin absorbs them), and with the interreflection the maps still reach 0.9998, 0.994, their r
    with k +0.019, +0.062 (leaving out the normal instead of ρ's direction: melanin −0.197)."""
    from napari_skinps.pigmentation.density import optical_density
    from napari_skinps.pigmentation.layered import forward_reflectance, layered_maps

    maps = chromophore_maps((96, 96), pixel_size_mm=PS, seed=SEED)
    k = 0.3 * np.clip(-_scene(4)[2][-96:, -96:] / 0.02, 0, 1)           # grooves of another relief: more bounce
    every = np.ones_like(k, bool)
    # independent truths (the method's assumption): their sample correlations are small
    assert abs(_r(maps.melanin, maps.haemoglobin, every)) < 0.05
    assert max(abs(_r(t, k, every)) for t in (maps.melanin, maps.haemoglobin)) < 0.05
    rho = forward_reflectance(maps.melanin, maps.haemoglobin)
    mask = np.ones((96, 96), bool)
    valid = np.flatnonzero(mask)
    out = {}
    bounced = rho * (1 + k[..., None] * rho)
    for name, albedo in (("plain", rho), ("gains", rho * [0.8, 1.0, 1.25]), ("bounce", bounced)):
        out[name] = layered_maps(optical_density(albedo.astype(np.float32), mask, planes=True), valid)
    mel, hb, fit = out["plain"]
    assert _r(mel, maps.melanin, mask) >= 0.99 and _r(hb, maps.haemoglobin, mask) >= 0.99
    assert fit["surface_distance_rms_od"] < 0.01                        # the median pin's offset only
    for i, truth in enumerate((maps.melanin, maps.haemoglobin)):
        assert np.abs(out["gains"][i] - out["plain"][i]).max() < 1e-3 * np.ptp(truth)
    bounce = out["bounce"]
    assert _r(bounce[0], maps.melanin, mask) >= 0.99 and _r(bounce[1], maps.haemoglobin, mask) >= 0.99
    assert abs(_r(bounce[0], k, mask)) <= 0.05 and abs(_r(bounce[1], k, mask)) <= 0.1
    nearest = layered_maps(optical_density(bounced.astype(np.float32), mask, planes=True), valid,
                           interreflection=False)
    assert _r(nearest[0], k, mask) < -0.15                              # what leaving out ρ's direction removes
