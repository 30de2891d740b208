"""Pigmentation maps (issue 20) on independent renders: a two-layer Kubelka–Munk skin per wavelength (not the
Beer–Lambert model the method inverts), path-traced by Mitsuba 3 with interreflection, seen through the rig's
dies and a measured camera with crosstalk, camera noise added (benchmarks/physics/chromophores.py; committed in
tests/data/physics/pigmentation/). The analysis sees only the photometric-stereo reconstruction; numpy only.

The issue's targets are asserted as they are, on the stage's defaults (method ``"layered"``: a Kubelka–Munk
model with the project's own spectra, epidermis, saturation and LED bands — not the script's — inverted per pixel;
no parameter chosen on these scenes, docs/pigmentation.md "Layered model"). Where a scene misses one, the test
is an ``xfail(strict=True)`` naming the measured number (:data:`MISSED`; none now): a method that meets it turns
the test red until the mark is removed.
A second, physically different skin-colour model (``MC_SCENES``, benchmarks/physics/chromophores_mc.py): the
remittance of a two-layer slab by Monte-Carlo radiative transfer (Mitsuba's ``volpath``, dielectric boundary η 1.4),
tabulated over melanin × blood and interpolated per pixel; ``layered``, ``ica`` and ``fixed`` are scored there
against the same targets, misses as strict xfails (:data:`MC_MISSED`).
``python tests/test_pigmentation_bench.py`` prints the tables of docs/pigmentation.md.
"""

from __future__ import annotations

import functools
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from napari_skinps.pigmentation import PigmentationSettings, run_pigmentation
from napari_skinps.reconstruction.pipeline import reconstruct
from napari_skinps.validation.bench import load_bench_scene

FOLDER = Path(__file__).resolve().parent / "data" / "physics" / "pigmentation"
SCENES = ("pig-cross-nominal-31", "pig-cheek-nominal-32", "pig-forehead-perturbed-33", "pig-cross-perturbed-34")
RGB = ("red", "green", "blue")
#: The issue's targets: own truth, the other chromophore's truth, the height's high-pass (σ 1 mm).
OWN, OTHER, RELIEF = 0.95, 0.2, 0.1
#: Measured misses of the defaults: (scene, chromophore, measure) → reason, as strict xfails. Empty since the
#: default became the layered Kubelka–Munk inversion (method "layered"); ICA (the previous default) missed 11 of
#: the 24 (the table, docs/pigmentation.md "Independent evidence").
MISSED: dict = {}
MC_SCENES = ("mc-cheek-nominal-35", "mc-forehead-nominal-36")
MC_METHODS = ("layered", "ica", "fixed")
#: Measured misses on the Monte-Carlo skin: (scene, method, chromophore, measure) → reason (strict xfails). The
#: default ``layered`` meets all 12 of its targets; ``ica`` and ``fixed`` miss 18 of their 24 (docs/pigmentation.md).
MC_MISSED: dict = {
    ("mc-cheek-nominal-35", "ica", "melanin", "own"): "measured r +0.893",
    ("mc-cheek-nominal-35", "ica", "melanin", "other"): "measured r +0.349",
    ("mc-cheek-nominal-35", "ica", "haemoglobin", "own"): "measured r +0.821",
    ("mc-cheek-nominal-35", "ica", "haemoglobin", "other"): "measured r -0.411",
    ("mc-cheek-nominal-35", "fixed", "melanin", "own"): "measured r +0.914",
    ("mc-cheek-nominal-35", "fixed", "melanin", "other"): "measured r -0.378",
    ("mc-cheek-nominal-35", "fixed", "haemoglobin", "own"): "measured r +0.808",
    ("mc-cheek-nominal-35", "fixed", "haemoglobin", "other"): "measured r +0.366",
    ("mc-forehead-nominal-36", "ica", "melanin", "own"): "measured r +0.846",
    ("mc-forehead-nominal-36", "ica", "melanin", "other"): "measured r -0.393",
    ("mc-forehead-nominal-36", "ica", "haemoglobin", "own"): "measured r +0.755",
    ("mc-forehead-nominal-36", "ica", "haemoglobin", "other"): "measured r +0.613",
    ("mc-forehead-nominal-36", "ica", "haemoglobin", "relief"): "measured r +0.171",
    ("mc-forehead-nominal-36", "fixed", "melanin", "own"): "measured r +0.924",
    ("mc-forehead-nominal-36", "fixed", "melanin", "other"): "measured r -0.246",
    ("mc-forehead-nominal-36", "fixed", "haemoglobin", "own"): "measured r +0.832",
    ("mc-forehead-nominal-36", "fixed", "haemoglobin", "other"): "measured r +0.456",
    ("mc-forehead-nominal-36", "fixed", "haemoglobin", "relief"): "measured r +0.169",
}


