"""The corrections on the independent physics bench (Mitsuba 3 path-traced scenes, tests/data/physics): scored on
the held-out "test" scenes only (their parameters and auto's thresholds were chosen on "train"); the thresholds
are the values measured there (docs/interreflection-evidence.md), with a small margin."""

from __future__ import annotations

import numpy as np
import pytest

from napari_skinps.interreflection.correction import (albedo_from_reconstruction, correct_interreflection,
                                                      gradients_from_reconstruction)
from napari_skinps.reconstruction.pipeline import reconstruct
from napari_skinps.validation.wrinkle_depth import compare_wrinkle_depths

bench = pytest.importorskip("napari_skinps.validation.bench")
RGB = ("red", "green", "blue")


def _rms_plane(h, truth, mask):
    d = (np.asarray(h, np.float64) - truth)[mask]
    r, c = np.nonzero(mask)
    A = np.c_[np.ones(r.size), r, c]
    return float(np.sqrt(np.mean((d - A @ np.linalg.lstsq(A, d, rcond=None)[0]) ** 2)))


@pytest.fixture(scope="module")
def scored():
    """``{scene name: (scene, {channel or method: (RMS mm, depth ratio, depth error mm)}, auto record)}``, test split."""
    if bench.BENCH_FOLDER is None:
        pytest.skip("no physics bench in this checkout")
    out = {}
    for s in bench.bench_scenes(polarised=False, split="test"):
        rec = reconstruct(s.acquisition(), channels=RGB, integrator="dct")
        g, mask, ps = gradients_from_reconstruction(rec)
        albedo = albedo_from_reconstruction(rec)
        m = s.mask & mask

        def score(h):
            cmp = compare_wrinkle_depths(h, s.height_mm, s.wrinkle_labels, pixel_size_mm=ps)
            return _rms_plane(h, s.height_mm, m), cmp.ratio, cmp.mean_abs_error_mm

        rows = {c: score(rec[c].height) for c in RGB}
        auto = correct_interreflection(g, method="auto", pixel_size_mm=ps, mask=mask, albedo=albedo)
        rows["auto"] = score(auto.height_mm)
        rows["gradient_spread"] = score(correct_interreflection(g, method="gradient_spread", pixel_size_mm=ps,
                                                                mask=mask).height_mm)
        out[s.name] = (s, rows, auto.params["auto"])
    if not out:
        pytest.skip("no test scenes in the physics bench")
    return out


def _group(scored, materials, families=None):
    items = [(s, r, a) for s, r, a in scored.values()
             if s.material in materials and (families is None or s.family in families)]
    if not items:
        pytest.skip(f"no test scenes of {materials}")
    return items


def _ratio(rows, key="auto"):
    return rows[key][0] / min(rows[c][0] for c in RGB)


def test_direct_light_control_keeps_a_single_channel(scored):
    """Without interreflection the channels agree: auto returns the lowest-albedo channel unchanged."""
    for s, rows, auto in _group(scored, ("lambert_direct",)):
        assert auto["chosen"] == "blue" and "no measurable bias" in auto["reason"], s.name
        assert _ratio(rows) == pytest.approx(1.0, abs=1e-3), s.name


def test_interreflection_extrapolated_to_zero_albedo(scored):
    """Lambertian interreflection, skin and pale albedos, grooves (cross, forehead): target ≤ 0.5 × the best
    channel. Measured 0.31–0.50 (4 and 8 lights, slants 30° and 50°); the thesis's gradient spread 1.20–1.33."""
    for s, rows, auto in _group(scored, ("lambert_skin", "lambert_pale"), ("cross", "forehead")):
        assert auto["chosen"] == "albedo_extrapolation" and auto["evidence"]["model"] == "albedo", s.name
        assert _ratio(rows) < 0.53, (s.name, _ratio(rows))
        assert _ratio(rows, "gradient_spread") > 1.1, s.name          # moving toward green cannot pass blue
        # every channel too shallow (0.81–0.91); the corrected depth within 0.06 of the truth
        assert max(rows[c][1] for c in RGB) < 0.92 and abs(rows["auto"][1] - 1) < 0.11, s.name


def test_interreflection_where_the_target_is_missed(scored):
    """Dark albedos (less interreflection) and the isotropic cheek texture: the residual is PS's own error (the
    direct-light control's 1.8–3.2 µm), not interreflection. Measured 0.71–0.93 × the best channel."""
    items = [x for x in _group(scored, ("lambert_skin", "lambert_pale", "lambert_dark"))
             if x[0].family == "cheek" or x[0].material == "lambert_dark"]
    for s, rows, auto in items:
        assert _ratio(rows) < 0.96, (s.name, _ratio(rows))


def test_glossy_extrapolated_to_infinite_albedo(scored):
    """A rough plastic (white specular lobe): every channel too deep, blue most; green lies where a term in
    1/ρ puts it, and the extrapolation to 1/ρ = 0 removes the lobe. Measured 0.17–0.42 × the best channel
    (red); target: never worse than it."""
    for s, rows, auto in _group(scored, ("roughplastic",)):
        assert auto["evidence"]["model"] == "inverse_albedo" and auto["evidence"]["params"]["basis"] == \
            "inverse_albedo", s.name
        assert min(RGB, key=lambda c: rows[c][0]) == "red" and rows["blue"][1] > 1.1, s.name
        assert _ratio(rows) < 0.46, (s.name, _ratio(rows))


def test_subsurface_deconvolved_below_the_best_channel(scored):
    """Subsurface slab under a rough dielectric (Jensen et al. 2001 Skin1, Skin2): auto recognises the blur
    (spread ≥ 40 %) and deconvolves the three channels jointly (blur family and β chosen on the six train
    scenes: 0.34–0.89 × the best channel), or keeps blue where the spread is ambiguous (15–40 %). Held out,
    measured: grooves (cross, forehead) 0.60–0.83 × (target ≤ 0.85 met), cheek texture 0.90 × and 1.00 ×
    (blue kept; target missed: the 0.2–0.4 mm furrows span 1–3 pixels); the mean wrinkle depth error below
    blue's wherever it deconvolved (measured 34 / 23 / 19 / 78 / 89 µm against 38 / 36 / 68 / 102 / 142 µm)."""
    for s, rows, auto in _group(scored, ("sss_skin1", "sss_skin2")):
        assert auto["chosen"] in ("diffusion_deconvolution", "blue"), s.name
        assert (auto["chosen"] == "blue") == (auto["evidence"]["spread"] < 0.4), s.name
        limit = 0.85 if s.family in ("cross", "forehead") else 0.95 if auto["chosen"] != "blue" else 1.0 + 1e-3
        assert _ratio(rows) < limit, (s.name, _ratio(rows))
        assert rows["auto"][2] < 0.9 * rows["blue"][2] or auto["chosen"] == "blue", s.name
