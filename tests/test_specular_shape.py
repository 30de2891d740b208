"""Shape from specular reflection (thesis §5.4–5.7) on a Phong sphere and a 60° V-groove."""

import numpy as np
import pytest
from analytic import sphere

from napari_skinps.reconstruction.photometric_stereo import photometric_stereo
from napari_skinps.polarisation.separation import separate_acquisition
from napari_skinps.reflectance import TorranceSparrowParams
from napari_skinps.reflectance import PhongParams, WardParams, phong
from napari_skinps.synthetic.rendering import PENETRATION_DEPTH_MM, SubsurfaceParams, light_ring
from napari_skinps.synthetic.rendering_polarised import (groove_plane_angles, render_polarised, specular_polarisation,
                                               v_groove_height)
from napari_skinps.polarisation.specular_shape import search_space, shape_from_specular, specular_height
from napari_skinps.validation.metrics import angular_error_deg

PS, HALF = 0.02, 0.9


def _sphere(n=96):
    normals, _, mask = sphere((n, n), radius_px=0.475 * n)
    return normals, mask


def _phong_sphere(n=96):
    """Sphere normals, mask, 4 lights, the Phong lobe's params and the specular / diffuse images."""
    N, mask = _sphere(n)
    L = light_ring(4, 40, 45)
    prm = PhongParams(k_d=0.0, k_s=0.4, alpha=20.0)
    D = phong(N, L, k_d=0.6, k_s=0.0, alpha=20.0)
    S = phong(N, L, k_d=0.0, k_s=0.4, alpha=20.0)
    return N, mask, L, prm, S, D


def test_search_space_spans_both_bounds():
    up = np.array([[np.sin(0.6), 0, np.cos(0.6)]])
    lo = np.array([[np.sin(0.3) * np.cos(0.2), np.sin(0.3) * np.sin(0.2), np.cos(0.3)]])
    cand = search_space(up, lo, n_slant=5, n_tilt=5, margin_deg=0.0)
    slant = np.arccos(cand[0, :, 2])
    tilt = np.arctan2(cand[0, :, 1], cand[0, :, 0])
    assert abs(slant.min() - 0.3) < 1e-6 and abs(slant.max() - 0.6) < 1e-6
    assert abs(tilt.min() - 0.0) < 1e-6 and abs(tilt.max() - 0.2) < 1e-6
    np.testing.assert_allclose(np.linalg.norm(cand, axis=-1), 1, atol=1e-6)


def test_phong_sphere_beats_lambertian_ps_of_diffuse_plus_specular():
    N, mask, L, prm, S, D = _phong_sphere()
    ps = photometric_stereo(S + D, L, mask=mask)
    e_ps = angular_error_deg(ps.normals, N, ps.mask)
    res = shape_from_specular(S, D, L, model="phong", params=prm, mask=mask)
    e = angular_error_deg(res.normals, N, res.mask)
    ev = res.evidence & ps.mask
    # measured (96 px): Lambertian PS of I_ds 2.10° over the sphere, 6.5° on the highlight pixels; ours 0.094° /
    # 0.30° (table 512; before the tabulated model, 9 × 9 grid + 10 LM steps on the exact model: 0.59° / 1.88°)
    assert np.nanmean(e_ps[ev]) > 3.0 and np.nanmean(e[ev]) < 0.6
    assert np.nanmean(e[res.mask]) < 0.2 and np.nanmean(e[res.mask]) < 0.1 * np.nanmean(e_ps[ps.mask])
    h = specular_height(res, pixel_size_mm=0.01)
    assert h.dtype == np.float32 and np.isnan(h[~res.mask]).all()


def test_table_resolution_and_chunking():
    """The model is tabulated over normal space: the error shrinks with the table's spacing, and the chunks
    (run on a thread pool) give the same normals bit for bit."""
    N, mask, L, prm, S, D = _phong_sphere(64)
    err = {}
    for size in (128, 512):
        res = shape_from_specular(S, D, L, model="phong", params=prm, mask=mask, table_size=size)
        err[size] = np.nanmean(angular_error_deg(res.normals, N, res.mask)[res.evidence])
    # measured: 1.32° at 128 samples per axis (1.6° spacing), 0.39° at 512 (0.4°)
    assert err[512] < 0.6 and err[512] < 0.4 * err[128]
    small = shape_from_specular(S, D, L, model="phong", params=prm, mask=mask, chunk_size=300)
    assert np.array_equal(small.normals, res.normals)
    with pytest.raises(ValueError, match="table_size must be >= 64, got 8"):
        shape_from_specular(S, D, L, model="phong", params=prm, table_size=8)
    with pytest.raises(ValueError, match="refine >= 0"):
        shape_from_specular(S, D, L, model="phong", params=prm, refine=-1)


