"""``skinps view`` / ``skinps demo --napari``: napari opens with the acquisition, the dock runs, layers appear."""

from __future__ import annotations

import numpy as np
import pytest

from napari_skinps import cli
from napari_skinps._widgets.launch import open_viewer

from widget_helpers import PIXEL_SIZE_MM


def test_open_viewer_runs_the_dock_and_switches_to_3d(qtbot, sphere_acq):
    viewer, dock = open_viewer(sphere_acq, integrator="lsq", robust=True)
    try:
        qtbot.waitUntil(lambda: dock.worker is None and "height red" in viewer.layers, timeout=60_000)
        qtbot.waitUntil(lambda: viewer.dims.ndisplay == 3, timeout=5_000)
        assert dock.integrator.value == "lsq" and dock.ps_method.value == "robust"  # robust=True: its alias
        assert dock.reconstruction.parameters["ps_method"] == "robust"
        assert tuple(viewer.layers["height red"].scale) == pytest.approx((PIXEL_SIZE_MM, PIXEL_SIZE_MM))
        # 3D shows the Surface alone (issue 16 item 3), shaded: the albedo is uniform on the sphere, so any
        # spread of brightness over it comes from the relief (a flat image of the albedo has none)
        qtbot.waitUntil(lambda: "surface" in viewer.layers, timeout=5_000)
        assert [ly.name for ly in viewer.layers if ly.visible] == ["surface"]
        assert tuple(viewer.scene.camera.angles) != (0, 0, 0)  # tilted, so the relief shows
        flat = viewer.layers["albedo"].data[np.isfinite(viewer.layers["height red"].data)]
        assert np.ptp(flat, axis=0).max() < 1e-3
        shot = viewer.screenshot(canvas_only=True, flash=False)[..., :3].astype(float)
        lit = shot.sum(axis=-1) > 30  # the sphere against the black canvas
        assert lit.mean() > 0.05 and np.std(shot.mean(axis=-1)[lit]) > 15
        truth = sphere_acq.ground_truth.height_mm
        h = viewer.layers["height red"].data
        inside = np.isfinite(h) & sphere_acq.mask
        resid = (h - truth)[inside]
        assert np.sqrt(np.mean((resid - resid.mean()) ** 2)) < 0.05  # mm; sphere radius 2.9 mm
    finally:
        viewer.close()


def test_cli_view_opens_the_given_acquisition(monkeypatch, sphere_file):
    opened = {}

    def fake_open_viewer(acq, **kw):
        opened.update(acq=acq, **kw)

    import napari

    monkeypatch.setattr(napari, "run", lambda *a, **k: None)
    monkeypatch.setattr("napari_skinps._widgets.launch.open_viewer", fake_open_viewer)
    assert cli.main(["view", str(sphere_file), "--robust", "--3d"]) == 0
    assert opened["acq"].metadata.subject_id == "TEST-01"
    assert opened["robust"] and opened["open_3d"] and opened["run"] and opened["ps_method"] == "lsq"
    assert cli.main(["view", str(sphere_file.with_name("missing.skinps.tif"))]) == 1