def _r(a, b, mask) -> float:
    return float(np.corrcoef(a[mask], b[mask])[0, 1])


@functools.lru_cache(maxsize=None)
def _scene(name):
    s = load_bench_scene(FOLDER / f"{name}.npz")
    with np.load(s.path) as z:
        truth = {"melanin": z["melanin_fraction"].astype(np.float64),
                 "haemoglobin": z["blood_fraction"].astype(np.float64), "albedo": z["albedo_rgb"].astype(np.float64)}
    h = s.height_mm.astype(np.float64)
    truth["high_pass"] = h - gaussian_filter(h, 1.0 / s.pixel_size_mm)
    return s, truth, reconstruct(s.acquisition(), channels=RGB)


@functools.lru_cache(maxsize=None)
def _measures(name, method=None) -> dict:
    """``{(chromophore, measure): r}`` of the stage's defaults (or ``method``) on scene ``name``."""
    s, truth, rec = _scene(name)
    res = run_pigmentation(rec, PigmentationSettings() if method is None else PigmentationSettings(method=method))
    m = res.mask & s.mask
    other = {"melanin": "haemoglobin", "haemoglobin": "melanin"}
    return {**{(c, "own"): _r(res.map(c), truth[c], m) for c in other},
            **{(c, "other"): _r(res.map(c), truth[other[c]], m) for c in other},
            **{(c, "relief"): _r(res.map(c), truth["high_pass"], m) for c in other},
            **{(c, "truth_relief"): _r(truth[c], truth["high_pass"], m) for c in other}}


def test_scenes_are_what_the_script_says():
    """The committed renders: independent truth maps (their own sample correlation small, so that |r| ≤ 0.2 with
    the other's truth is reachable), the nominal and the ±20 % per-band optics, the camera's crosstalk, noise;
    ≤ 3 MB in all."""
    assert sum((FOLDER / f"{n}.npz").stat().st_size for n in SCENES) <= 3e6
    for name in SCENES:
        s, truth, _ = _scene(name)
        assert s.images.shape == (4, 128, 128, 3) and s.meta["optics"] in name and s.meta["max_depth"] >= 12
        assert abs(_r(truth["melanin"], truth["haemoglobin"], s.mask)) <= 0.07
        share = np.asarray(s.meta["crosstalk_channel_by_die"])
        assert np.all(share[[0, 1, 2], [1, 2, 1]] >= 0.1)  # real crosstalk: red←green, green←blue, blue←green
        assert s.meta["noise"]["full_well_e"] > 0 and s.meta["variant"].startswith("llvm")


@pytest.mark.parametrize("name", SCENES + MC_SCENES)
def test_ps_albedo_is_the_rendered_colour(name):
    """Photometric stereo recovers the camera-RGB albedo the script computed without interreflection (the
    texture is aligned with the pixels; the relief's interreflection raises it slightly): r ≥ 0.99 per channel,
    median ratio within 1.5 %. Measured r 0.994–0.999, ratio 1.001–1.007."""
    s, truth, rec = _scene(name)
    for i, c in enumerate(RGB):
        a = np.asarray(rec[c].albedo, np.float64)
        assert _r(a, truth["albedo"][..., i], s.mask) >= 0.99, c
        assert abs(np.median(a[s.mask] / truth["albedo"][..., i][s.mask]) - 1) <= 0.015, c


def _cases():
    for name in SCENES:
        for chrom in ("melanin", "haemoglobin"):
            for measure in ("own", "other", "relief"):
                reason = MISSED.get((name, chrom, measure))
                marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
                yield pytest.param(name, chrom, measure, marks=marks, id=f"{name}-{chrom}-{measure}")


