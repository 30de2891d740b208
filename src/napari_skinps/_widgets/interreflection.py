""""Interreflection correction" dock: thin shell over :func:`napari_skinps.interreflection.correction.correct_interreflection`.

Takes the red, green and blue normals layers of a reconstruction (the Reconstruction dock's ``normals <ch>``
layers), runs the chosen method in a thread worker, adds ``height corrected (<method>)`` and
``difference (corrected − red)`` layers with the pixel size as scale, and plots a before/after profile across
the wrinkle the correction deepened most. For the segmentation method, *Calibrate w* chooses the weight that
best matches a reference height layer (another device's, on its own grid: registered first), see
:mod:`napari_skinps.interreflection.weight_calibration`.
"""

from __future__ import annotations

import numpy as np
from magicgui.widgets import CheckBox, ComboBox, Container, FloatSpinBox, Label, ProgressBar, PushButton
from napari.qt.threading import create_worker

from ..reconstruction.integration import INTEGRATORS
from ..interreflection.correction import (REQUIRED_CHANNELS, correct_interreflection, gradients_from_normals,
                               profile_line_across_wrinkle)
from ..interreflection.weight_calibration import calibrate_weight_to_reference
from .._napari.layers import CHANNEL_KEY, HEIGHT_COLORMAP, KIND_KEY, rgb_to_normals
from ..roughness.profiles import sample_profile
from ._coords import pixel_size_of
from ._layer_update import OWNER_KEY
from ._plot_base import PlotDock

__all__ = ["InterreflectionWidget"]


def _normals_layers(viewer) -> dict:
    """``{channel: layer}`` of red, green and blue normals layers of ONE acquisition (layer metadata
    ``OWNER_KEY``): the last acquisition in the layer list that has all three, else the one with the most."""
    by_owner: dict = {}
    for ly in viewer.layers:
        if ly.metadata.get(KIND_KEY) == "normals" and ly.metadata.get(CHANNEL_KEY) in REQUIRED_CHANNELS:
            by_owner.setdefault(ly.metadata.get(OWNER_KEY), {})[ly.metadata.get(CHANNEL_KEY)] = ly
    if not by_owner:
        return {}
    complete = [layers for layers in by_owner.values() if len(layers) == len(REQUIRED_CHANNELS)]
    return complete[-1] if complete else max(by_owner.values(), key=len)


def _gradients(normals_rgb: dict):
    decoded = {c: rgb_to_normals(v) for c, v in normals_rgb.items()}  # exact: the layers are float32
    normals = {c: n for c, (n, _) in decoded.items()}
    mask = np.logical_and.reduce([m for _, m in decoded.values()])
    return gradients_from_normals(normals, mask=mask), mask


def _calibrate(normals_rgb: dict, pixel_size_mm, reference, reference_pixel_size_mm, integrator, labels, params,
               register):
    """Worker body (no Qt): the segmentation weight against a reference height layer."""
    g, mask = _gradients(normals_rgb)
    return calibrate_weight_to_reference(g, reference, pixel_size_mm=pixel_size_mm,
                                         reference_pixel_size_mm=reference_pixel_size_mm, mask=mask, labels=labels,
                                         params=params, integrator=integrator, register=register)


def _run(normals_rgb: dict, pixel_size_mm, method, integrator, labels, params):
    """Worker body (no Qt): normals layers' RGB ``(n + 1)/2`` → gradients → correction → profile line."""
    g, mask = _gradients(normals_rgb)
    res = correct_interreflection(g, method=method, pixel_size_mm=pixel_size_mm, integrator=integrator,
                                  mask=mask, labels=labels, params=params)
    line = profile_line_across_wrinkle(res.difference_mm, res.diagnostics["height_red_mm"],
                                       pixel_size_mm=pixel_size_mm)
    red = res.diagnostics["height_red_mm"]  # after = red + the difference layer (0 where nothing changed)
    prof = sample_profile({"red": red, "corrected": red + res.difference_mm}, line, pixel_size_mm=pixel_size_mm)
    return res, line, prof


