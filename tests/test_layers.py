"""layers.py: acquisitions and reconstructions as napari layer-data tuples, checked against analytic truth."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from analytic import sphere, sphere_acquisition
from napari_skinps.acquisition import GREY_WEIGHTS
from napari_skinps._napari.layers import (ACQUISITION_KEY, KIND_KEY, acquisition_layers, albedo_to_rgb,
                                  auto_z_exaggeration, height_surface, main_channel, normals_to_rgb,
                                  reconstruction_layers, reconstruction_surface)


def _fake_reconstruction(channels=("red", "green", "blue"), shape=(64, 80), pixel_size_mm=0.1):
    """A Reconstruction-like record holding the exact sphere (layers.py only reads these attributes)."""
    normals, height, mask = sphere(shape, pixel_size_mm=pixel_size_mm or 1.0)
    h = np.where(mask, height - height[mask].mean(), np.nan).astype(np.float32)
    results = {}
    for i, ch in enumerate(channels):
        albedo = np.where(mask, 0.2 * (i + 1), 0.0).astype(np.float32)
        results[ch] = SimpleNamespace(channel=ch, normals=normals, albedo=albedo, mask=mask, height=h,
                                      height_unit="mm" if pixel_size_mm else "px", timings_s={})

    class Rec(SimpleNamespace):
        def __getitem__(self, ch):
            return self.results[ch]

    return Rec(results=results, channels=tuple(channels), pixel_size_mm=pixel_size_mm), h, mask


def _by_name(tuples):
    return {kw["name"]: (data, kw, kind) for data, kw, kind in tuples}


def test_acquisition_layers_one_stack_per_channel_with_mm_scale():
    acq = sphere_acquisition(n_lights=4)  # 64 × 80, pixel 0.1 mm, red green blue, mask and ground truth
    layers = _by_name(acquisition_layers(acq))
    for ch, cmap in (("red", "red"), ("green", "green"), ("blue", "blue")):
        data, kw, kind = layers[f"TEST-01 {ch}"]
        assert kind == "image" and data.shape == (4, 64, 80) and data.dtype == np.uint16
        np.testing.assert_array_equal(data, acq.images[..., acq.channels.index(ch)])
        assert kw["scale"] == (1.0, 0.1, 0.1) and kw["colormap"] == cmap
        assert kw["units"] == ("mm", "mm", "mm")  # napari: one length unit per world axis (module docstring)
        lo, hi = kw["contrast_limits"]
        assert 0 <= lo < hi <= acq.images.max()
        assert kw["metadata"][ACQUISITION_KEY] is acq and kw["metadata"]["unit"] == "mm"
    mask, kw, kind = layers["TEST-01 mask"]
    assert kind == "labels" and kw["scale"] == (0.1, 0.1) and kw["units"] == ("mm", "mm")
    np.testing.assert_array_equal(mask > 0, acq.mask)
    height, kw, _ = layers["TEST-01 true height"]
    assert np.all(np.isfinite(height[acq.mask])) and np.all(np.isnan(height[~acq.mask]))
    assert kw["metadata"][KIND_KEY] == "true_height"
    assert layers["TEST-01 true normals"][1]["rgb"] is True


def test_acquisition_layers_without_pixel_size_use_unit_scale():
    acq = sphere_acquisition().replace(pixel_size_mm=None)
    data, kw, _ = acquisition_layers(acq, name="obj")[0]
    assert kw["name"] == "obj red" and kw["scale"] == (1.0, 1.0, 1.0) and kw["metadata"]["unit"] == "px"
    assert kw["units"] == ("pixel",) * 3


def test_normals_to_rgb_flat_is_half_half_one_and_black_outside():
    n = np.zeros((3, 4, 3), np.float32)
    n[..., 2] = 1
    mask = np.ones((3, 4), bool)
    mask[0, 0] = False
    rgb = normals_to_rgb(n, mask)
    np.testing.assert_allclose(rgb[1, 1], (0.5, 0.5, 1.0))
    np.testing.assert_array_equal(rgb[0, 0], 0)
    assert rgb.min() >= 0 and rgb.max() <= 1


def test_albedo_to_rgb_keeps_the_colour_ratio():
    a = {"red": np.full((4, 4), 0.6), "green": np.full((4, 4), 0.3), "blue": np.full((4, 4), 0.15)}
    rgb = albedo_to_rgb(a)
    np.testing.assert_allclose(rgb[0, 0], (1.0, 0.5, 0.25), rtol=1e-6)
    with pytest.raises(ValueError, match="missing \\['blue'\\]"):
        albedo_to_rgb({"red": a["red"], "green": a["green"]})


def test_height_surface_vertices_are_the_analytic_height_without_nan():
    normals, height, mask = sphere((64, 80), pixel_size_mm=0.1)
    h = np.where(mask, height, np.nan)
    vertices, faces, values, colors, step = height_surface(h, pixel_size_mm=0.1)
    assert step == 1 and colors is None
    assert vertices.shape == (mask.sum(), 3) and np.all(np.isfinite(vertices))
    rows, cols = np.nonzero(mask)
    np.testing.assert_allclose(vertices[:, 1], rows * 0.1, atol=1e-5)
    np.testing.assert_allclose(vertices[:, 2], cols * 0.1, atol=1e-5)
    np.testing.assert_allclose(vertices[:, 0], height[rows, cols], atol=1e-6)
    assert faces.dtype == np.int32 and faces.min() >= 0 and faces.max() < len(vertices)
    # inner pixels: 2 triangles per cell whose 4 corners are valid, fewer at the rim
    full_cells = (mask[:-1, :-1] & mask[1:, :-1] & mask[:-1, 1:] & mask[1:, 1:]).sum()
    assert 2 * full_cells <= len(faces) <= 2 * (mask.shape[0] - 1) * (mask.shape[1] - 1)
    # counter-clockwise seen from +z: the face normals (z, row, col) point toward +z (axis 0)
    v = vertices[faces]
    fn = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    assert np.all(fn[:, 0] > 0)
    np.testing.assert_allclose(values, vertices[:, 0])


def test_height_surface_downsamples_to_max_vertices():
    h = np.zeros((1000, 1000), np.float32)
    vertices, faces, _, _, step = height_surface(h, max_vertices=250_000)
    assert len(vertices) <= 250_000 and step == 2
    assert len(faces) == 2 * 499 * 499
    np.testing.assert_allclose(vertices[:, 1].max(), 998.0)


def test_reconstruction_layers_rgb_albedo_normals_heights_relief_and_surface():
    rec, h, mask = _fake_reconstruction()
    layers = _by_name(reconstruction_layers(rec))
    assert set(layers) == {"albedo", "normals red", "normals green", "normals blue", "height red",
                           "height green", "height blue", "relief blue"}  # blue: the recommended channel
    albedo, kw, _ = layers["albedo"]
    assert albedo.shape == (64, 80, 3) and kw["rgb"] and kw["scale"] == (0.1, 0.1) and kw["units"] == ("mm", "mm")
    np.testing.assert_allclose(albedo[mask][0], (1 / 3, 2 / 3, 1.0), rtol=1e-5)
    for ch in ("red", "green", "blue"):
        height, kw, kind = layers[f"height {ch}"]
        assert kind == "image" and kw["scale"] == (0.1, 0.1) and kw["units"] == ("mm", "mm")
        assert kw["metadata"]["skinps_channel"] == ch and kw["metadata"]["unit"] == "mm"
        np.testing.assert_array_equal(height[mask], h[mask])
        assert kw["visible"] == (ch == "blue")  # main channel: the least biased one
        assert layers[f"normals {ch}"][0].shape == (64, 80, 3) and not layers[f"normals {ch}"][1]["visible"]
    (vertices, faces, values), kw, kind = reconstruction_surface(rec, albedo=albedo, z_exaggeration=1.0)
    assert kind == "surface" and vertices.shape == (mask.sum(), 3) and not np.isnan(vertices).any()
    assert kw["vertex_colors"].shape == (len(vertices), 3) and len(values) == len(vertices)
    assert kw["metadata"]["skinps_channel"] == "blue" and kw["metadata"]["z_exaggeration"] == 1.0
    assert kw["units"] == ("mm", "mm", "mm") and kw.get("visible", True)
    # the surface's values are the albedo's luminance with the acquisition's grey weights
    w = GREY_WEIGHTS
    expected = (w["red"] / 3 + w["green"] * 2 / 3 + w["blue"]) / sum(w.values())
    np.testing.assert_allclose(values, expected, rtol=1e-5)
    # the lowest vertex sits at z = 0 once translated (the sphere's rim), the highest at its 2.9 mm top
    z = vertices[:, 0] + kw["translate"][0]
    assert z.min() == pytest.approx(0.0, abs=1e-6) and z.max() == pytest.approx(np.nanmax(h) - np.nanmin(h), rel=1e-5)


def test_reconstruction_layers_shown_and_hidden_parts_split_the_whole():
    rec, _, _ = _fake_reconstruction()
    names = [kw["name"] for _, kw, _ in reconstruction_layers(rec)]
    shown = reconstruction_layers(rec, part="shown")
    hidden = reconstruction_layers(rec, part="hidden")
    assert [kw["name"] for _, kw, _ in shown] == ["albedo", "height blue", "relief blue"]
    assert all(kw.get("visible", True) for _, kw, _ in shown) and not any(kw["visible"] for _, kw, _ in hidden)
    assert sorted(names) == sorted(kw["name"] for _, kw, _ in shown + hidden)
    # "shown" in two: the picture (drawn first), then the visible layers under it. The sphere's height is NaN
    # outside its mask, where the relief is transparent: the albedo (black there) belongs to the picture
    top, below = reconstruction_layers(rec, part="top"), reconstruction_layers(rec, part="below")
    assert [kw["name"] for _, kw, _ in top] == ["albedo", "relief blue"]
    assert [kw["name"] for _, kw, _ in below] == ["height blue"]
    np.testing.assert_array_equal(top[-1][0], shown[-1][0])
    for res in rec.results.values():  # a height known everywhere: the opaque relief alone is the picture
        res.height = np.nan_to_num(res.height)
    top, below = reconstruction_layers(rec, part="top"), reconstruction_layers(rec, part="below")
    assert [kw["name"] for _, kw, _ in top] == ["relief blue"]
    assert [kw["name"] for _, kw, _ in below] == ["albedo", "height blue"]
    with pytest.raises(ValueError, match="part must be"):
        reconstruction_layers(rec, part="visible")


def test_relief_of_a_quadric_form_plus_grooves_is_the_grooves():
    """A 40 mm patch: 300 mm radius curvature (1.3 mm sag) + 20 µm grooves every 1 mm; the relief keeps the grooves
    (their RMS, analytic) and drops the form (its RMS is 40 × theirs), on limits symmetric about 0."""
    from napari_skinps._napari.relief import RELIEF_COLORMAP, relief_layer

    px, n = 0.05, 800
    y, x = (np.mgrid[0:n, 0:n] + 0.5) * px - n * px / 2
    form = -(x**2 + y**2) / (2 * 300.0)
    grooves = 0.010 * np.cos(2 * np.pi * x / 1.0)  # ±10 µm, period 1 mm: RMS 10/√2 µm
    data, kw, kind = relief_layer((form + grooves).astype(np.float32), pixel_size_mm=px, channel="green",
                                  metadata={"unit": "mm"})
    assert kind == "image" and kw["name"] == "relief green" and kw["colormap"] == RELIEF_COLORMAP
    assert kw["metadata"]["unit"] == "µm" and kw["metadata"]["cutoff_mm"] == 2.5  # ISO 4288: Ra 6.4 µm
    assert kw["units"] == ("mm", "mm") and kw["scale"] == (px, px)
    inner = data[100:-100, 100:-100]  # ISO 4288: away from the ends by about λc / 2
    assert np.sqrt(np.mean(inner**2)) == pytest.approx(1e3 * 0.010 / np.sqrt(2), rel=0.02)
    np.testing.assert_allclose(inner, 1e3 * grooves[100:-100, 100:-100], atol=0.3)  # µm
    lo, hi = kw["contrast_limits"]
    assert lo == -hi and 9.0 < hi <= 10.0  # 99th percentile of |relief|: just under the 10 µm amplitude
    assert np.std(1e3 * form) > 30 * np.sqrt(np.mean(inner**2))  # so a relief RMS near 7 µm is not the form


def test_relief_low_pass_on_the_coarse_grid_matches_the_full_resolution_filter():
    """The L-filter's mean surface computed on a 4× coarser grid and interpolated back (relief._l_filter_mean_surface)
    against roughness.filters.areal_filter at full resolution, on a rough random field with waviness."""
    from napari_skinps._napari.relief import _l_filter_mean_surface
    from napari_skinps.roughness.filters import areal_filter
    from scipy import ndimage

    rng = np.random.default_rng(3)
    px = 0.065
    z = ndimage.gaussian_filter(rng.normal(size=(600, 700)), 3) * 0.05
    z += 0.02 * np.sin(2 * np.pi * np.arange(700) * px / 15.0)[None, :]
    fast = _l_filter_mean_surface(z.astype(np.float32), 8.0, px)
    full = areal_filter(z, cutoff_mm=8.0, pixel_size_mm=px, kind="lowpass")
    relief = z - full
    assert np.sqrt(np.mean((fast - full) ** 2)) < 0.005 * np.sqrt(np.mean(relief**2))


def test_reconstruction_layers_single_channel_grey_albedo_and_pixel_units():
    rec, h, mask = _fake_reconstruction(channels=("white",), pixel_size_mm=None)
    layers = _by_name(reconstruction_layers(rec))
    albedo, kw, _ = layers["albedo"]
    assert albedo.ndim == 2 and kw["colormap"] == "gray" and albedo.max() == pytest.approx(1.0)
    assert layers["height white"][1]["scale"] == (1.0, 1.0)
    assert layers["height white"][1]["units"] == ("pixel", "pixel")
    assert layers["height white"][1]["metadata"]["unit"] == "px"
    assert layers["relief white"][1]["metadata"]["unit"] == "px"  # no pixel size: the form removal only
    assert layers["relief white"][1]["metadata"]["cutoff_mm"] is None
    assert "vertex_colors" not in reconstruction_surface(rec)[1]
    with pytest.raises(ValueError, match="choose one of"):
        reconstruction_layers(rec, main="red")


def test_main_channel_and_auto_exaggeration():
    assert main_channel(("red", "green", "blue", "white")) == "blue"  # recommended_channel: least biased
    assert main_channel(("red", "green")) == "green"
    assert main_channel(("red", "grey")) == "red"
    h = np.linspace(0, 0.05, 100)[None, :].repeat(100, 0)  # 0.05 mm relief on a 10 mm patch
    zx = auto_z_exaggeration(h, 10.0)
    assert zx in (10.0, 20.0) and 0.05 * zx <= 1.0
    assert auto_z_exaggeration(h * 100, 10.0) == 1.0


def test_rgb_to_normals_inverts_the_display_image():
    from napari_skinps._napari.layers import normals_to_rgb, rgb_to_normals

    rng = np.random.default_rng(0)
    n = rng.normal(size=(20, 30, 3)).astype(np.float32)
    n[..., 2] = np.abs(n[..., 2]) + 0.1
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    mask = rng.random((20, 30)) > 0.2
    back, m = rgb_to_normals(normals_to_rgb(n, mask))
    np.testing.assert_array_equal(m, mask)
    np.testing.assert_allclose(back[mask], n[mask], atol=1e-6)
    assert np.isnan(back[~mask]).all()
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        rgb_to_normals(np.zeros((4, 4)))
    with pytest.raises(ValueError, match="must be float"):
        rgb_to_normals((255 * normals_to_rgb(n, mask)).astype(np.uint8))
