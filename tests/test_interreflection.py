"""Interreflection correction (thesis §4.6.3 segmentation method, §4.7.3 gradient spread)."""

from __future__ import annotations

import numpy as np
import pytest

from napari_skinps.interreflection.gradient_spread import _curl, _curl_adjoint
from napari_skinps.interreflection.correction import (CORRECTION_METHODS, GradientSpreadParams, InterreflectionError,
                                           correct_interreflection, gradients_from_normals,
                                           gradients_from_reconstruction, grow_wrinkle_mask,
                                           integrability_residual)
from napari_skinps.synthetic.rendering import SkinSampleSettings, render_skin_sample, skin_surface_for

PS = 0.065
RGB = ("red", "green", "blue")


def _grad(z, ps=PS):
    """Exact-ish gradients (p, q) of a height field in mm (central differences, y up)."""
    d_row, d_col = np.gradient(z.astype(np.float64), ps)
    return d_col.astype(np.float32), (-d_row).astype(np.float32)


def _groove(shape=(96, 96), depth=0.1, width_mm=0.5):
    """A long Gaussian groove along the rows (depth mm) and its mask (within the FWHM)."""
    x = (np.arange(shape[1]) - shape[1] / 2) * PS
    s = width_mm / 2.355
    prof = -depth * np.exp(-0.5 * (x / s) ** 2)
    z = np.broadcast_to(prof, shape).copy()
    return z, np.broadcast_to(np.abs(x) < width_mm / 2, shape).copy()


def _rms(a, b):
    a, b = a - np.nanmean(a), b - np.nanmean(b)
    return float(np.sqrt(np.nanmean((a - b) ** 2)))


# ----------------------------------------------------------------------------------- building blocks
def test_curl_is_zero_on_gradients_of_a_height_field_and_adjoint_is_exact():
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[:40, :50].astype(np.float64)
    z = 0.01 * xx * yy + 0.3 * xx - 0.2 * yy                 # bilinear: the cell curl of its gradient is 0
    p, q = 0.01 * yy + 0.3, -(0.01 * xx - 0.2)               # y up: q = −∂z/∂row
    np.testing.assert_allclose(p, np.gradient(z, axis=1), atol=1e-9)  # they are z's gradient (exact: bilinear)
    np.testing.assert_allclose(q, -np.gradient(z, axis=0), atol=1e-9)
    assert np.abs(integrability_residual(p, q)).max() < 1e-5
    zz = rng.standard_normal((30, 40))
    p = np.zeros_like(zz); q = np.zeros_like(zz)
    p[:, :-1] = zz[:, 1:] - zz[:, :-1]                        # not integrable → non-zero curl
    assert np.abs(integrability_residual(p, q)).max() > 0.1
    a, b = rng.standard_normal((2, 30, 40)).astype(np.float32)
    c = rng.standard_normal((29, 39)).astype(np.float32)
    ap, aq = _curl_adjoint(c, a.shape)
    assert np.sum(_curl(a, b) * c, dtype=np.float64) == pytest.approx(np.sum(ap * a + aq * b, dtype=np.float64),
                                                                       rel=1e-5)


def test_registry_lists_the_methods_and_unknown_method_lists_them():
    assert set(CORRECTION_METHODS) == {"auto", "segmentation", "gradient_spread", "albedo_extrapolation",
                                       "diffusion_deconvolution", "nayar1991"}
    g = {c: _grad(np.zeros((16, 16))) for c in RGB}
    with pytest.raises(InterreflectionError, match="albedo_extrapolation, auto, diffusion_deconvolution, "
                                                   "gradient_spread, nayar1991, segmentation"):
        correct_interreflection(g, method="magic", pixel_size_mm=PS)


# ----------------------------------------------------------------------------------- segmentation method
def test_segmentation_replaces_gradients_in_mask_by_T_and_keeps_red_outside():
    z, m = _groove()
    red, green, blue = 0.6 * z, 1.1 * z, 1.5 * z                # red too shallow, green/blue too deep
    g = {"red": _grad(red), "green": _grad(green), "blue": _grad(blue)}
    res = correct_interreflection(g, method="segmentation", pixel_size_mm=PS, labels=m.astype(np.int32),
                                  params={"mask_growth": 0.0})      # the pseudo-code as written
    T = 0.5 * (0.6 + 0.5 * (1.1 + 1.5))                         # = 0.95 of the true gradient
    pt, qt = _grad(z)
    assert np.allclose(res.p[m], T * pt[m], atol=1e-6)
    assert np.allclose(res.p[~m], 0.6 * pt[~m], atol=1e-6)
    assert np.array_equal(res.wrinkle_mask, m)
    # outside the wrinkle the height is the red height exactly
    assert np.allclose(res.height_mm[~m] - res.diagnostics["height_red_mm"][~m],
                       np.mean(res.height_mm[~m] - res.diagnostics["height_red_mm"][~m]), atol=1e-7)
    # the groove got deeper: half its depth lies within the FWHM mask, so the expected depth is
    # 0.1·(0.6 + 0.95)/2 = 0.0775 mm (red: 0.06 mm)
    depth = lambda h: np.median(h[:, :5]) - np.min(h)           # noqa: E731
    assert depth(res.diagnostics["height_red_mm"]) == pytest.approx(0.06, abs=0.002)
    assert depth(res.height_mm) == pytest.approx(0.0775, abs=0.006)