@pytest.mark.parametrize("name, chrom, measure", list(_cases()))
def test_issue_targets(name, chrom, measure):
    """r ≥ 0.95 with the own truth, |r| ≤ 0.2 with the other chromophore's truth, |r| ≤ 0.1 with the height's
    high-pass — the stage's defaults (layered model, 1 px low-pass, interreflection direction left out).
    Measured melanin 0.989–0.991, haemoglobin 0.955–0.965, |other| ≤ 0.062, |relief| ≤ 0.057."""
    r = _measures(name)[(chrom, measure)]
    if measure == "own":
        assert r >= OWN, r
    else:
        assert abs(r) <= (OTHER if measure == "other" else RELIEF), r


def test_mc_scenes_are_what_the_script_says():
    """The Monte-Carlo skin: the slab table's own noise < 1 % (standard error of each render's mean), its
    remittance falls with melanin and with blood at every wavelength (beyond 3 standard errors where it rises), it
    is not the Kubelka–Munk skin (differs by > 5 % somewhere in the grid), the truth maps independent, ≤ 2 MB."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks" / "physics"))
    files = [FOLDER / f"{n}.npz" for n in MC_SCENES] + [FOLDER / "mc-lut-slab.npz"]
    assert sum(f.stat().st_size for f in files) <= 2e6
    with np.load(FOLDER / "mc-lut-slab.npz") as z:
        r, se = z["reflectance"].astype(np.float64), z["standard_error"].astype(np.float64)
        meta = json.loads(str(z["meta"]))
    assert np.all(se / r < 0.01), float((se / r).max())
    for axis in (0, 1):  # more pigment, less remittance
        n = r.shape[axis]
        se_pair = np.hypot(se.take(range(n - 1), axis), se.take(range(1, n), axis))
        assert np.all(np.diff(r, axis=axis) <= 3 * se_pair), axis
    mm, bb = np.meshgrid(meta["grid_melanin"], meta["grid_blood"], indexing="ij")
    from chromophores import BINS_NM, km_reflectance  # numpy + scipy only (no Mitsuba)

    assert np.abs(km_reflectance(mm, bb, BINS_NM) / r - 1).max() > 0.05
    for name in MC_SCENES:
        s, truth, _ = _scene(name)
        assert s.images.shape == (4, 128, 128, 3) and s.meta["material"] == "mc_skin_nominal"
        assert s.meta["lut"]["eta"] == 1.4 and s.meta["interpolation_max_relative_error_km_standin"] < 0.01
        assert abs(_r(truth["melanin"], truth["haemoglobin"], s.mask)) <= 0.1  # measured 0.086 at most


def _mc_cases():
    for name in MC_SCENES:
        for method in MC_METHODS:
            for chrom in ("melanin", "haemoglobin"):
                for measure in ("own", "other", "relief"):
                    reason = MC_MISSED.get((name, method, chrom, measure))
                    marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
                    yield pytest.param(name, method, chrom, measure, marks=marks,
                                       id=f"{name}-{method}-{chrom}-{measure}")


@pytest.mark.parametrize("name, method, chrom, measure", list(_mc_cases()))
def test_mc_issue_targets(name, method, chrom, measure):
    """The issue's targets on the Monte-Carlo skin, per method (none tuned on these scenes)."""
    r = _measures(name, method)[(chrom, measure)]
    if measure == "own":
        assert r >= OWN, r
    else:
        assert abs(r) <= (OTHER if measure == "other" else RELIEF), r


def table(scenes=SCENES) -> str:
    """The docs' table: r per scene for the layered model (default), ICA and the fixed vectors."""
    lines = ["| scene | method | melanin r own / other / relief | haemoglobin r own / other / relief |",
             "|---|---|---|---|"]
    for name in scenes:
        for method in ("layered", "ica", "fixed"):
            m = _measures(name, method)
            cells = [" / ".join(f"{m[(c, k)]:+.3f}" for k in ("own", "other", "relief"))
                     for c in ("melanin", "haemoglobin")]
            lines.append(f"| {name} | {method} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(table())
    print()
    print(table(MC_SCENES))
