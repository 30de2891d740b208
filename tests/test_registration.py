"""Registration of a PRIMOS-like reference onto our height map: known transforms recovered (issue 4 §6)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from napari_skinps.validation.reference import simulate_reference
from napari_skinps.validation.registration import Registration, RegistrationError, register
from napari_skinps.validation.registration_coarse import coarse_register
from napari_skinps.synthetic.rendering import SkinSampleSettings, skin_surface_for

PS, RPS = 0.05, 0.035  # ours 256 px = 12.8 mm; reference 160 × 170 px = 5.6 × 5.95 mm
RSHAPE = (160, 170)


@pytest.fixture(scope="module")
def skin():
    """Ground-truth height of the synthetic skin render (mm), 256 × 256 px at 0.05 mm."""
    return skin_surface_for(SkinSampleSettings(shape=(256, 256), pixel_size_mm=PS, seed=3)).height_mm


def primos_like(height, rotation_deg, scale=1.0, centre=(6.1, -6.6), seed=1):
    """Reference: other pixel size, smaller field, rotated about its centre, shifted, tilted, 2 µm noise."""
    t = np.radians(rotation_deg)
    L = scale * np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    c_ref = np.array([(RSHAPE[1] - 1) * RPS / 2, -(RSHAPE[0] - 1) * RPS / 2])
    return simulate_reference(height, pixel_size_mm=PS, reference_pixel_size_mm=RPS, shape=RSHAPE,
                              rotation_deg=rotation_deg, origin_mm=np.array(centre) - L @ c_ref, scale=scale,
                              tilt=(0.01, -0.02), piston_mm=0.3, noise_mm=0.002, seed=seed)


def field_points():
    rows, cols = np.indices(RSHAPE)
    return np.stack([cols.ravel() * RPS, -rows.ravel() * RPS, np.zeros(rows.size)], axis=1)


def max_error_px(reg_matrix2, M) -> float:
    """Largest distance (our px) between where the estimate and the truth put a reference pixel."""
    X = field_points()[:, :2]
    return float(np.abs(X @ reg_matrix2[:2, :2].T + reg_matrix2[:2, 2] - (X @ M[:2, :2].T + M[:2, 2])).max() / PS)


def planar(reg: Registration) -> np.ndarray:
    M = np.eye(3)
    M[:2, :2], M[:2, 2] = reg.matrix[:2, :2], reg.matrix[:2, 3]
    return M


@pytest.mark.parametrize("rotation_deg, scale, coarse", [(7.0, 1.0, "logpolar"), (-25.0, 1.02, "logpolar"),
                                                         (150.0, 0.985, "auto"), (95.0, 1.0, "sweep")])
def test_recovers_rotation_scale_shift(skin, rotation_deg, scale, coarse):
    ref, M = primos_like(skin, rotation_deg, scale)
    reg = register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS, coarse=coarse)
    assert reg.converged, reg.message
    assert abs((reg.rotation_deg - rotation_deg + 180) % 360 - 180) < 0.2
    assert abs(reg.scale - scale) < 0.002
    assert max_error_px(planar(reg), M) < 0.5  # every reference pixel within half a pixel of ours
    assert reg.rms_mm < 0.004  # the 2 µm noise, nothing systematic
    assert reg.overlap > 0.95
    assert 0.5 < reg.tilt_deg < 2.0  # the reference's tilt (slopes 0.01, −0.02 → 1.28°) is taken out


def test_icp_refines_a_coarse_error_from_markers(skin):
    ref, M = primos_like(skin, 12.0)
    rng = np.random.default_rng(4)
    ref_px = np.array([[20.0, 15.0], [140.0, 30.0], [80.0, 160.0], [10.0, 150.0]])  # (row, col) reference px
    xy = np.stack([ref_px[:, 1] * RPS, -ref_px[:, 0] * RPS], axis=1) @ M[:2, :2].T + M[:2, 2]
    ours_world = np.stack([-xy[:, 1], xy[:, 0]], axis=1) + rng.normal(0, 0.12, (4, 2))  # clicked ±120 µm off
    markers = (ref_px * RPS, ours_world)
    coarse_only, _ = coarse_register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS, method="markers",
                                     markers=markers)
    assert max_error_px(coarse_only, M) > 2.0  # the marker clicks alone are off by more than two pixels
    reg = register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS, markers=markers)
    assert reg.coarse == "markers" and reg.converged, reg.message
    assert max_error_px(planar(reg), M) < 0.5
    assert abs(reg.rotation_deg - 12.0) < 0.2


def test_point_to_point_icp_is_rigid(skin):
    ref, M = primos_like(skin, -8.0)
    reg0 = register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS)
    reg = register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS, icp="point_to_point",
                   with_scale=False, max_iterations=100)
    assert reg0.converged
    # point-to-point pairs grid points: it keeps (does not worsen) a good start within a pixel
    assert max_error_px(planar(reg), M) < 1.0


def test_non_convergence_is_reported(skin):
    ref, _ = primos_like(skin, 20.0)
    stopped = register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS, max_iterations=1)
    assert not stopped.converged and "did not converge in 1 iterations" in stopped.message
    other = skin_surface_for(SkinSampleSettings(shape=(256, 256), pixel_size_mm=PS, seed=11)).height_mm
    unrelated, _ = primos_like(other, 20.0)  # a reference of another subject's skin
    bad = register(skin, unrelated, pixel_size_mm=PS, reference_pixel_size_mm=RPS)
    assert not bad.converged and bad.message


def test_resampled_height_matches_reference(skin):
    ref, M = primos_like(skin, 33.0)
    reg = register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS)
    on_ref = reg.resample(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS)
    d = (on_ref - ref).astype(np.float64)
    ok = np.isfinite(d)
    rows, cols = np.nonzero(ok)
    A = np.column_stack([np.ones(rows.size), cols, rows])
    resid = d[ok] - A @ np.linalg.lstsq(A, d[ok], rcond=None)[0]
    assert ok.mean() > 0.95
    assert np.sqrt(np.mean(resid ** 2)) < 0.0025  # 2 µm noise (+ interpolation): the surfaces coincide


def test_auto_falls_back_to_the_sweep(skin, monkeypatch):
    import napari_skinps.validation.registration_coarse as rc

    ref, M = primos_like(skin, 60.0)
    monkeypatch.setattr(rc, "_logpolar_angle_scale", lambda *a: (-40.0, 1.0))  # a spectral estimate 100° off
    lp = register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS, coarse="logpolar")
    assert not lp.converged and "no clear match" in lp.message
    auto = register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS, coarse="auto")
    assert auto.converged and max_error_px(planar(auto), M) < 0.5


def test_reference_with_holes(skin):
    ref, M = primos_like(skin, -12.0)
    rr, cc = np.indices(RSHAPE)
    hole = (rr - 50) ** 2 + (cc - 90) ** 2 < 25 ** 2  # a PRIMOS dropout (e.g. a bubble in the replica)
    ref[hole] = np.nan
    reg = register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS)
    assert reg.converged and max_error_px(planar(reg), M) < 0.5
    on_ref = reg.resample(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS)
    assert np.isnan(on_ref[hole]).all() and np.isfinite(on_ref[~hole]).mean() > 0.95


def test_napari_transform_and_json(skin):
    ref, _ = primos_like(skin, -40.0)
    reg = register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS)
    tr = reg.napari_transform(RPS)
    t = np.radians(tr["rotate"])
    R = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])  # napari's 2D rotation of (row, col)
    idx = np.array([[0.0, 0.0], [159.0, 0.0], [40.0, 120.0]])
    world = idx * tr["scale"] @ R.T + tr["translate"]
    xyz = reg.apply(np.column_stack([idx[:, 1] * RPS, -idx[:, 0] * RPS, np.zeros(3)]))
    np.testing.assert_allclose(world, np.column_stack([-xyz[:, 1], xyz[:, 0]]), atol=0.1 * PS)  # the overlay within 0.1 px
    d = json.loads(json.dumps(reg.to_dict()))
    assert d["converged"] is True and abs(d["rotation_deg"] + 40.0) < 0.2 and len(d["matrix"]) == 4


def test_bad_input(skin):
    ref, _ = primos_like(skin, 0.0)
    with pytest.raises(RegistrationError, match="reference_pixel_size_mm is missing"):
        register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=None)
    with pytest.raises(RegistrationError, match="at least 3 marker pairs"):
        register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS, markers=(np.zeros((2, 2)),) * 2)
    with pytest.raises(RegistrationError, match="valid methods are auto, logpolar, sweep, markers"):
        register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS, coarse="sift")
    with pytest.raises(RegistrationError, match="icp='nearest' is unknown"):
        register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS, icp="nearest")
    with pytest.raises(RegistrationError, match="point_to_point' is rigid"):
        register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS, icp="point_to_point")
    with pytest.raises(RegistrationError, match=r"reference must be a \(H, W\)"):
        register(skin, ref[None], pixel_size_mm=PS, reference_pixel_size_mm=RPS)
    with pytest.raises(RegistrationError, match="collinear"):
        line = np.column_stack([np.arange(4.0), np.arange(4.0)])
        register(skin, ref, pixel_size_mm=PS, reference_pixel_size_mm=RPS, markers=(line, line))


def test_simulate_reference_is_a_crop_without_transform(skin):
    ref, M = simulate_reference(skin, pixel_size_mm=PS, reference_pixel_size_mm=PS, shape=(50, 60),
                                rotation_deg=0.0, origin_mm=(10 * PS, -20 * PS))
    np.testing.assert_allclose(ref, skin[20:70, 10:70], atol=1e-6)
    np.testing.assert_allclose(M, [[1, 0, 10 * PS], [0, 1, -20 * PS], [0, 0, 1]])


def test_real_ps_heights_red_onto_green_reference(shared_data):
    """Real data: the UW "buddha" reconstructed in red is registered to a reference made from its own green
    reconstruction (real channel differences, as between PS and a replica), rotated −18°, at 0.07 mm pixels."""
    from napari_skinps.io.native import load_uw_psm
    from napari_skinps.reconstruction.pipeline import reconstruct

    rec = reconstruct(load_uw_psm(shared_data / "uw_psmimages" / "buddha.txt"), channels=["red", "green"])
    px = 0.1  # the UW set has no pixel size: heights in px become mm at an assumed 0.1 mm
    red, green = rec["red"].height * px, rec["green"].height * px
    rps, shape, rot = 0.07, (150, 140), -18.0
    t = np.radians(rot)
    L = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    centre = np.array([red.shape[1] * px / 2, -red.shape[0] * px * 0.45]) - L @ [(shape[1] - 1) * rps / 2,
                                                                               -(shape[0] - 1) * rps / 2]
    ref, M = simulate_reference(green, pixel_size_mm=px, reference_pixel_size_mm=rps, shape=shape,
                                rotation_deg=rot, origin_mm=centre, tilt=(0.02, 0.01), noise_mm=0.001)
    reg = register(red, ref, pixel_size_mm=px, reference_pixel_size_mm=rps)
    assert reg.converged, reg.message
    assert abs(reg.rotation_deg - rot) < 0.2
    rows, cols = np.indices(shape)
    X = np.stack([cols.ravel() * rps, -rows.ravel() * rps], axis=1)
    err = np.abs(X @ reg.matrix[:2, :2].T + reg.matrix[:2, 3] - (X @ M[:2, :2].T + M[:2, 2])).max() / px
    assert err < 0.5


@pytest.mark.parametrize("shape, rps, rotation", [((256, 256), 0.065, 4.0), ((400, 400), 0.05, 2.0)])
def test_a_reference_as_large_as_our_field_or_larger_registers_by_its_centre(shape, rps, rotation):
    """The coarse search places the reference inside our field; one that cannot fit (as large as ours, or
    larger) is searched by its central square, then ICP uses all of it. Used to crash (NaN in the search)."""
    h = skin_surface_for(SkinSampleSettings(shape=(256, 256), pixel_size_mm=0.065, seed=2)).height_mm
    ref, M = simulate_reference(h, pixel_size_mm=0.065, reference_pixel_size_mm=rps, shape=shape,
                                rotation_deg=rotation, origin_mm=(0.5, -0.5), noise_mm=0.001)
    reg = register(h, ref, pixel_size_mm=0.065, reference_pixel_size_mm=rps)
    # measured: rotation within 0.001°, shift within 0.003 mm (0.05 px)
    assert reg.converged and abs(reg.rotation_deg - rotation) < 0.2
    assert np.allclose(reg.shift_mm, M[:2, 2], atol=0.5 * 0.065)
