"""Report figures (io.figures): file names and panel size as documented, and what they show against an analytic
sphere's truth (height brightest at the top of the sphere, normals' colours, the albedo's colour balance)."""

import cv2
import numpy as np
import pytest

from napari_skinps.io.figures import PANEL_PX, panel_box, write_figures
from napari_skinps.reconstruction.pipeline import reconstruct

from analytic import sphere_acquisition

SHAPE = (48, 64)


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    acq = sphere_acquisition(shape=SHAPE, n_lights=4)
    rec = reconstruct(acq, integrator="lsq")
    out = tmp_path_factory.mktemp("figures")
    names = write_figures(rec, out)
    read = {n: cv2.imread(str(out / n), cv2.IMREAD_COLOR)[..., ::-1] for n in names}  # BGR → RGB
    return names, read, acq


def _panel(img, index):
    rows, cols = panel_box(SHAPE, index)
    return img[rows, cols].astype(float)


def _truth_panel(a):
    """The analytic map resampled the way a panel is (nearest neighbour up)."""
    ph, pw = _panel_shape()
    return cv2.resize(a.astype(np.float32), (pw, ph), interpolation=cv2.INTER_NEAREST)


def _panel_shape():
    s = PANEL_PX / max(SHAPE)
    return round(SHAPE[0] * s), round(SHAPE[1] * s)


def test_file_names_and_panel_size(figures):
    names, read, _ = figures
    assert names == ["albedo.png", "normals.png", "height.png", "relief.png", "error.png"]  # ground truth: error
    ph, pw = _panel_shape()
    assert max(ph, pw) == PANEL_PX
    n_panels = {"albedo.png": 4, "normals.png": 3, "height.png": 3, "relief.png": 3, "error.png": 3}  # + RGB
    for name, img in read.items():
        assert img.dtype == np.uint8 and img.shape[2] == 3
        last = panel_box(SHAPE, n_panels[name] - 1)
        assert img.shape[1] >= last[1].stop and img.shape[0] >= last[0].stop, name


def test_height_figure_is_brightest_at_the_top_of_the_sphere(figures):
    _, read, acq = figures
    panel = _panel(read["height.png"], 0)
    lum = panel @ [0.299, 0.587, 0.114]  # viridis rises in lightness with the value
    inside = _truth_panel(acq.ground_truth.mask) > 0
    truth = _truth_panel(acq.ground_truth.height_mm)
    # lightness follows the true height inside the sphere: the brightest pixels are at the top (the centre)
    r = np.corrcoef(lum[inside], truth[inside])[0, 1]
    assert r > 0.95
    top = np.argwhere(inside & (lum >= np.max(lum[inside]) - 1))  # the colour scale clips the top 0.5 %
    iy, ix = top.mean(axis=0)
    h, w = lum.shape
    assert abs(iy - h / 2) < 0.05 * h and abs(ix - w / 2) < 0.05 * w
    # outside the mask (NaN height) is drawn apart from every viridis colour: pale blue
    assert np.allclose(panel[0, 0], (205, 220, 245))


def test_normals_figure_colours_follow_the_true_normals(figures):
    _, read, acq = figures
    panel = _panel(read["normals.png"], 0)
    inside = _truth_panel(acq.ground_truth.mask) > 0
    for k in range(3):  # RGB = (n + 1) / 2 of the true normals, within the reconstruction's error
        truth = (_truth_panel(acq.ground_truth.normals[..., k]) + 1) / 2 * 255
        assert np.median(np.abs(panel[..., k] - truth)[inside]) < 8


def test_albedo_rgb_panel_keeps_the_colour_balance(figures):
    _, read, acq = figures
    rgb = _panel(read["albedo.png"], 3)
    inside = cv2.erode(_truth_panel(acq.ground_truth.mask).astype(np.uint8), np.ones((9, 9))) > 0
    r, g, b = (np.median(rgb[..., k][inside]) for k in range(3))
    # the sphere's albedos are 0.6, 0.48, 0.36 (tests/analytic.py): green / red 0.8, blue / red 0.6
    assert g / r == pytest.approx(0.8, abs=0.03) and b / r == pytest.approx(0.6, abs=0.03)