def test_mask_growth_reaches_the_wrinkle_flanks_and_deepens_the_groove():
    z, m = _groove()
    g = {"red": _grad(0.6 * z), "green": _grad(1.1 * z), "blue": _grad(1.5 * z)}
    res = correct_interreflection(g, method="segmentation", pixel_size_mm=PS, labels=m)   # γ = 1 (default)
    x = np.abs(np.arange(96) - 48) * PS
    grown = res.wrinkle_mask[0]
    # the FWHM mask (|x| < 0.25 mm, half-width 4 px) grown by 4 px: |x| ≲ 0.51 mm ≈ ±FWHM
    assert grown[x < 0.5].all() and not grown[x > 0.55].any()
    # depth = red + (T − 0.6)·(share of the Gaussian's depth inside ±0.51 mm, 0.944) = 0.0930 mm
    depth = lambda h: np.median(h[:, :5]) - np.min(h)           # noqa: E731
    assert depth(res.height_mm) == pytest.approx(0.06 + 0.35 * 0.1 * 0.944, abs=0.003)
    with pytest.raises(InterreflectionError, match="weight must be a number in \\[0.0, 1.0\\]"):
        correct_interreflection(g, method="segmentation", pixel_size_mm=PS, labels=m, params={"weight": 2})


def test_grow_wrinkle_mask_grows_each_region_by_its_own_half_width():
    m = np.zeros((60, 80), bool)
    m[10:50, 10:14] = True                                      # 4 px wide: half-width 2 px
    m[10:50, 40:52] = True                                      # 12 px wide: half-width 6 px
    g = grow_wrinkle_mask(m, 1.0)
    assert g[30, 8:16].all() and not g[30, 7] and not g[30, 16]          # ±2 px
    assert g[30, 34:58].all() and not g[30, 33] and not g[30, 58]        # ±6 px
    assert np.array_equal(grow_wrinkle_mask(m, 0.0), m)


def test_segmentation_min_rule_never_raises_the_red_height_in_the_wrinkle():
    z, m = _groove()
    # green/blue *shallower* than red: z_a above z_red in the wrinkle → min keeps red there
    g = {"red": _grad(z), "green": _grad(0.5 * z), "blue": _grad(0.5 * z)}
    res = correct_interreflection(g, method="segmentation", pixel_size_mm=PS, labels=m)
    d = res.height_mm - res.diagnostics["height_red_mm"]
    d -= np.median(d[~m])
    assert d[m].max() < 1e-6                                      # min(z_a, z_red): never above red
    assert np.abs(d).max() < 1e-6                                  # and here exactly red


# ----------------------------------------------------------------------------------- gradient spread
def test_gradient_spread_leaves_a_tilted_plane_unchanged():
    yy, xx = np.mgrid[:80, :100] * PS
    plane = 0.2 * xx - 0.1 * yy
    # channels disagree only by a constant offset (a specular bias of the form), which is no wrinkle
    g = {"red": _grad(plane), "green": _grad(plane * 1.05), "blue": _grad(plane * 1.1)}
    res = correct_interreflection(g, method="gradient_spread", pixel_size_mm=PS)
    red = res.diagnostics["height_red_mm"]
    assert np.max(np.abs(res.height_mm - red)) < 1e-3 * np.ptp(red)
    assert np.max(np.abs(res.p - 0.2)) < 1e-3 * 0.2


