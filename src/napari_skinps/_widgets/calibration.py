"""The "Calibration" dock: ColorChecker → CCM (ΔE2000 table, before/after images) → exposures → crosstalk →
lights → flat field → scale → save.

One tab per group of steps; each step is a button that runs alone. A thin view over the steps of
:mod:`napari_skinps.calibration.workflow` (the ones ``skinps calibrate`` runs): chart, exposure and saving here,
crosstalk, flat field, chrome / matte sphere, ruler and checkerboard in ``_calibration_rig``,
``_calibration_lights``, ``_calibration_scale``; options default to the steps' settings dataclasses. Detection,
the fit, the spheres, the flat field and the checkerboard run in a thread worker (``_calibration_jobs``).

The chart's four corners live in a Points layer ("chart corners": top-left (dark skin), top-right, bottom-right,
bottom-left of the patch grid): "Detect chart" fills it; or "Sample patches" creates it empty for four clicks
and, with four points, samples the patches. The sampled areas are drawn in a Shapes layer ("chart patches", with
the chart image's scale) whenever the points change; press "Sample patches" again after moving them. The ΔE
table stays hidden until a fit fills it.

The calibration file defaults to ``calibration.json`` beside the chart image (the folder of the file its layer
was opened from, else of an acquisition file chosen for a step, else the working folder) and follows the chart
image until the user edits the path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from magicgui.widgets import CheckBox, ComboBox, Container, FileEdit, FloatSpinBox, Label, LineEdit, ProgressBar
from magicgui.widgets import PushButton
from qtpy.QtWidgets import QTableWidget, QTableWidgetItem, QTabWidget, QVBoxLayout, QWidget

from ..calibration.colour_checker import PATCH_NAMES, patch_polygons, patch_statistics
from ..calibration.colour_correction import CCM_METHODS
from ..calibration.exposure import DEFAULT_CHANNELS
from ..calibration.file import Calibration
from ..calibration.workflow import ChartSettings, ExposureSettings, linear_rgb, run_exposure, save_calibration
from ._calibration_jobs import chart_job, detect_job
from ._calibration_lights import LightSteps
from ._calibration_rig import RigSteps
from ._calibration_scale import ScaleSteps
from ._coords import to_pixels
from ._layer_update import add_or_update_layers
from ._scroll import scrolled_layout
from ._worker import WorkerDockMixin, disconnect_quietly

__all__ = ["CalibrationWidget"]

CORNERS_LAYER, PATCHES_LAYER, CORRECTED_SUFFIX = "chart corners", "chart patches", " (colour-corrected)"
STRONGEST = "strongest"  # reference-channel choice: ExposureSettings.reference_channel None
NO_FIT = "ΔE2000 per patch (before → after the correction) appears here after step 2"
CALIBRATION_NAME = "calibration.json"


class CalibrationWidget(WorkerDockMixin, QWidget):
    """Dock widget walking through the rig calibration steps."""

    def __init__(self, napari_viewer):
        super().__init__()
        self.viewer = napari_viewer
        self.calibration = Calibration()  #: what has been computed so far (saved by "Save")
        self.chart = None  #: the last :class:`~napari_skinps.calibration.colour_correction.ChartCalibration`

        self.image = ComboBox(label="chart image", choices=self._image_choices, nullable=True,
                              tooltip="an RGB image layer of the ColorChecker 24 (linear camera values)")
        self.detect_button = PushButton(text="1a. Detect chart")
        self.sample_button = PushButton(text="1b. or sample patches at 4 corner points you click",
                                        tooltip=f"click the corners into the '{CORNERS_LAYER}' Points layer: "
                                                "dark skin's corner first, then clockwise")
        chart, exposure = ChartSettings(), ExposureSettings()
        self.margin = FloatSpinBox(label="patch margin", value=chart.margin, min=0.0, max=0.45, step=0.05,
                                   tooltip="fraction of each patch cell left out on each side")
        self.black_level = FloatSpinBox(label="black level", value=chart.black_level, min=0.0, max=1e6,
                                        tooltip="subtracted from the chart image first (camera units)")
        self.method = ComboBox(label="CCM method", choices=CCM_METHODS, value=chart.method)
        self.white = CheckBox(text="white preservation (neutral stays neutral)", value=chart.white_preservation)
        self.exclude_saturated = CheckBox(text="leave saturated patches out of the fit",
                                          value=chart.exclude_saturated)
        self.fit_button = PushButton(text="2. Fit colour correction")
        self.table = QTableWidget(len(PATCH_NAMES), 3)
        self.table.setHorizontalHeaderLabels(["patch", "ΔE00 before", "ΔE00 after"])
        self.table.setMinimumHeight(220)
        self.table.setVisible(False)  # no empty rows before a fit
        self.delta_e = Label(value=NO_FIT)
        self.exposure_ms = [FloatSpinBox(label=f"{c} exposure (ms)", value=t, min=0.001, max=1e5, step=0.5)
                            for c, t in zip(DEFAULT_CHANNELS, exposure.exposure_ms)]
        self.reference = ComboBox(label="reference channel", choices=[STRONGEST, *DEFAULT_CHANNELS],
                                  value=exposure.reference_channel or STRONGEST,
                                  tooltip="the channel that keeps its exposure")
        self.balance_button = PushButton(text="3. Balance exposures (neutral row)")
        self.exposures = Label(value="")
        self.path = FileEdit(label="calibration file", mode="w", filter="*.json", value=self._default_path(),
                             tooltip="where 'Save' writes; default: calibration.json beside the chart image")
        self._auto_path = str(self.path.value)
        self.device = LineEdit(label="device", value="")
        self.save_button = PushButton(text="8. Save (updates the file)")
        self.progress = ProgressBar(min=0, max=100, value=0)
        self.status = Label(value="")
        self.error = Label(value="")
        self.error.native.setStyleSheet("color: #e05050")
        for label in (self.status, self.error, self.delta_e, self.exposures):
            label.native.setWordWrap(True)
        self.rig = RigSteps(self)  # crosstalk, flat field
        self.lights = LightSteps(self)  # chrome and matte sphere
        self.scale = ScaleSteps(self)  # ruler, checkerboard
        chart = QWidget()
        chart_layout = QVBoxLayout(chart)
        chart_layout.addWidget(Container(widgets=[self.image, self.black_level, self.margin, self.detect_button,
                                                  self.sample_button, self.method, self.white, self.exclude_saturated,
                                                  self.fit_button, self.delta_e]).native)
        chart_layout.addWidget(self.table)
        self.tabs = QTabWidget()
        self.tabs.addTab(chart, "chart · CCM")
        for title, widgets in (("exposure · crosstalk", [*self.exposure_ms, self.reference, self.balance_button,
                                                         self.exposures,
                                                         *self.rig.crosstalk_widgets]),
                               ("lights", self.lights.widgets), ("flat field", self.rig.flat_widgets),
                               ("scale", self.scale.widgets)):
            self.tabs.addTab(Container(widgets=widgets).native, title)
        from ._calibration_leds import LEDSteps  # near LEDs: its own layer choices and button state

        self.leds = LEDSteps(self)
        self.tabs.addTab(Container(widgets=self.leds.widgets).native, "LEDs")
        bottom = Container(widgets=[self.path, self.device, self.save_button, self.progress, self.status,
                                    self.error])
        layout = scrolled_layout(self)
        layout.addWidget(self.tabs)
        layout.addWidget(bottom.native)
        layout.addStretch(1)

        self.detect_button.changed.connect(self.detect)
        self.sample_button.changed.connect(self.sample)
        self.fit_button.changed.connect(self.fit)
        self.balance_button.changed.connect(self.balance)
        self.save_button.changed.connect(self.save)
        self.image.changed.connect(self._follow_inputs)
        for inp in (self.lights.chrome, self.lights.matte, self.rig.white):
            inp.file.changed.connect(self._follow_inputs)
        self._layer_events = (napari_viewer.layers.events.inserted, napari_viewer.layers.events.removed)
        for ev in self._layer_events:
            ev.connect(self._refresh)
        self.destroyed.connect(self._teardown)
        self._refresh()

    # ----------------------------------------------------------------------------- layers
    def _image_choices(self, _widget=None):
        return [(layer.name, layer) for layer in self.viewer.layers
                if type(layer).__name__ == "Image" and getattr(layer, "rgb", False)
                and not layer.name.endswith(CORRECTED_SUFFIX)]

    def _refresh(self, *_):
        self.image.reset_choices()
        self._follow_inputs()
        for part in (self.rig, self.lights, self.scale):
            part.reset_choices()
        if CORNERS_LAYER in self.viewer.layers:  # also a corners layer the user added: follow its edits
            pts = self.viewer.layers[CORNERS_LAYER]
            disconnect_quietly(pts.events.data, self._draw_patches)
            pts.events.data.connect(self._draw_patches)
        layers = [c for c in self.image.choices if c is not None]  # nullable: None is a choice too
        if self.image.value is None and layers:
            self.image.value = layers[0]
        self._update_enabled()

    def _default_path(self) -> Path:
        """calibration.json beside the chart image's file, else beside an acquisition file of a step, else here."""
        layers = [self.image.value] if getattr(self, "image", None) is not None else []
        for layer in layers:
            src = getattr(getattr(layer, "source", None), "path", None)
            if src:
                return Path(src).parent / CALIBRATION_NAME
        inputs = (self.lights.chrome, self.lights.matte, self.rig.white) if hasattr(self, "lights") else ()
        for inp in inputs:
            f = inp.file.value
            if f is not None and str(f) not in ("", ".") and Path(f).is_file():
                return Path(f).parent / CALIBRATION_NAME
        return Path.cwd() / CALIBRATION_NAME

    def _follow_inputs(self, *_):
        """Move the default file beside the inputs, unless the user typed a path of their own."""
        if str(self.path.value) == self._auto_path:
            self.path.value = self._default_path()
            self._auto_path = str(self.path.value)

    def _teardown(self, *_):
        for ev in self._layer_events:
            disconnect_quietly(ev, self._refresh)
        if CORNERS_LAYER in self.viewer.layers:
            disconnect_quietly(self.viewer.layers[CORNERS_LAYER].events.data, self._draw_patches)

    def _update_enabled(self):
        idle = self.worker is None
        have = self.image.value is not None
        for b in (self.detect_button, self.fit_button):
            b.enabled = idle and have
        self.sample_button.enabled = idle and have
        for b in (*self.rig.buttons, *self.lights.buttons, *self.scale.buttons):
            b.enabled = idle
        self.balance_button.enabled = idle and have and self.corners() is not None

    def corners(self):
        """(4, 2) corners (row, col) in the chart image's pixels from the "chart corners" layer, or None."""
        if CORNERS_LAYER not in self.viewer.layers or self.image.value is None:
            return None
        pts = self.viewer.layers[CORNERS_LAYER]
        return None if len(pts.data) != 4 else to_pixels(pts.data, pts, self.image.value)

    def set_corners(self, corners) -> None:
        """Show corners (row, col, image pixels) in the "chart corners" layer and redraw the patch overlay."""
        data = np.asarray(corners, dtype=np.float64)
        if CORNERS_LAYER in self.viewer.layers:
            self.viewer.layers[CORNERS_LAYER].data = data
        else:
            self._add_corners_layer(data)
        self._draw_patches()

    def _add_corners_layer(self, data):
        img = self.image.value
        return self.viewer.add_points(data, name=CORNERS_LAYER, scale=img.scale[-2:], translate=img.translate[-2:],
                                      units=img.units[-2:],
                                      size=max(img.data.shape[:2]) / 40, face_color="yellow")

    def _draw_patches(self, *_):
        corners = self.corners()
        if corners is None:
            return
        try:
            polys = patch_polygons(corners)
        except ValueError as exc:
            self._show_error(str(exc))
            return
        img = self.image.value
        if PATCHES_LAYER in self.viewer.layers:
            self.viewer.layers[PATCHES_LAYER].data = list(polys)
        else:
            self.viewer.add_shapes(list(polys), shape_type="polygon", name=PATCHES_LAYER, scale=img.scale[-2:],
                                   units=img.units[-2:], translate=img.translate[-2:], edge_color="cyan",
                                   face_color="transparent",
                                   edge_width=max(img.data.shape[:2]) / 300)
        self._update_enabled()

    # ----------------------------------------------------------------------------- steps
    def store(self, result, label, status: str) -> None:
        """Keep a step's :class:`~napari_skinps.calibration.workflow.StepResult`; show its summary and warnings."""
        self.calibration = result.calibration
        label.value = result.summary + "".join(f"\nwarning: {w}" for w in result.warnings)
        self.status.value = status
        self.error.value = ""

    def _raw(self):
        return np.asarray(self.image.value.data)

    def _chart_settings(self) -> ChartSettings:
        return ChartSettings(corners=self.corners(), margin=self.margin.value, black_level=self.black_level.value,
                             method=self.method.value, white_preservation=self.white.value,
                             exclude_saturated=self.exclude_saturated.value)

    def detect(self, *_):
        """Step 1: find the chart (colour-checker-detection) and show its corners and patches."""
        from napari.qt.threading import create_worker

        rgb = linear_rgb(self._raw(), self.black_level.value)[0]
        self._start(create_worker(detect_job, rgb, _ignore_errors=True), self._on_detected, "detecting…")

    def sample(self, *_):
        """Step 1 by hand: patch statistics inside the 4 points of the corners layer (created empty if missing)."""
        if self.image.value is None:
            self._show_error("choose the chart image layer")
            return
        if CORNERS_LAYER not in self.viewer.layers:
            pts = self._add_corners_layer(np.empty((0, 2)))
            pts.mode = "add"
            self.viewer.layers.selection.active = pts
            self.status.value = ("click the chart's 4 outer patch-grid corners: dark skin's first, then clockwise; "
                                 "then press 'Sample patches' again")
            return
        n = len(self.viewer.layers[CORNERS_LAYER].data)
        if n != 4:
            self._show_error(f"'{CORNERS_LAYER}' has {n} points; it needs exactly the chart's 4 corners")
            return
        self._draw_patches()
        try:
            rgb, sat = linear_rgb(self._raw(), self.black_level.value, name=self.image.value.name)
            stats = patch_statistics(rgb, self.corners(), margin=self.margin.value, saturation_level=sat)
        except ValueError as exc:
            self._show_error(str(exc))
            return
        sat = [PATCH_NAMES[i] for i in np.flatnonzero(stats.saturated)]
        self.error.value = ""
        self.status.value = (f"{len(stats.values)} patches sampled ({stats.n_pixels} px each)"
                             + (f"; saturated: {', '.join(sat)}" if sat else "") + "; now fit the correction")

    def _on_detected(self, corners):
        self.set_corners(corners)
        self.status.value = "chart found: check the patch overlay; drag the corners if it is off"

    def fit(self, *_):
        """Step 2: CCM from the patches inside the current corners (detected first if there are none)."""
        from napari.qt.threading import create_worker

        worker = create_worker(chart_job, self._raw(), self._chart_settings(), self.calibration,
                               self.image.value.name, _ignore_errors=True)
        self._start(worker, self._on_fitted, "fitting the colour correction…")

    def _on_fitted(self, result):
        res, corrected = result
        self.chart = res.result
        if self.corners() is None:
            self.set_corners(self.chart.corners)
        for i, (name, before, after) in enumerate(self.chart.delta_e_table()):
            for j, text in enumerate((name, f"{before:.2f}", f"{after:.2f}")):
                self.table.setItem(i, j, QTableWidgetItem(text))
        self.table.resizeColumnsToContents()
        self.table.setVisible(True)
        img = self.image.value
        # the corrected image stays linear (as the chart image) and is displayed like it: same contrast and gamma
        display = {"contrast_limits": tuple(img.contrast_limits), "gamma": img.gamma}
        kwargs = {"name": img.name + CORRECTED_SUFFIX, "rgb": True, "scale": tuple(img.scale),
                  "translate": tuple(img.translate), **display}
        add_or_update_layers(self.viewer, [(corrected, kwargs, "image")], restyle=tuple(display))
        self.store(res, self.delta_e, "colour correction fitted")

    def balance(self, *_):
        """Step 3: exposure times that make R, G, B equal on the neutral row (chart under each LED colour)."""
        ref = self.reference.value
        settings = ExposureSettings(exposure_ms=tuple(w.value for w in self.exposure_ms), corners=self.corners(),
                                    margin=self.margin.value, black_level=self.black_level.value,
                                    reference_channel=None if ref == STRONGEST else ref)
        try:
            res = run_exposure(self._raw(), settings, self.calibration, name=self.image.value.name)
        except ValueError as exc:
            self._show_error(str(exc))
            return
        self.store(res, self.exposures, "exposures balanced")

    def save(self, *_):
        """Last step: merge the steps done here into the calibration file (created if missing) and write it."""
        path = Path(self.path.value)
        try:
            merged = save_calibration(self.calibration, path, device=self.device.value)
        except (OSError, ValueError) as exc:
            self._show_error(str(exc))
            return
        self.calibration = merged
        self.status.value = f"saved {path.name}: {', '.join(merged.steps)}"
        self.error.value = ""
