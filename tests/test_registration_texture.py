"""The ICP on the texture (``register(icp_highpass_mm=...)``, validation/registration_texture.py) on an analytic
pair: band-limited random texture (20 µm RMS) on an off-centre paraboloid form (1 mm over a 16 mm field), the
follow-up the same surface rotated by 1.5°, shifted by (0.23, −0.17) mm and, for the relief change, 0.8 × as high
— issue 17's S039 failure in small: on the full heights the ICP explains the shallower form by a lateral stretch.
The truths are the construction's transform and tilt."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from napari_skinps.validation.registration import RegistrationError, register

PS, N, ROT, SHIFT = 0.1, 160, 1.5, (0.23, -0.17)
C = np.array([(N - 1) / 2 * PS, -(N - 1) / 2 * PS])  # the field centre, mm (x right, y up)


def _rotation(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


@pytest.fixture(scope="module")
def surface():
    """``surface(x, y)`` mm: cubic-spline texture on a canvas beyond the field + the paraboloid form."""
    margin = 40
    tex = ndimage.gaussian_filter(np.random.default_rng(0).normal(size=(N + 2 * margin,) * 2), 3.0)
    spline = ndimage.spline_filter(tex * (0.020 / tex.std()), order=3)
    centre, side = np.array([0.3 * N * PS, -0.4 * N * PS]), N * PS

    def z(x, y):
        t = ndimage.map_coordinates(spline, [-y / PS + margin, x / PS + margin], order=3, prefilter=False)
        return t + 1.0 * ((x - centre[0]) ** 2 + (y - centre[1]) ** 2) / side ** 2

    return z


def _pair(surface, relief=0.8, tilt=(0.0, 0.0), piston=0.0):
    rows, cols = np.indices((N, N))
    x, y = cols * PS, -rows * PS
    base = surface(x, y)
    p = np.stack([x - C[0], y - C[1]], axis=-1) @ _rotation(ROT).T + C + np.array(SHIFT)
    follow = relief * surface(p[..., 0], p[..., 1]) + tilt[0] * x + tilt[1] * y + piston
    return follow, base


def _corner_error_px(reg) -> float:
    """Largest distance (px) between where the registration and the truth put the baseline field's corners:
    baseline point X shows in the follow-up at R(−θ)(X − c − shift) + c."""
    corners = np.array([[0, 0], [(N - 1) * PS, 0], [0, -(N - 1) * PS], [(N - 1) * PS, -(N - 1) * PS]])
    R = _rotation(-ROT)
    true = (corners - C - np.array(SHIFT)) @ R.T + C
    est = corners @ reg.matrix[:2, :2].T + reg.matrix[:2, 3]
    return float(np.linalg.norm(est - true, axis=1).max() / PS)


def test_a_shallower_form_does_not_stretch_the_texture_fit(surface):
    follow, base = _pair(surface)
    kw = dict(pixel_size_mm=PS, reference_pixel_size_mm=PS, max_rotation_deg=10, with_scale=True)
    full = register(follow, base, **kw)
    assert abs(full.scale - 1) > 0.02  # the failure this surface reproduces: measured 1.045
    reg = register(follow, base, icp_highpass_mm=0.5, **kw)
    assert reg.converged, reg.message
    assert reg.scale == pytest.approx(1.0, abs=0.002)  # measured 0.9997
    assert reg.rotation_deg == pytest.approx(-ROT, abs=0.02)  # measured −1.499° (full heights: −1.465°)
    assert _corner_error_px(reg) < 0.15
    rigid = register(follow, base, icp_highpass_mm=0.5, **{**kw, "with_scale": False})
    assert rigid.converged and _corner_error_px(rigid) < 0.15


def test_tilt_and_piston_come_from_the_full_heights(surface):
    """The texture carries no tilt: it is fitted afterwards on the full heights (here the follow-up is tilted by
    slopes (0.01, −0.006) and raised by 0.3 mm, the relief unchanged)."""
    follow, base = _pair(surface, relief=1.0, tilt=(0.01, -0.006), piston=0.3)
    reg = register(follow, base, pixel_size_mm=PS, reference_pixel_size_mm=PS, max_rotation_deg=10,
                   with_scale=False, icp_highpass_mm=0.5)
    assert reg.converged, reg.message
    assert reg.tilt_deg == pytest.approx(np.degrees(np.arctan(np.hypot(0.01, 0.006))), abs=0.02)
    assert _corner_error_px(reg) < 0.15
    # resampled into the baseline's frame, the follow-up is the baseline again: tilt and piston are gone
    moved = reg.resample(follow, base, pixel_size_mm=PS, reference_pixel_size_mm=PS)
    ok = np.isfinite(moved)
    assert ok.mean() > 0.9 and np.sqrt(np.mean((moved[ok] - base[ok]) ** 2)) < 0.002


def test_icp_highpass_must_be_positive(surface):
    follow, base = _pair(surface)
    with pytest.raises(RegistrationError, match="icp_highpass_mm must be > 0"):
        register(follow, base, pixel_size_mm=PS, reference_pixel_size_mm=PS, icp_highpass_mm=0.0)
