""""Pigmentation" dock: a thin shell over :func:`napari_skinps.pigmentation.workflow.run_pigmentation` (what
``skinps pigmentation`` runs).

The input is a red/green/blue reconstruction shown in the viewer (the Reconstruction dock's normals layers carry
it, as the Interreflection dock finds it). "Compute maps" runs the analysis in a thread worker and adds
``melanin`` and ``haemoglobin`` image layers (relative units of the method: the layered model's volume fractions,
or optical density "OD" for ica/fixed; ``residual`` hidden) over the
relief, on its pixels: the pixel size as scale, mm as units, the normals layer's translate. The ROI statistics
table has one row per region and chromophore (mean, SD, SD/mean, area above the threshold); regions are the
shapes of a Shapes layer (rectangles and polygons, read by :func:`._coords.shapes_rois` as in the other docks),
or the whole map. Choices come from :data:`~napari_skinps.pigmentation.vectors.VECTOR_METHODS`, defaults from
:class:`~napari_skinps.pigmentation.workflow.PigmentationSettings`.
"""

from __future__ import annotations

import numpy as np
from magicgui.widgets import CheckBox, ComboBox, Container, FloatSpinBox, Label, ProgressBar, PushButton, Table
from napari.qt.threading import create_worker
from qtpy.QtWidgets import QWidget

from .._napari.layers import KIND_KEY
from ..pigmentation.vectors import VECTOR_METHODS
from ..pigmentation.workflow import MAP_UNIT, PigmentationSettings, run_pigmentation
from ..roi import RoiError
from ._coords import shapes_rois
from .interreflection import _reconstructions as reconstructions  # the one way docks find reconstructions
from ._layer_update import OWNER_KEY, add_or_update_layers
from ._scroll import scrolled_layout
from ._worker import WorkerDockMixin, disconnect_quietly

__all__ = ["PigmentationWidget", "pigmentation_layers"]

_DEFAULTS = PigmentationSettings()
#: Colour map per map layer (melanin brown-yellow, haemoglobin red).
_COLORMAPS = {"melanin": "inferno", "haemoglobin": "red", "residual": "gray"}


def pigmentation_layers(result, translate=(0.0, 0.0)) -> list[tuple]:
    """Layer-data tuples ``melanin``, ``haemoglobin``, ``residual`` of a result (no napari import)."""
    ps = result.pixel_size_mm
    out = []
    for name in ("melanin", "haemoglobin", "residual"):
        data = result.map(name)
        lo, hi = (float(v) for v in np.nanpercentile(data, [1, 99]))
        kwargs = {"name": name, "scale": (ps or 1.0,) * 2, "translate": tuple(translate), "colormap": _COLORMAPS[name],
                  "contrast_limits": (lo, hi if hi > lo else lo + 1e-6), "blending": "translucent",
                  "visible": name != "residual",
                  "metadata": {KIND_KEY: name, "unit": result.unit if name != "residual" else MAP_UNIT,
                               "pixel_size_mm": ps,
                               "method": result.vectors.method}}
        if ps:
            kwargs["units"] = ("mm", "mm")
        out.append((data, kwargs, "image"))
    return out


def _reference_text(result) -> str:
    """What the maps are referred to and which statistics compare across acquisitions (the summary line)."""
    same = ", ".join(result.comparable_statistics["melanin"]).replace("_", " ")
    if result.reference == "calibrated":
        return f"maps in {result.unit}, colour-calibrated (compare across acquisitions: {same})"
    pinned = "median pinned at the reference skin" if result.reference == "image median" else "not colour-calibrated"
    return f"maps in relative {result.unit}, {pinned} (compare across acquisitions: {same}; means: no)"


def _table_value(statistics) -> dict:
    rows = {}
    for r in statistics:
        rows.setdefault((r["roi"], r["chromophore"]), {})[r["statistic"]] = r
    data = [[roi, chrom, f"{s['mean']['value']:.4g}", f"{s['sd']['value']:.3g}",
             f"{s['relative_variation']['value']:.3g}",
             f"{s['area_above_threshold']['value']:.3g} {s['area_above_threshold']['unit']}"]
            for (roi, chrom), s in rows.items()]
    unit = statistics[0]["unit"] if statistics else MAP_UNIT  # the first row is a mean: the maps' unit
    return {"data": data, "index": list(range(len(data))),
            "columns": ["region", "chromophore", f"mean ({unit})", f"SD ({unit})", "SD/mean",
                        "area > threshold"]}