@pytest.fixture(scope="module")
def groove():
    h = v_groove_height((96, 128), pixel_size_mm=PS, half_width_mm=HALF)
    L = light_ring(4, 40, 0)
    ts = TorranceSparrowParams(rho_s=1.0, m=0.3)
    # the subsurface spread these thesis §5.7 numbers were measured with (red: 0.8 mm, half the light); the
    # renderer's default since issue 13 (1/σ_tr of Jensen et al. 2001's Skin1, red 3.7 mm) flattens the diffuse
    old_sss = SubsurfaceParams(scale=0.5, penetration_depth_mm=PENETRATION_DEPTH_MM, fraction=0.5)
    r = render_polarised(h, pixel_size_mm=PS, light_dirs=L, specular=ts, bit_depth=None, exposure=0.8, seed=3,
                         subsurface=old_sss)
    sep = separate_acquisition(r.acquisition, channels="red")
    f_par, f_cr = specular_polarisation(L)
    return sep.specular[..., 0], sep.diffuse[..., 0], L, ts, f_par - f_cr


def _rms(normals):
    a = groove_plane_angles(normals, pixel_size_mm=PS, half_width_mm=HALF)
    return float(np.sqrt(np.mean((a - 60.0) ** 2)))


def test_v_groove_plane_angles_beat_thesis(groove):
    S, D, L, ts, gain = groove
    lam = _rms(photometric_stereo(S + D, L, dark_fraction=0.05).normals)
    spec = _rms(shape_from_specular(S, D, L, params=ts, light_gain=gain).normals)
    ward = _rms(shape_from_specular(S, D, L, model="ward", params=WardParams(rho_s=0.2, sigma=0.3),
                                    target="diffuse+specular", light_gain=gain).normals)
    # measured: Lambertian PS 10.6°, diffuse+specular Ward 4.00°, specular-only TS 1.53° (thesis 9.6/4.28/2.89)
    assert lam > 8.0
    assert ward < 4.28 and spec < 2.0 and spec < ward < lam


def test_bounded_refinement_stays_in_the_search_space(groove):
    S, D, L, ts, gain = groove
    res = shape_from_specular(S, D, L, params=ts, light_gain=gain, bounded=True)
    ev = res.evidence
    ends = search_space(res.upper.normals[ev], res.lower.normals[ev], n_slant=2, n_tilt=1, margin_deg=5.0)
    slant = np.degrees(np.arccos(np.clip(res.normals[ev][:, 2], -1, 1)))
    lo, hi = np.degrees(np.arccos(ends[:, 0, 2])), np.degrees(np.arccos(ends[:, 1, 2]))
    assert np.all(slant >= lo - 0.01) and np.all(slant <= hi + 0.01)
    assert _rms(res.normals) < 2.0   # measured 1.53° (the unbounded fit leaves the range at 12 of 12288 pixels)


def test_thesis_single_light_mode_and_bad_inputs(groove):
    S, D, L, ts, gain = groove
    res = shape_from_specular(S, D, L, params=ts, light_gain=gain, lights="max", refine=0)
    assert res.best_light.min() >= 0 and res.best_light.max() < 4
    # measured 8.35° — worse than the thesis's 2.89°: one highlight per pixel leaves one direction of the
    # normal undetermined; the default (all lights, refined) gets 1.58° (test above)
    assert _rms(res.normals) < 9.5
    with pytest.raises(ValueError, match="unknown reflectance model 'cook'"):
        shape_from_specular(S, D, L, model="cook")
    with pytest.raises(ValueError, match="no specular lobe"):
        shape_from_specular(S, D, L, model="lambert")
    with pytest.raises(ValueError, match="unknown lights mode"):
        shape_from_specular(S, D, L, lights="best")
    with pytest.raises(ValueError, match="same"):
        shape_from_specular(S[:3], D, L)


