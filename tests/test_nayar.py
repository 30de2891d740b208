"""``nayar1991``: the Lambertian interreflection model inverted iteratively (Nayar, Ikeuchi & Kanade 1991).

Truths: (1) an infinitely long V-groove whose interreflection, every bounce, is solved independently of the
method's 3-D gather: on the groove's 1-D cross-section with the 2-D (strip-to-strip) kernel
``cos φ_x cos φ_y / (2 r)`` (the 3-D kernel integrated along the groove), by a dense linear solve; (2) the
Mitsuba bench's held-out interreflection scenes (tests/data/physics)."""

from __future__ import annotations

import numpy as np
import pytest

from napari_skinps.acquisition import Acquisition
from napari_skinps.interreflection.correction import (InterreflectionError, albedo_from_reconstruction,
                                                      correct_interreflection, gradients_from_reconstruction)
from napari_skinps.interreflection.nayar import NayarParams
from napari_skinps.reconstruction.pipeline import reconstruct
from napari_skinps.synthetic.rendering import light_ring

RGB = ("red", "green", "blue")
ALBEDO = {"red": 0.6, "green": 0.4, "blue": 0.3}
DEPTH, HALF = 0.25, 0.4              # mm: faces at atan(0.25/0.4) = 32°


def _profile_radiance(x_pix, rho, n_fine=800):
    """Scaled-normal field B(x) = ρ n + ρ ∫ cos φ_x cos φ_y / (2 r) B(y) ds_y on the V's two faces, every bounce
    (``(I − ρ K) B = ρ n``), interpolated at the pixel centres ``x_pix`` (mm); B = ρ n on the flat outside."""
    s = (np.arange(n_fine) + 0.5) / n_fine
    xs = np.r_[-HALF * (1 - s), HALF * s]                       # both faces, crease at 0
    zs = -DEPTH * (1 - np.abs(xs) / HALF)
    slope = np.sign(xs) * DEPTH / HALF                           # dz/dx
    n = np.stack([-slope, np.ones_like(xs)], 1) / np.hypot(slope, 1)[:, None]
    ds = HALF / n_fine * np.hypot(1, DEPTH / HALF)
    d = np.stack([xs[None] - xs[:, None], zs[None] - zs[:, None]], -1)      # d[i, j] = y_j − x_i
    r = np.hypot(d[..., 0], d[..., 1])
    np.fill_diagonal(r, np.inf)
    cx = np.maximum(np.einsum("ik,ijk->ij", n, d), 0) / r
    cy = np.maximum(-np.einsum("jk,ijk->ij", n, d), 0) / r
    K = cx * cy / (2 * r) * ds
    Bx, Bz = np.linalg.solve(np.eye(xs.size) - rho * K, rho * n).T
    inside = np.abs(x_pix) < HALF
    out_x = np.where(inside, np.interp(x_pix, xs, Bx), 0.0)
    out_z = np.where(inside, np.interp(x_pix, xs, Bz), rho)
    return out_x, out_z


@pytest.fixture(scope="module")
def vgroove():
    ps, H, W = 0.025, 16, 64
    x = (np.arange(W) - W / 2 + 0.5) * ps
    lights = light_ring(4, 40, 0)
    imgs = np.zeros((len(lights), H, W, 3), np.float32)
    for k, c in enumerate(RGB):
        bx, bz = _profile_radiance(x, ALBEDO[c])
        # exact linear images (no shadow: every facet faces every light): I = B·l
        imgs[..., k] = (bx[None] * lights[:, :1] + bz[None] * lights[:, 2:])[:, None, :]
    acq = Acquisition(imgs, RGB, lights, pixel_size_mm=ps)
    rec = reconstruct(acq, channels=RGB, integrator="dct")
    truth = np.tile(np.minimum(0.0, -DEPTH + DEPTH / HALF * np.abs(x)), (H, 1))
    return rec, truth, ps