class PigmentationWidget(WorkerDockMixin, QWidget):
    """Dock: melanin and haemoglobin maps of a reconstruction, with ROI statistics."""

    def __init__(self, napari_viewer):
        super().__init__()
        self.viewer = napari_viewer
        self.result = None   #: the last :class:`~napari_skinps.pigmentation.workflow.PigmentationResult`
        self._translate, self._owner = (0.0, 0.0), None
        self.source = ComboBox(label="reconstruction", choices=self._source_choices, nullable=True,
                               tooltip="a red/green/blue reconstruction from the Reconstruction dock")
        self.method = ComboBox(label="method", choices=sorted(VECTOR_METHODS), value=_DEFAULTS.method,
                               tooltip="layered: a two-layer Kubelka-Munk skin model inverted per pixel "
                                       "(volume fractions, relative); ica: chromophore directions estimated from "
                                       "the image (Tsumura et al.); fixed: the published spectra over the LED bands")
        self.threshold_sd = FloatSpinBox(label="threshold (SD above mean)", value=_DEFAULTS.threshold_sd,
                                         min=-10.0, max=10.0, step=0.5,
                                         tooltip="'area > threshold' counts pixels above the whole map's mean + "
                                                 "this many SD")
        self.smoothing_px = FloatSpinBox(label="low-pass σ (px)", value=_DEFAULTS.smoothing_px, min=0.0, max=50.0,
                                         step=0.5, tooltip="Gaussian low-pass of the optical density against "
                                                           "camera noise, inside the mask; 0: none")
        self.interreflection = CheckBox(text="interreflection correction",
                                        value=_DEFAULTS.interreflection_correction,
                                        tooltip="remove the colour shift light bouncing in wrinkles leaves in "
                                                "the albedo (it reads as less melanin in grooves)")
        self.rois = ComboBox(label="ROIs (shapes)", choices=self._shapes_choices, nullable=True,
                             tooltip="each shape is one region of the table; empty: the whole map")
        self.run_button = PushButton(text="Compute maps")
        self.table = Table(value={"data": [], "index": [], "columns": []})
        self.table.native.setWordWrap(False)
        self.table.native.setMinimumHeight(160)
        self.progress = ProgressBar(min=0, max=100, value=0)
        self.status = Label(value="")
        self.error = Label(value="")
        self.error.native.setStyleSheet("color: #e05050")
        for label in (self.status, self.error):
            label.native.setWordWrap(True)
        self._form = Container(widgets=[self.source, self.method, self.threshold_sd, self.smoothing_px,
                                        self.interreflection, self.rois, self.run_button,
                                        self.table, self.progress, self.status, self.error])
        layout = scrolled_layout(self)
        layout.addWidget(self._form.native)
        layout.addStretch(1)
        self.run_button.changed.connect(self.run)
        for ev in (napari_viewer.layers.events.inserted, napari_viewer.layers.events.removed):
            ev.connect(self._refresh)
        self._refresh()

    # ------------------------------------------------------------------ inputs
    def _source_choices(self, _w=None):
        return [(label, (rec, layer)) for label, rec, layer in reconstructions(self.viewer)]

    def _shapes_choices(self, _w=None):
        from napari.layers import Shapes

        return [(ly.name, ly) for ly in self.viewer.layers if isinstance(ly, Shapes)]

    def _refresh(self, *_):
        self.source.reset_choices()
        self.rois.reset_choices()
        if self.source.value is None and self.source.choices[1:]:  # [0] is the null choice
            self.source.value = self.source.choices[-1]  # the newest reconstruction
        self._update_enabled()

    def _update_enabled(self):
        self.run_button.enabled = self.worker is None

    def settings(self) -> PigmentationSettings:
        return PigmentationSettings(method=self.method.value, threshold_sd=self.threshold_sd.value,
                                    smoothing_px=self.smoothing_px.value,
                                    interreflection_correction=self.interreflection.value)

    # ------------------------------------------------------------------ run
    def run(self, *_):
        chosen = self.source.value
        if chosen is None:
            self._show_error("no red/green/blue reconstruction in the viewer: reconstruct red, green and blue in "
                             "the Reconstruction dock first")
            return
        rec, layer = chosen
        self._translate = tuple(float(t) for t in layer.translate[-2:])  # the maps sit on the relief's pixels
        self._owner = layer.metadata.get(OWNER_KEY)
        try:
            rois = shapes_rois(self.rois.value, layer)
        except RoiError as exc:
            self._show_error(str(exc))
            return
        self._start(create_worker(run_pigmentation, rec, self.settings(), rois=rois or None), self._on_done,
                    f"pigmentation ({self.method.value})…")

    def _on_done(self, result):
        self.result = result
        add_or_update_layers(self.viewer, pigmentation_layers(result, self._translate), owner=self._owner)
        self.table.value = _table_value(result.statistics)
        self.table.native.resizeColumnsToContents()
        v = result.vectors
        self.status.value = "; ".join([f"{v.method}: {int(result.mask.sum())} px, chromophore directions "
                                       f"{v.separation_deg:.0f}° apart (melanin {v.angle_to_published_deg['melanin']:.0f}°, "
                                       f"haemoglobin {v.angle_to_published_deg['haemoglobin']:.0f}° from the "
                                       f"published); {_reference_text(result)}", *result.notes])

    def closeEvent(self, event):  # noqa: N802 (Qt API)
        for ev in (self.viewer.layers.events.inserted, self.viewer.layers.events.removed):
            disconnect_quietly(ev, self._refresh)
        super().closeEvent(event)