class InterreflectionWidget(PlotDock):
    """Dock: interreflection correction of the red/green/blue reconstruction shown in the viewer."""

    def __init__(self, napari_viewer):
        super().__init__(napari_viewer, figsize=(4.0, 2.6))
        self.result = None          #: the last :class:`~napari_skinps.interreflection.correction.CorrectionResult`
        self.profile = None         #: the last before/after HeightProfile
        self.calibration = None     #: the last WeightCalibration
        self.worker = None
        self.method = ComboBox(label="method", choices=["gradient_spread", "segmentation"],
                               value="gradient_spread")
        self.integrator = ComboBox(label="integrator", choices=sorted(INTEGRATORS), value="dct")
        self.path = ComboBox(label="path", choices=["linear", "quadratic"], value="linear",
                             tooltip="search curve in gradient space (thesis Fig. 4.13)")
        self.t0 = FloatSpinBox(label="t0 (0 red, 1 green)", value=1.0, min=0.0, max=2.0, step=0.1)
        self.t_max = FloatSpinBox(label="t max", value=1.0, min=0.0, max=2.0, step=0.1)
        self.closeness = FloatSpinBox(label="closeness λ", value=1.0, min=0.01, max=100.0, step=0.1)
        self.smooth = FloatSpinBox(label="smoothness (mm)", value=0.1, min=0.0, max=5.0, step=0.05)
        self.cutoff = FloatSpinBox(label="spread cutoff λc (mm)", value=5.0, min=0.1, max=50.0, step=0.5)
        self.optimise = CheckBox(text="optimise t (integrability term, slower)", value=False,
                                 tooltip="off: t = t0 everywhere (default); on: 4 CG iterations of the curl energy")
        self.labels = ComboBox(label="wrinkle labels", choices=self._labels_choices, nullable=True,
                               tooltip="labels layer (non-zero = wrinkle); empty: automatic segmentation")
        self.growth = FloatSpinBox(label="mask growth γ", value=1.0, min=0.0, max=5.0, step=0.25,
                                   tooltip="grow each wrinkle by γ × its half-width (0 = segmented pixels only)")
        self.weight = FloatSpinBox(label="weight w (green/blue)", value=0.5, min=0.0, max=1.0, step=0.05,
                                   tooltip="T = (1 − w)·red + w·(green + blue)/2; the thesis uses w = 0.5")
        self.reference = ComboBox(label="reference height", choices=self._image_choices, nullable=True,
                                  tooltip="a height layer of the same skin from a reference device (mm, its "
                                          "pixel size as scale) to calibrate w on")
        self.calibrate_button = PushButton(text="Calibrate w against the reference")
        self.run_button = PushButton(text="Run correction")
        self.progress = ProgressBar(min=0, max=1, value=0, tooltip="busy while the worker runs")
        self.status = Label(value="")
        self.status.native.setWordWrap(True)
        self._spread = [self.path, self.t0, self.t_max, self.optimise, self.closeness, self.smooth, self.cutoff]
        self._seg = [self.labels, self.growth, self.weight, self.reference, self.calibrate_button]
        form = Container(widgets=[self.method, self.integrator, *self._spread, *self._seg, self.run_button,
                                  self.progress, self.status])
        self.plot_layout.insertWidget(0, form.native)
        self.method.changed.connect(self._on_method)
        self.run_button.changed.connect(self.run)
        self.calibrate_button.changed.connect(self.calibrate)
        for ev in (napari_viewer.layers.events.inserted, napari_viewer.layers.events.removed):
            ev.connect(self._refresh)
        self._on_method()
        self.redraw()

    # ------------------------------------------------------------------ inputs
    def _labels_choices(self, _w=None):
        from napari.layers import Labels

        return [(ly.name, ly) for ly in self.viewer.layers if isinstance(ly, Labels)]

    def _image_choices(self, _w=None):
        from napari.layers import Image

        return [(ly.name, ly) for ly in self.viewer.layers if isinstance(ly, Image) and ly.ndim == 2
                and not ly.rgb]

    def _refresh(self, *_):
        self.labels.reset_choices()
        self.reference.reset_choices()

    def _on_method(self, *_):
        spread = self.method.value == "gradient_spread"
        for w in self._spread:
            w.visible = spread
        for w in self._seg:
            w.visible = not spread

    def params(self) -> dict:
        if self.method.value == "segmentation":
            return {"mask_growth": self.growth.value, "weight": self.weight.value}
        return {"path": self.path.value, "t0": self.t0.value, "t_bounds": (0.0, self.t_max.value),
                "closeness": self.closeness.value, "smoothness_mm": self.smooth.value,
                "spread_cutoff_mm": self.cutoff.value, "cg_maxiter": 4 if self.optimise.value else 0}

    # ------------------------------------------------------------------ run
    def _inputs(self):
        """``(normals data {channel: rgb}, pixel size mm, labels)`` or None (the status says why)."""
        layers = _normals_layers(self.viewer)
        missing = [c for c in REQUIRED_CHANNELS if c not in layers]
        if missing:
            self.status.value = (f"the corrections need red, green and blue normals; missing {', '.join(missing)} "
                                 "(reconstruct red, green and blue first)")
            return None
        try:  # the layers' scale, checked against their metadata; all three must agree
            sizes = {pixel_size_of(layers[c]) for c in REQUIRED_CHANNELS}
        except ValueError as exc:
            self.status.value = str(exc)
            return None
        if len(sizes) != 1 or None in sizes:
            self.status.value = ("the red, green and blue normals layers need one pixel size in mm (their scale); "
                                 f"got {sorted(sizes, key=str)}")
            return None
        labels = self.labels.value.data if (self.labels.value is not None and
                                            self.method.value == "segmentation") else None
        return {c: layers[c].data for c in REQUIRED_CHANNELS}, sizes.pop(), labels

    def _start(self, func, *args, done, text):
        self.status.value = text
        self.run_button.enabled = self.calibrate_button.enabled = False
        self.progress.max, self.progress.value = 0, 0          # indeterminate ("busy") while running
        self.worker = create_worker(func, *args)
        self.worker.returned.connect(done)
        self.worker.errored.connect(self._on_error)
        self.worker.finished.connect(self._on_finished)
        self.worker.start()

    def run(self, *_):
        inputs = self._inputs()
        if inputs is None:
            return
        normals, ps, labels = inputs
        self._start(_run, normals, ps, self.method.value, self.integrator.value, labels, self.params(),
                    done=self._on_done, text=f"running {self.method.value}…")

    def calibrate(self, *_):
        """Choose the segmentation weight w against the reference height layer (sets the weight box)."""
        inputs = self._inputs()
        if inputs is None:
            return
        ref = self.reference.value
        if ref is None:
            self.status.value = "choose a reference height layer (mm, with its pixel size as scale) to calibrate w"
            return
        try:
            rps = pixel_size_of(ref)
        except ValueError as exc:
            self.status.value = str(exc)
            return
        if rps is None:
            self.status.value = f"the reference layer {ref.name!r} has no pixel size in mm (set its scale)"
            return
        normals, ps, labels = inputs
        # a reference layer placed differently from the normals (shifted, rotated, sheared) is not on their grid
        # even with the same shape and pixel size: register it
        red = _normals_layers(self.viewer)["red"]
        same = (np.allclose(ref.translate[-2:], red.translate[-2:]) and np.allclose(ref.rotate, red.rotate)
                and np.allclose(ref.affine.affine_matrix, red.affine.affine_matrix))
        register = None if same else True
        self._start(_calibrate, normals, ps, np.asarray(ref.data, dtype=np.float32), rps, self.integrator.value,
                    labels, {"mask_growth": self.growth.value}, register, done=self._on_calibrated,
                    text="calibrating w against the reference…")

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
        res, line, prof = out
        self.result, self.profile = res, prof
        ps = res.params["pixel_size_mm"]
        scale = (ps, ps)
        meta = {KIND_KEY: "height", CHANNEL_KEY: "corrected", "unit": "mm", "pixel_size_mm": ps,
                "correction": res.params}
        self._set_layer(f"height corrected ({res.params['method']})", res.height_mm, scale, meta,
                        colormap=HEIGHT_COLORMAP)
        d = res.difference_mm
        lim = float(np.nanpercentile(np.abs(d), 99.5)) or 1e-6
        self._set_layer("difference (corrected − red)", d, scale,
                        {KIND_KEY: "height_difference", "unit": "mm", "pixel_size_mm": ps},
                        colormap="RdBu", contrast_limits=(-lim, lim))
        self.status.value = (f"{res.params['method']}: {int(res.wrinkle_mask.sum())} px changed, deepest change "
                             f"{1e3 * float(np.nanmin(d)):.1f} µm; profile across the most corrected wrinkle")
        self.redraw()

    def _set_layer(self, name, data, scale, metadata, **kwargs):
        if name in self.viewer.layers:
            layer = self.viewer.layers[name]
            layer.data, layer.scale, layer.metadata = data, scale, metadata
            if "contrast_limits" in kwargs:
                layer.contrast_limits = kwargs["contrast_limits"]
        else:
            self.viewer.add_image(data, name=name, scale=scale, metadata=metadata, **kwargs)

    def _on_error(self, exc):
        self.status.value = f"failed: {exc}"

    def _on_finished(self):
        self.worker = None
        self.run_button.enabled = self.calibrate_button.enabled = True
        self.progress.max, self.progress.value = 1, 1

    # ------------------------------------------------------------------ plot
    def draw_plot(self):
        ax = self.axes
        if self.profile is not None:
            x = self.profile.distance_mm
            for key, style in (("red", "-"), ("corrected", "-")):
                ax.plot(x, 1e3 * self.profile.heights_mm[key], style, label="red (before)" if key == "red"
                        else "corrected (after)", color="#d62728" if key == "red" else "#1f77b4")
            ax.legend(fontsize=8)
        ax.set_xlabel("distance across the wrinkle (mm)")
        ax.set_ylabel("height (µm)")

    def closeEvent(self, event):  # noqa: N802 (Qt API)
        for ev in (self.viewer.layers.events.inserted, self.viewer.layers.events.removed):
            ev.disconnect(self._refresh)
        super().closeEvent(event)