def test_gradient_spread_moves_a_groove_toward_green_and_leaves_flat_skin():
    z, m = _groove(shape=(96, 128))
    g = {"red": _grad(0.7 * z), "green": _grad(1.0 * z), "blue": _grad(1.2 * z)}
    res = correct_interreflection(g, method="gradient_spread", pixel_size_mm=PS)
    # measured: 2.4 µm vs red 6.3 µm RMS
    assert _rms(res.height_mm, z) < 0.45 * _rms(res.diagnostics["height_red_mm"], z)
    far = np.abs(np.arange(128) - 64) * PS > 2.5                  # > 2.5 mm from the groove
    move = np.hypot(res.p - g["red"][0], res.q - g["red"][1])
    assert move[:, far].max() < 0.05 * move.max()                 # acts in the wrinkle, not on flat skin
    t = res.diagnostics["t"]
    assert 0.0 <= np.nanmin(t) and np.nanmax(t) <= 1.0            # within the search space red … green


def test_gradient_spread_without_optimisation_is_red_plus_t0_times_the_spread():
    # cg_maxiter=0: t = t0 everywhere; no high-pass: p = p_r + t0 (p_g − p_r) exactly (linear path), and the
    # quadratic path through red (0), green (1), blue (2) passes through blue at t0 = 2
    rng = np.random.default_rng(3)
    g = {c: tuple(rng.standard_normal((2, 24, 30)).astype(np.float32)) for c in RGB}
    base = {"cg_maxiter": 0, "spread_cutoff_mm": None, "t_bounds": (0.0, 2.0)}
    lin = correct_interreflection(g, method="gradient_spread", pixel_size_mm=PS, params={**base, "t0": 0.4})
    assert np.allclose(lin.p, g["red"][0] + 0.4 * (g["green"][0] - g["red"][0]), atol=1e-6)
    quad = correct_interreflection(g, method="gradient_spread", pixel_size_mm=PS,
                                   params={**base, "t0": 2.0, "path": "quadratic"})
    assert np.allclose(quad.p, g["blue"][0], atol=1e-5) and np.allclose(quad.q, g["blue"][1], atol=1e-5)


def test_gradient_spread_optimisation_lowers_the_integrability_residual():
    # red integrable, green = red + a non-integrable rotational field: the optimiser should pick t < t0
    # where the spread is rotational, lowering the residual of the t ≡ t0 field
    yy, xx = np.mgrid[:64, :64] * PS
    z = 0.02 * np.sin(xx * 3) * np.cos(yy * 2)
    pr, qr = _grad(z)
    rot = 0.05 * np.exp(-((xx - 2) ** 2 + (yy - 2) ** 2) / 0.3)
    g = {"red": (pr, qr), "green": (pr - _grad(rot)[1], qr + _grad(rot)[0]), "blue": (pr, qr)}
    opts = {"spread_cutoff_mm": None, "smoothness_mm": 0.0, "closeness": 0.1}
    fixed = correct_interreflection(g, method="gradient_spread", pixel_size_mm=PS, params={**opts, "cg_maxiter": 0})
    opt = correct_interreflection(g, method="gradient_spread", pixel_size_mm=PS, params={**opts, "cg_maxiter": 50})
    assert opt.diagnostics["residual_rms"] < 0.5 * fixed.diagnostics["residual_rms"]   # measured 0.25×
    assert np.nanmean(opt.diagnostics["t"]) < 0.95                 # measured 0.896 (t0 = 1)


@pytest.mark.parametrize("path", ["linear", "quadratic"])
def test_gradient_spread_is_the_same_whatever_the_integrator(path):
    # a periodic field (both integrators exact): the chosen gradients do not depend on the integrator
    yy, xx = np.mgrid[:64, :64]
    z = 0.03 * np.sin(2 * np.pi * xx / 32) * np.cos(2 * np.pi * yy / 16)
    g = {"red": _grad(0.7 * z), "green": _grad(z), "blue": _grad(1.2 * z)}
    out = {m: correct_interreflection(g, method="gradient_spread", pixel_size_mm=PS, integrator=m,
                                      params={"path": path, "spread_cutoff_mm": None})
           for m in ("fft", "dct")}
    assert np.array_equal(out["fft"].p, out["dct"].p)
    hf, hd = out["fft"].height_mm, out["dct"].height_mm
    assert _rms(hf, hd) < 0.02 * np.std(hd)


# ----------------------------------------------------------------------------------- rendered skin
@pytest.fixture(scope="module")
def rendered():
    """Seeds 1 and 3 at 256² with interreflection, subsurface scattering (the default derived from Jensen et al.
    2001's Skin1) and specular on, and the wrinkle-depth metric of the evidence script."""
    from napari_skinps.reconstruction.pipeline import reconstruct
    from napari_skinps.validation.wrinkle_depth import compare_wrinkle_depths

    out = []
    for seed in (1, 3):
        s = SkinSampleSettings(shape=(256, 256), pixel_size_mm=PS, seed=seed, channels=RGB)
        surf = skin_surface_for(s)
        rec = reconstruct(render_skin_sample(s), channels=RGB, integrator="dct")

        def depth_err(h, surf=surf):
            return compare_wrinkle_depths(h, surf.height_mm, surf.wrinkle_labels, pixel_size_mm=PS,
                                          n_wrinkles=surf.n_wrinkles).mean_abs_error_mm

        out.append((surf, rec, depth_err))
    return out