def test_fit_scale_handles_camera_units(groove):
    S, D, L, ts, gain = groove
    res = shape_from_specular(255 * S, 255 * D, L, params=ts, light_gain=gain, fit_scale=True)
    # the scale is searched on a log grid by the joint residual of the normal fits, not alternated from the
    # too-flat diffuse-only normals: measured 0.997 × 255 and RMS 1.57° (as with the true scale, 1.53°; the
    # alternation stopped at 0.92 × 255 and 4.5°)
    assert 0.97 * 255 < res.scale < 1.03 * 255
    assert _rms(res.normals) < 2.0
    small = shape_from_specular(1e-3 * S, 1e-3 * D, L, params=ts, light_gain=gain, fit_scale=True)
    assert abs(small.scale / 1e-3 - res.scale / 255) < 1e-3 * res.scale / 255   # independent of the units


def test_fit_scale_on_the_phong_sphere():
    N, mask, L, prm, S, D = _phong_sphere()
    res = shape_from_specular(100 * S, 100 * D, L, model="phong", params=prm, mask=mask, fit_scale=True)
    # measured 1.010 × 100 and mean error 0.102° (0.094° with the known scale)
    assert 0.97 * 100 < res.scale < 1.03 * 100
    assert np.nanmean(angular_error_deg(res.normals, N, res.mask)[res.mask]) < 0.2


def test_specular_relief_keeps_more_fine_detail_on_wrinkled_skin():
    from scipy import ndimage

    from napari_skinps.reconstruction.gradients import normals_to_gradients
    from napari_skinps.reconstruction.integration import integrate
    from napari_skinps.synthetic.rendering import SkinSampleSettings, skin_surface_for

    ps = 0.065
    h = skin_surface_for(SkinSampleSettings(shape=(128, 128), pixel_size_mm=ps, seed=0)).height_mm
    L = light_ring(4, 40, 45)
    ts = TorranceSparrowParams()
    r = render_polarised(h, pixel_size_mm=ps, light_dirs=L, specular=ts, bit_depth=16, exposure=1.5, seed=0)
    sep = separate_acquisition(r.acquisition, channels="red")
    S, D = sep.specular[..., 0] / (65535 * 1.5), sep.diffuse[..., 0] / (65535 * 1.5)
    f_par, f_cr = specular_polarisation(L)

    def highpass(z):
        return (z - ndimage.gaussian_filter(z, 0.3 / ps))[8:-8, 8:-8]

    ref = highpass(h - h.mean())
    ratio = {}
    for name, normals in (("diffuse", photometric_stereo(D, L, dark_fraction=0.05).normals),
                          ("specular", shape_from_specular(S, D, L, params=ts, light_gain=f_par - f_cr).normals)):
        z = highpass(integrate(*normals_to_gradients(normals), pixel_size_mm=ps))
        ratio[name] = (z.std() / ref.std(), np.corrcoef(z.ravel(), ref.ravel())[0, 1])
    # measured at 256 px (docs/polarisation-evidence.md): amplitude 0.48 diffuse vs 0.89 specular, corr 0.98
    assert ratio["specular"][0] > ratio["diffuse"][0] + 0.25
    assert ratio["specular"][1] > 0.9 and ratio["specular"][1] > ratio["diffuse"][1] - 0.02


def test_tabulated_model_matches_the_model():
    from napari_skinps.polarisation._lookup import Table, uv_normals
    from napari_skinps.reflectance import VIEW_DIR, reflectance_model

    L = light_ring(4, 40, 45)
    L = L / np.linalg.norm(L, axis=1, keepdims=True)
    rm, prm = reflectance_model("torrance_sparrow"), TorranceSparrowParams()
    tab = Table(rm, prm, L, np.ones(4), lambert=False, size=512, max_slant=np.deg2rad(60)).scaled(2.0)
    rng = np.random.default_rng(1)
    u, v = (rng.uniform(-0.5, 0.5, 2000).astype(np.float32) for _ in range(2))      # slants up to 53°
    f, ju, jv = tab.bilinear(u, v, None)
    exact = 2.0 * rm(uv_normals(u, v), L, VIEW_DIR, prm)
    assert np.abs(f - exact).max() < 1e-3 * exact.max()               # measured 1.3e-4
    e = np.float32(1e-3)
    for j, (du, dv) in ((ju, (e, 0)), (jv, (0, e))):   # the interpolant's gradient vs central differences
        fd = rm(uv_normals(u + du, v + dv), L, VIEW_DIR, prm) - rm(uv_normals(u - du, v - dv), L, VIEW_DIR, prm)
        fd *= 2.0 / (2 * e)
        assert np.abs(j - fd).max() < 0.03 * np.abs(fd).max()          # measured 1.6 % (cell spacing 0.0036)
