""""Interreflection correction" dock: thin shell over :func:`napari_skinps.interreflection.workflow.run_correction`.

The input is a reconstruction result with red, green and blue: one the Reconstruction dock made (its normals
layers carry it, layer metadata ``RECONSTRUCTION_KEY``) or a ``skinps reconstruct`` output folder. The chosen
method runs in a thread worker (:func:`._interreflection_jobs.correction_job`, Qt-free); it adds ``height
corrected (<method>)``, ``difference <method> (corrected − red)`` and ``profile line (<method>)`` layers (one set
per method, so methods can be compared) with the pixel size as scale, plots the before/after profile along that
line, across the wrinkle the correction deepened most, and states the change in mm² and µm
(:func:`._interreflection_jobs.change_summary`). The segmentation method's *wrinkles* are named: "automatic"
(segment the red height) or a labels layer, by default the last one painted by hand, else the newest wrinkle
labels layer (:meth:`InterreflectionWidget.default_labels`). For the segmentation method, *Calibrate w*
chooses the weight that best matches a reference height layer (another device's, on its own grid: registered
first), see :mod:`napari_skinps.interreflection.weight_calibration`. *Save…* writes the output folder ``skinps
correct`` writes. Choices come from the registries, defaults from the settings records.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from magicgui.widgets import CheckBox, ComboBox, Container, FloatSpinBox, Label, ProgressBar, PushButton

from weakref import WeakSet

from .._napari.layers import KIND_KEY, RECONSTRUCTION_KEY
from ..errors import SkinpsError
from ..interreflection.correction import CORRECTION_METHODS, SegmentationParams
from ..interreflection.gradient_spread import OPTIMISED_CG_ITERATIONS, SPREAD_PATHS, GradientSpreadParams
from ..interreflection.workflow import CorrectionSettings, WeightReference, assumption_warning
from ..reconstruction.pipeline import INTEGRATOR_CHOICES
from ._coords import pixel_size_of
from ._interreflection_jobs import CHANGE_THRESHOLD_UM, calibration_job, change_summary, correction_job
from ._layer_update import OWNER_KEY, add_or_update_layers
from ._plot_base import PlotDock
from ._worker import WorkerDockMixin, disconnect_quietly

__all__ = ["InterreflectionWidget"]

_SPREAD, _SEG = GradientSpreadParams(), SegmentationParams()
#: The *wrinkles* choice that segments the red height automatically (the other choices are labels layers).
AUTOMATIC = "automatic"


def _reconstructions(viewer) -> list[tuple[str, object, object]]:
    """``(label, reconstruction, a normals layer of it)`` for each reconstruction the viewer's normals layers
    carry (once each; labelled by the acquisition owning the layers)."""
    seen, out = set(), []
    for ly in viewer.layers:
        rec = ly.metadata.get(RECONSTRUCTION_KEY) if ly.metadata.get(KIND_KEY) == "normals" else None
        if rec is not None and id(rec) not in seen:
            seen.add(id(rec))
            out.append((ly.metadata.get(OWNER_KEY) or "reconstruction", rec, ly))
    labels = [label for label, _, _ in out]
    return [(f"{label} ({i + 1})" if labels.count(label) > 1 else label, rec, ly)
            for i, (label, rec, ly) in enumerate(out)]


class InterreflectionWidget(WorkerDockMixin, PlotDock):
    """Dock: interreflection correction of a red/green/blue reconstruction."""

    def __init__(self, napari_viewer):
        super().__init__(napari_viewer, figsize=(4.0, 2.6))
        self.run_result = None      #: the last :class:`~napari_skinps.interreflection.workflow.CorrectionRun`
        self.profile = None         #: the last before/after HeightProfile
        self.calibration = None     #: the last WeightCalibration
        self._folders: list[Path] = []  # reconstruction folders opened here
        self._owner = None              # the acquisition (layer owner) of the running correction
        self._painted = WeakSet()       # labels layers painted by hand since they were added
        self._watched = WeakSet()       # labels layers whose paint event is connected
        self._labels_chosen = False     # the user picked the wrinkles; keep their choice
        self._labels_used = ""          # what the running correction's wrinkles are (for the summary)
        self.source = ComboBox(label="reconstruction", choices=self._source_choices, nullable=True,
                               tooltip="a red/green/blue reconstruction: from the Reconstruction dock or a folder")
        self.open_button = PushButton(text="Open reconstruction folder…")
        self.method = ComboBox(label="method", choices=sorted(CORRECTION_METHODS), value=CorrectionSettings().method)
        self.integrator = ComboBox(label="integrator", choices=INTEGRATOR_CHOICES,
                                   value=CorrectionSettings().integrator,
                                   tooltip="auto: masked least squares (lsq) on a partial mask, else dct")
        self.path = ComboBox(label="path", choices=SPREAD_PATHS, value=_SPREAD.path,
                             tooltip="search curve in gradient space (thesis Fig. 4.13)")
        self.t0 = FloatSpinBox(label="t0 (0 red, 1 green)", value=_SPREAD.t0, min=0.0, max=2.0, step=0.1)
        self.t_max = FloatSpinBox(label="t max", value=_SPREAD.t_bounds[1], min=0.0, max=2.0, step=0.1)
        self.closeness = FloatSpinBox(label="closeness λ", value=_SPREAD.closeness, min=0.01, max=100.0, step=0.1)
        self.smooth = FloatSpinBox(label="smoothness (mm)", value=_SPREAD.smoothness_mm, min=0.0, max=5.0,
                                   step=0.05)
        self.cutoff = FloatSpinBox(label="spread cutoff λc (mm)", value=_SPREAD.spread_cutoff_mm, min=0.1,
                                   max=50.0, step=0.5)
        self.optimise = CheckBox(text="optimise t (integrability term, slower)", value=_SPREAD.cg_maxiter > 0,
                                 tooltip=f"off: t = t0 everywhere (default); on: {OPTIMISED_CG_ITERATIONS} CG "
                                         "iterations of the curl energy")
        self.labels = ComboBox(label="wrinkles", choices=self._labels_choices,
                               tooltip="where the segmentation method corrects: 'automatic' segments the red "
                                       "height; a labels layer (non-zero = wrinkle) uses your pixels. Default: "
                                       "the labels layer you painted last, else the newest wrinkle labels")
        self.growth = FloatSpinBox(label="mask growth γ", value=_SEG.mask_growth, min=0.0, max=5.0, step=0.25,
                                   tooltip="grow each wrinkle by γ × its half-width (0 = segmented pixels only)")
        self.weight = FloatSpinBox(label="weight w (green/blue)", value=_SEG.weight, min=0.0, max=1.0, step=0.05,
                                   tooltip="T = (1 − w)·red + w·(green + blue)/2; the thesis uses w = 0.5")
        self.reference = ComboBox(label="reference height", choices=self._image_choices, nullable=True,
                                  tooltip="a height layer of the same skin from a reference device (mm, its "
                                          "pixel size as scale) to calibrate w on")
        self.calibrate_button = PushButton(text="Calibrate w against the reference")
        self.run_button = PushButton(text="Run correction")
        self.save_button = PushButton(text="Save…", tooltip="write the output folder of `skinps correct`")
        self.progress = ProgressBar(min=0, max=100, value=0, tooltip="busy while the worker runs")
        self.status = Label(value="")
        self.error = Label(value="")
        self.error.native.setStyleSheet("color: #e05050")
        for label in (self.status, self.error):
            label.native.setWordWrap(True)
        self._spread = [self.path, self.t0, self.t_max, self.optimise, self.closeness, self.smooth, self.cutoff]
        self._seg = [self.labels, self.growth, self.weight, self.reference, self.calibrate_button]
        form = Container(widgets=[self.source, self.open_button, self.method, self.integrator, *self._spread,
                                  *self._seg, Container(widgets=[self.run_button, self.save_button],
                                                        layout="horizontal", labels=False),
                                  self.progress, self.status, self.error])
        self.plot_layout.insertWidget(0, form.native)
        self.method.changed.connect(self._on_method)
        self.open_button.changed.connect(self._open_folder)
        self.run_button.changed.connect(self.run)
        self.save_button.changed.connect(self.save)
        self.calibrate_button.changed.connect(self.calibrate)
        self.labels.changed.connect(self._on_labels_chosen)
        for ev in (napari_viewer.layers.events.inserted, napari_viewer.layers.events.removed):
            ev.connect(self._refresh)
        self._refresh()
        self._on_method()
        self.redraw()

    # ------------------------------------------------------------------ inputs
    def _source_choices(self, _w=None):
        return [(label, rec) for label, rec, _ in _reconstructions(self.viewer)] + \
               [(f"folder {p.name}", p) for p in self._folders]

    def _labels_layers(self):
        from napari.layers import Labels

        # an acquisition's mask is a Labels layer too, but no wrinkle
        return [ly for ly in self.viewer.layers if isinstance(ly, Labels) and ly.metadata.get(KIND_KEY) != "mask"]

    def _labels_choices(self, _w=None):
        return [("automatic (segment the red height)", AUTOMATIC)] + [(ly.name, ly) for ly in self._labels_layers()]

    def default_labels(self):
        """The wrinkles used unless the user picks: the labels layer painted last, else the newest labels
        layer, else automatic segmentation."""
        layers = self._labels_layers()
        painted = [ly for ly in layers if ly in self._painted]
        return (painted or layers or [AUTOMATIC])[-1]

    def _on_labels_chosen(self, *_):
        if not getattr(self, "_setting_labels", False):
            self._labels_chosen = True

    def _watch_paint(self, layers):
        for ly in layers:
            if ly not in self._watched:
                self._watched.add(ly)
                ly.events.paint.connect(self._on_paint)  # (a bound method: napari keeps a weak reference)

    def _on_paint(self, event):
        layer = event.source
        self._painted.add(layer)
        if not self._labels_chosen:
            self._set_labels(layer)

    def _set_labels(self, value):
        self._setting_labels = True
        try:
            self.labels.value = value
        finally:
            self._setting_labels = False

    def _image_choices(self, _w=None):
        from napari.layers import Image

        return [(ly.name, ly) for ly in self.viewer.layers if isinstance(ly, Image) and ly.ndim == 2
                and not ly.rgb]

    def _refresh(self, *_):
        chosen = self.source.value
        for combo in (self.source, self.reference):
            combo.reset_choices()
        labels_before = self.labels.value
        self._setting_labels = True
        try:
            self.labels.reset_choices()
        finally:
            self._setting_labels = False
        layers = self._labels_layers()
        self._watch_paint(layers)
        if self._labels_chosen and not isinstance(labels_before, str) and not any(ly is labels_before for ly in layers):
            self._labels_chosen = False  # the picked layer is gone
        if not self._labels_chosen:
            self._set_labels(self.default_labels())
        values = [v for _, v in self._source_choices()]
        if values and not any(v is chosen for v in values):
            self.source.value = values[-1]  # the newest reconstruction
        self._update_enabled()

    def _on_method(self, *_):
        # the boxes of the two methods that have them; the other methods run with their defaults
        for widgets, method in ((self._spread, "gradient_spread"), (self._seg, "segmentation")):
            for w in widgets:
                w.visible = self.method.value == method

    def _update_enabled(self):
        idle = self.worker is None
        self.run_button.enabled = self.calibrate_button.enabled = idle
        self.open_button.enabled = idle
        self.save_button.enabled = idle and self.run_result is not None

    def _open_folder(self, *_):
        from qtpy.QtWidgets import QFileDialog

        path = QFileDialog.getExistingDirectory(self, "Open a skinps reconstruct output folder")
        if path:
            self.add_folder(path)

    def add_folder(self, path) -> None:
        """Offer a ``skinps reconstruct`` output folder as the input (and choose it)."""
        path = Path(path)
        if path not in self._folders:
            self._folders.append(path)
        self.source.reset_choices()
        self.source.value = path

    def params(self) -> dict | None:
        """The chosen method's parameters from the boxes (None: a method without boxes, its defaults)."""
        if self.method.value == "segmentation":
            return {"mask_growth": self.growth.value, "weight": self.weight.value}
        if self.method.value != "gradient_spread":
            return None
        return {"path": self.path.value, "t0": self.t0.value, "t_bounds": (_SPREAD.t_bounds[0], self.t_max.value),
                "closeness": self.closeness.value, "smoothness_mm": self.smooth.value,
                "spread_cutoff_mm": self.cutoff.value,
                "cg_maxiter": OPTIMISED_CG_ITERATIONS if self.optimise.value else 0}

    def settings(self, params=None) -> CorrectionSettings:
        return CorrectionSettings(method=self.method.value, integrator=self.integrator.value,
                                  params=self.params() if params is None else params)

    def _inputs(self):
        """``(reconstruction or folder, labels)``, or None (the error label says why)."""
        src = self.source.value
        if src is None:
            self._show_error("no red/green/blue reconstruction: reconstruct red, green and blue in the "
                             "Reconstruction dock, or open a skinps reconstruct output folder")
            return None
        chosen = self.labels.value if self.method.value == "segmentation" else None
        automatic = chosen is None or isinstance(chosen, str)  # (the AUTOMATIC choice)
        self._labels_used = "automatic segmentation of the red height" if automatic \
            else f"labels {chosen.name!r}" + (" (painted by hand)" if chosen in self._painted else "")
        labels = None if automatic else np.asarray(chosen.data)
        return src, labels

    # ------------------------------------------------------------------ run
    def run(self, *_):
        from napari.qt.threading import create_worker

        inputs = self._inputs()
        if inputs is None:
            return
        src, labels = inputs
        self._owner = next((ly.metadata.get(OWNER_KEY) for _, rec, ly in _reconstructions(self.viewer)
                            if rec is src), None)
        worker = create_worker(correction_job, src, self.settings(), labels, _ignore_errors=True)
        self._start(worker, self._on_done, f"running {self.method.value}…")

    def calibrate(self, *_):
        """Choose the segmentation weight w against the reference height layer (sets the weight box)."""
        from napari.qt.threading import create_worker

        inputs = self._inputs()
        if inputs is None:
            return
        ref = self.reference.value
        if ref is None:
            self._show_error("choose a reference height layer (mm, with its pixel size as scale) to calibrate w")
            return
        try:
            rps = pixel_size_of(ref)
        except ValueError as exc:
            self._show_error(str(exc))
            return
        if rps is None:
            self._show_error(f"the reference layer {ref.name!r} has no pixel size in mm (set its scale)")
            return
        src, labels = inputs
        # a reference layer placed differently from the normals (shifted, rotated, sheared) is not on their grid
        # even with the same shape and pixel size: register it
        shown = next((ly for _, rec, ly in _reconstructions(self.viewer) if rec is src), None)
        same = shown is None or (np.allclose(ref.translate[-2:], shown.translate[-2:])
                                 and np.allclose(ref.rotate, shown.rotate)
                                 and np.allclose(ref.affine.affine_matrix, shown.affine.affine_matrix))
        reference = WeightReference(height_mm=np.asarray(ref.data, dtype=np.float32), pixel_size_mm=rps,
                                    register=None if same else True, source=ref.name)
        settings = self.settings(params={"mask_growth": self.growth.value})
        worker = create_worker(calibration_job, src, reference, settings, labels, _ignore_errors=True)
        self._start(worker, self._on_calibrated, "calibrating w against the reference…")

    def save(self, *_, folder=None):
        """Write the last correction as ``skinps correct`` does (a new or empty folder)."""
        from napari.qt.threading import create_worker

        from ..interreflection.workflow import write_correction

        if self.run_result is None:
            self._show_error("run the correction first")
            return
        if folder is None:
            from qtpy.QtWidgets import QFileDialog

            folder = QFileDialog.getExistingDirectory(self, "Save the correction into a new or empty folder")
            if not folder:
                return
        worker = create_worker(write_correction, self.run_result, folder, _ignore_errors=True)
        self._start(worker, lambda out: setattr(self.status, "value", f"saved to {out}"), f"saving to {folder}…")

    def _on_calibrated(self, out):
        cal, reg = out
        self.calibration = cal
        self.weight.value = cal.weight
        how = "same grid" if reg is None else f"registered, rotation {reg.rotation_deg:.2f}°, ICP RMS " \
                                               f"{1e3 * reg.rms_mm:.1f} µm"
        self.status.value = (f"w = {cal.weight:.2f} ({how}): wrinkle RMS error {1e3 * cal.rms_at(cal.weight):.1f} µm "
                             f"(w = 0.5: {1e3 * cal.rms_at(0.5):.1f} µm, red: {1e3 * cal.rms_at(0.0):.1f} µm); "
                             "click Run correction to apply it")

    def _on_done(self, out):
        run, prof, layer_data = out
        self.run_result, self.profile = run, prof
        add_or_update_layers(self.viewer, layer_data, owner=self._owner)
        res = run.result
        warning = assumption_warning(run)
        method = res.params["method"]
        wrinkles = f"; wrinkles: {self._labels_used}" if method == "segmentation" else ""
        self.status.value = (f"{method}: {change_summary(run, CHANGE_THRESHOLD_UM).text()}{wrinkles}; the plot "
                             f"follows the yellow line 'profile line ({method})' across the most corrected "
                             "wrinkle" + "".join(f"; note: {n}" for n in run.notes))
        if warning:
            self._show_error(f"warning: {warning}")
        self.redraw()

    def _on_error(self, exc: Exception) -> None:
        if isinstance(exc, SkinpsError):  # a refusal: its message, without the class name
            self._show_error(str(exc))
            self.status.value = "failed"
        else:
            super()._on_error(exc)

    @property
    def result(self):
        """The last :class:`~napari_skinps.interreflection.correction.CorrectionResult` (None before a run)."""
        return None if self.run_result is None else self.run_result.result

    # ------------------------------------------------------------------ plot
    def draw_plot(self):
        ax = self.axes
        if self.profile is not None:
            x = self.profile.distance_mm
            for key, label, colour in (("red", "red (before)", "#d62728"), ("corrected", "corrected (after)",
                                                                             "#1f77b4")):
                ax.plot(x, 1e3 * self.profile.heights_mm[key], "-", label=label, color=colour)
            ax.legend(fontsize=8)
        ax.set_xlabel("distance across the wrinkle (mm)")
        ax.set_ylabel("height (µm)")

    def closeEvent(self, event):  # noqa: N802 (Qt API)
        for ev in (self.viewer.layers.events.inserted, self.viewer.layers.events.removed):
            disconnect_quietly(ev, self._refresh)
        for ly in list(self._watched):
            disconnect_quietly(ly.events.paint, self._on_paint)
        super().closeEvent(event)