def test_rendered_skin_gradient_spread_below_the_best_single_channel(rendered):
    for surf, rec, depth_err in rendered:
        g, mask, ps = gradients_from_reconstruction(rec)
        res = correct_interreflection(g, method="gradient_spread", pixel_size_mm=ps, mask=mask)
        best = min(_rms(rec[c].height, surf.height_mm) for c in RGB)
        # measured (seeds 1, 3): RMS 0.832 and 0.881 × the best channel; depth error 0.826 and 0.825 × red's
        # (0.67–0.70 and 0.15 with the per-channel fractions red 0.5 / green, blue 0.1 used until 2026-12-20)
        assert _rms(res.height_mm, surf.height_mm) < 0.92 * best
        assert depth_err(res.height_mm) < 0.9 * depth_err(rec["red"].height)
        # the methods' assumption holds on this renderer: green and blue steeper than red where it acted
        assert min(res.diagnostics["slope_ratio"][c] for c in ("green", "blue")) > 1.2


def test_rendered_skin_segmentation_below_red_and_mask_growth_improves_depth(rendered):
    for surf, rec, depth_err in rendered:
        g, mask, ps = gradients_from_reconstruction(rec)
        run = lambda gamma: correct_interreflection(g, method="segmentation", pixel_size_mm=ps, mask=mask,  # noqa
                                                    labels=surf.wrinkle_labels, params={"mask_growth": gamma})
        as_written, grown = run(0.0), run(1.0)
        # measured (seeds 1, 3): depth error γ = 1 is 0.924 and 0.922 × γ = 0; RMS 0.928 and 0.901 × red
        # (0.73 and 0.83–0.87 with the subsurface default used until 2026-12-20)
        assert depth_err(grown.height_mm) < 0.96 * depth_err(as_written.height_mm)
        assert _rms(grown.height_mm, surf.height_mm) < 0.96 * _rms(rec["red"].height, surf.height_mm)
        assert grown.diagnostics["segmented_mask"].sum() < grown.wrinkle_mask.sum()


# ----------------------------------------------------------------------------------- bad input
def test_bad_input_messages():
    z = np.zeros((20, 20), np.float32)
    g = {c: (z, z) for c in RGB}
    with pytest.raises(InterreflectionError, match="need red, green and blue.*missing blue"):
        correct_interreflection({"red": (z, z), "green": (z, z)}, method="segmentation", pixel_size_mm=PS)
    with pytest.raises(InterreflectionError, match="green.*shape \\(20, 21\\).*red has \\(20, 20\\)"):
        bad = np.zeros((20, 21), np.float32)
        correct_interreflection({**g, "green": (bad, bad)}, method="gradient_spread", pixel_size_mm=PS)
    with pytest.raises(InterreflectionError, match="pixel_size_mm must be a positive number"):
        correct_interreflection(g, method="gradient_spread", pixel_size_mm=None)
    with pytest.raises(InterreflectionError, match="labels must have"):
        correct_interreflection(g, method="segmentation", pixel_size_mm=PS, labels=np.zeros((5, 5)))
    with pytest.raises(InterreflectionError, match="path must be one of"):
        GradientSpreadParams(path="cubic")
    with pytest.raises(InterreflectionError, match="unknown integrator 'nope'"):
        correct_interreflection(g, method="gradient_spread", pixel_size_mm=PS, integrator="nope")
    with pytest.raises(InterreflectionError, match="params for 'gradient_spread'"):
        correct_interreflection(g, method="gradient_spread", pixel_size_mm=PS, params={"lambda": 3})


def test_gradients_from_normals_and_reconstruction_need_rgb():
    n = np.zeros((8, 8, 3), np.float32)
    n[..., 0], n[..., 2] = 0.6, 0.8
    p, q = gradients_from_normals({"red": n})["red"]
    assert np.allclose(p, -0.75) and np.allclose(q, 0)

    class _Rec:
        channels = ("red", "white")

    with pytest.raises(InterreflectionError, match="need red, green and blue.*missing green, blue"):
        gradients_from_reconstruction(_Rec())