def _depth(h, truth):
    """Groove depth: rim (mean of the flat outside) minus the bottom, on the middle row."""
    row, flat = h[h.shape[0] // 2], np.abs(truth[0]) == 0
    return float(np.mean(row[flat]) - np.min(row))


def test_v_groove_depth_restored_from_the_independent_interreflection(vgroove):
    rec, truth, ps = vgroove
    g, mask, _ = gradients_from_reconstruction(rec)
    true_depth = _depth(truth, truth)            # 0.242 mm: the deepest pixel centre is ½ pixel off the crease
    depth = {c: _depth(rec[c].height, truth) / true_depth for c in RGB}
    # every channel too shallow, red most (measured 0.84, 0.89, 0.92)
    assert depth["red"] < depth["green"] < depth["blue"] < 0.93
    res = correct_interreflection(g, method="nayar1991", pixel_size_mm=ps, mask=mask,
                                  albedo=albedo_from_reconstruction(rec),
                                  params={"window_mm": 0.85, "max_window_px": 34})
    err = {c: abs(_depth(rec[c].height, truth) - true_depth) for c in RGB}
    corr = abs(_depth(res.height_mm, truth) - true_depth)
    # the depth error falls at least 8× below blue's (measured 1.2 µm against 20.5 µm: 17×; face slopes within
    # 0.8 % of the true 0.625, the pixels beside the crease 2 %: the kernel's near field on the pixel grid)
    assert corr < min(err.values()) / 8, (corr, err)
    face = (np.abs(truth[0]) > 0) & (np.abs(truth[0]) < DEPTH - 0.05)
    np.testing.assert_allclose(np.abs(res.p[8, face]), DEPTH / HALF, rtol=0.015)
    # each channel corrected with its own albedo: the three agree, and the albedo drops to the true one
    diag = res.diagnostics
    assert diag["reference_channel"] == "blue"
    for c in RGB:
        assert diag["albedo_after"][c] == pytest.approx(ALBEDO[c], rel=0.01), c
        assert diag["albedo_before"][c] > diag["albedo_after"][c]
        assert diag["rounds"][c] <= 6


def test_nayar_needs_albedo_and_valid_params(vgroove):
    rec, _, ps = vgroove
    g, mask, _ = gradients_from_reconstruction(rec)
    with pytest.raises(InterreflectionError, match="needs the PS albedo"):
        correct_interreflection(g, method="nayar1991", pixel_size_mm=ps, mask=mask)
    # an albedo that is not a reflectance (camera counts): no correction, and the diagnostics say why
    albedo = {c: 100 * a for c, a in albedo_from_reconstruction(rec).items()}
    res = correct_interreflection(g, method="nayar1991", pixel_size_mm=ps, mask=mask, albedo=albedo)
    assert "not a reflectance" in res.diagnostics["skipped"] and not res.wrinkle_mask.any()
    np.testing.assert_allclose(res.p[mask], g["blue"][0][mask])
    with pytest.raises(InterreflectionError, match="combine"):
        NayarParams(combine="best")
    with pytest.raises(InterreflectionError, match="window_mm"):
        NayarParams(window_mm=0)


bench = pytest.importorskip("napari_skinps.validation.bench")


def _rms_plane(h, truth, mask):
    d = (np.asarray(h, np.float64) - truth)[mask]
    r, c = np.nonzero(mask)
    A = np.c_[np.ones(r.size), r, c]
    return float(np.sqrt(np.mean((d - A @ np.linalg.lstsq(A, d, rcond=None)[0]) ** 2)))


#: Held-out scenes (window chosen on the train scenes): name → (measured RMS / best channel's, as
#: docs/interreflection-evidence.md reports it).
HELD_OUT = {"cross-lambert_skin-4L-2": 0.48, "forehead-lambert_dark-4L-2": 0.72}


@pytest.mark.parametrize("name", sorted(HELD_OUT))
def test_nayar_on_held_out_bench_scenes(name):
    """Mitsuba path-traced interreflection (every bounce), independent of the method's gather."""
    if bench.BENCH_FOLDER is None:
        pytest.skip("no physics bench in this checkout")
    s = bench.load_bench_scene(bench.BENCH_FOLDER / f"{name}.npz")
    assert s.split == "test"
    rec = reconstruct(s.acquisition(), channels=RGB, integrator="dct")
    g, mask, ps = gradients_from_reconstruction(rec)
    m = s.mask & mask
    best = min(_rms_plane(rec[c].height, s.height_mm, m) for c in RGB)
    res = correct_interreflection(g, method="nayar1991", pixel_size_mm=ps, mask=mask,
                                  albedo=albedo_from_reconstruction(rec))
    ratio = _rms_plane(res.height_mm, s.height_mm, m) / best
    assert ratio < HELD_OUT[name] + 0.02, (name, ratio)
    if HELD_OUT[name] < 0.5:                   # the target, reached on this scene (not on the dark one:
        assert ratio < 0.5, (name, ratio)      # the direct-light control of its geometry is already 0.72×)
