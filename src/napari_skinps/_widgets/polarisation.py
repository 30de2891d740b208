""""Polarisation" dock: a thin shell over :mod:`napari_skinps.polarisation.workflow` (what ``skinps polarisation``
runs).

Pick an acquisition layer whose acquisition has parallel and crossed images (``Acquisition.polariser``) and, for
the Umov table, a Shapes layer of regions (rectangles or polygons, drawn over the image; each shape is one ROI,
read by :func:`._coords.shapes_rois` as in the other docks). "Separate" runs
:func:`~napari_skinps.polarisation.workflow.run_polarisation` (separation, Umov table and fits) in a thread
worker and adds ``specular <ch>``, ``diffuse <ch>`` and ``DOP <ch>`` (one plane per light) with the pixel size as
scale; only the first channel's specular image (the surface's glints, where the relief shows) is left visible,
the others are added hidden. The Umov table's columns fit their one-line cells; a Umov fit with R² below
:data:`~napari_skinps.polarisation.workflow.UMOV_WEAK_R2` is shown in orange with the reason. "Shape from
specular" runs :func:`~napari_skinps.polarisation.workflow.specular_channel` with the chosen model, lobe
(:data:`~napari_skinps.polarisation.workflow.LOBE_SOURCES`), lights and integrator, and adds
``height specular (<model>) <ch>`` and ``normals specular <ch>``. Choices come from the registries, defaults
from :class:`~napari_skinps.polarisation.workflow.PolarisationSettings`.
"""

from __future__ import annotations

import numpy as np
from magicgui.widgets import ComboBox, Container, FileEdit, Label, ProgressBar, PushButton, Table
from napari.qt.threading import create_worker
from qtpy.QtWidgets import QWidget

from .._napari.layers import ACQUISITION_KEY, CHANNEL_KEY, GROUP_KEY, HEIGHT_COLORMAP, KIND_KEY, normals_to_rgb
from ..polarisation.separation import PolarisationError
from ..polarisation.skin_specular import read_specular_table
from ..polarisation.specular_shape import LIGHT_MODES, SPECULAR_MODELS
from ..polarisation.workflow import (LOBE_SOURCES, UMOV_WEAK_R2, PolarisationSettings, run_polarisation,
                                     specular_channel, umov_summary)
from ..reconstruction.integration import INTEGRATORS
from ..roi import RoiError, roi_masks
from ._coords import shapes_rois
from ._layer_update import add_or_update_layers
from ._scroll import scrolled_layout
from ._worker import WorkerDockMixin, disconnect_quietly

__all__ = ["PolarisationWidget", "separation_layers", "shape_layers"]

_DEFAULTS = PolarisationSettings()


def _image(data, name, scale, translate, metadata, **kwargs) -> tuple:
    lead = data.ndim - (3 if kwargs.get("rgb") else 2)  # per-light stacks: leading axes of scale 1, translate 0
    return (data, {"name": name, "scale": (1.0,) * lead + tuple(scale),
                   "translate": (0.0,) * lead + tuple(translate), "metadata": metadata, **kwargs}, "image")


def separation_layers(sep, translate=(0.0, 0.0)) -> list[tuple]:
    """Layer-data tuples ``specular <ch>``, ``diffuse <ch>``, ``DOP <ch>`` of a separation (no napari import)."""
    ps = sep.source.pixel_size_mm
    scale = (ps or 1.0,) * 2
    out = []
    for c, ch in enumerate(sep.channels):
        base = {CHANNEL_KEY: ch, "pixel_size_mm": ps}
        dop_top = float(np.nanpercentile(sep.dop[..., c], 99.5)) or 1.0
        out += [_image(sep.specular[..., c], f"specular {ch}", scale, translate, {KIND_KEY: "specular", **base},
                       colormap="gray", visible=c == 0),  # one layer shown, not nine on top of each other
                _image(sep.diffuse[..., c], f"diffuse {ch}", scale, translate, {KIND_KEY: "diffuse", **base},
                       colormap="gray", visible=False),
                _image(sep.dop[..., c], f"DOP {ch}", scale, translate, {KIND_KEY: "dop", **base}, colormap="magma",
                       contrast_limits=(0.0, dop_top), visible=False)]
    return out


def shape_layers(sc, pixel_size_mm, translate=(0.0, 0.0)) -> list[tuple]:
    """Layer-data tuples ``height specular (<model>) <ch>`` and ``normals specular <ch>`` of a SpecularChannel."""
    model, ch = sc.shape.model, sc.channel
    scale = (pixel_size_mm or 1.0,) * 2
    meta = {CHANNEL_KEY: ch, "pixel_size_mm": pixel_size_mm, "unit": "mm" if pixel_size_mm else "px",
            "model": model}
    return [_image(sc.height, f"height specular ({model}) {ch}", scale, translate, {KIND_KEY: "height", **meta},
                   colormap=HEIGHT_COLORMAP),
            _image(normals_to_rgb(sc.shape.normals, sc.shape.mask), f"normals specular {ch}", scale, translate,
                   {KIND_KEY: "normals", **meta}, rgb=True)]


def _table_value(rows, channels) -> dict:
    keys = list(dict.fromkeys((r.light, r.phase_angle_deg, r.region) for r in rows))
    cell = {(r.light, r.region, r.channel): r for r in rows}
    data = [[k[0], f"{k[1]:.1f}", k[2], *[f"{cell[(k[0], k[2], ch)].mean:.4f} ± {cell[(k[0], k[2], ch)].sd:.4f}"
                                         for ch in channels]] for k in keys]
    return {"data": data, "index": list(range(len(keys))), "columns": ["light", "phase (°)", "region", *channels]}


class PolarisationWidget(WorkerDockMixin, QWidget):
    """Dock: specular/diffuse separation, DOP maps, Umov table and shape from specular."""

    def __init__(self, napari_viewer):
        super().__init__()
        self.viewer = napari_viewer
        self.result = None         #: the last :class:`~napari_skinps.polarisation.workflow.PolarisationResult`
        self.shape_result = None   #: the last :class:`~napari_skinps.polarisation.workflow.SpecularChannel`
        self._translate, self._owner = (0.0, 0.0), None
        self.acquisition = ComboBox(label="acquisition", choices=self._acquisition_choices, nullable=True)
        self.rois = ComboBox(label="ROIs (shapes)", choices=self._shapes_choices, nullable=True,
                             tooltip="each shape is one region of the Umov table; empty: the whole image")
        self.separate_button = PushButton(text="Separate (S, D, P) + Umov table")
        self.table = Table(value={"data": [], "index": [], "columns": []})
        self.table.native.setWordWrap(False)  # one line per cell; the columns are sized to them
        self.table.native.setMinimumHeight(200)
        self.fit_label = Label(value="")
        self.model = ComboBox(label="model", choices=list(SPECULAR_MODELS), value=_DEFAULTS.model)
        self.channel = ComboBox(label="channel", choices=[])
        self.lobe = ComboBox(label="lobe", choices=[(text, key) for key, text in LOBE_SOURCES.items()],
                             value=_DEFAULTS.lobe,
                             tooltip="Torrance–Sparrow ρs, m: the built-in default, a fit to these images (near-flat "
                                     "skin), or a skin type's row of a specular table (skinps specular-table)")
        self.table_file = FileEdit(label="specular table", mode="r", filter="*.csv")
        self.skin_type = ComboBox(label="skin type", choices=[])
        self.lights = ComboBox(label="lights", choices=list(LIGHT_MODES), value=_DEFAULTS.lights,
                               tooltip="residual over all lights, or the brightest specular light only (thesis)")
        self.integrator = ComboBox(label="integrator", choices=sorted(INTEGRATORS), value=_DEFAULTS.integrator)
        self.shape_button = PushButton(text="Shape from specular", enabled=False)
        self.progress = ProgressBar(min=0, max=100, value=0)
        self.status = Label(value="")
        self.error = Label(value="")
        self.error.native.setStyleSheet("color: #e05050")
        for label in (self.status, self.error, self.fit_label):
            label.native.setWordWrap(True)
        self._form = Container(widgets=[self.acquisition, self.rois, self.separate_button, self.table,
                                        self.fit_label, self.model, self.lobe, self.table_file, self.skin_type,
                                        self.lights, self.integrator, self.channel, self.shape_button,
                                        self.progress, self.status, self.error])
        layout = scrolled_layout(self)
        layout.addWidget(self._form.native)
        layout.addStretch(1)
        self.separate_button.changed.connect(self.separate)
        self.shape_button.changed.connect(self.run_shape)
        self.model.changed.connect(self._on_lobe)
        self.lobe.changed.connect(self._on_lobe)
        self.table_file.changed.connect(self._on_table)
        self._on_lobe()
        for ev in (napari_viewer.layers.events.inserted, napari_viewer.layers.events.removed):
            ev.connect(self._refresh)
        self._refresh()

    @property
    def separation(self):
        """The last :class:`~napari_skinps.polarisation.separation.PolarisationSeparation` (None before)."""
        return None if self.result is None else self.result.separation

    @property
    def rows(self):
        """The last Umov table rows (None before)."""
        return None if self.result is None else self.result.rows

    # ------------------------------------------------------------------ inputs
    def _acquisition_choices(self, _w=None):
        seen, out = set(), []
        for ly in self.viewer.layers:
            acq = ly.metadata.get(ACQUISITION_KEY)
            if acq is not None and acq.polariser is not None and id(acq) not in seen:
                seen.add(id(acq))
                out.append((ly.name, acq))
        return out

    def _shapes_choices(self, _w=None):
        from napari.layers import Shapes

        return [(ly.name, ly) for ly in self.viewer.layers if isinstance(ly, Shapes)]

    def _refresh(self, *_):
        self.acquisition.reset_choices()
        self.rois.reset_choices()
        if self.acquisition.value is None and self.acquisition.choices[1:]:  # [0] is the null choice
            self.acquisition.value = self.acquisition.choices[1]

    def _update_enabled(self):
        busy = self.worker is not None
        self.separate_button.enabled = not busy
        self.shape_button.enabled = not busy and self.result is not None

    # ------------------------------------------------------------------ separation
    def separate(self, *_):
        acq = self.acquisition.value
        if acq is None:
            self.error.value = ("no acquisition with polariser states in the viewer; open one whose images are "
                                "marked 'parallel'/'crossed'")
            return
        # a layer on the acquisition's pixel grid (the choice came from one, so there is one)
        layer = next(ly for ly in self.viewer.layers if ly.metadata.get(ACQUISITION_KEY) is acq)
        self._translate = tuple(float(t) for t in layer.translate[-2:])  # results sit where the images are
        self._owner = layer.metadata.get(GROUP_KEY, layer.name)
        try:
            rois = shapes_rois(self.rois.value, layer)
            roi_masks(rois, acq.shape)  # a bad region is refused here, before the worker
        except RoiError as exc:
            self.error.value = str(exc)
            return
        self._start(create_worker(run_polarisation, acq, PolarisationSettings(), rois=rois), self._on_separated,
                    "separating…")

    def _on_separated(self, result):
        self.result = result
        sep = result.separation
        add_or_update_layers(self.viewer, separation_layers(sep, self._translate), owner=self._owner)
        channels = list(sep.channels)
        self.table.value = _table_value(result.rows, channels)
        self.table.native.resizeColumnsToContents()
        self.table.native.resizeRowsToContents()
        self.fit_label.value = "\n".join(umov_summary(result.umov))
        weak = any(f.r2 < UMOV_WEAK_R2 for f in result.umov.values())
        self.fit_label.native.setStyleSheet("color: #e0a030" if weak else "")
        self.channel.choices = channels
        self.channel.value = channels[0]
        inv = max(f["invalid"] for f in sep.fractions.values())
        self.status.value = "; ".join([f"separated {len(sep.pairs)} lights × {len(channels)} channels; invalid ≤ "
                                       f"{100 * inv:.1f} %", *result.roi_warnings])

    # ------------------------------------------------------------------ shape from specular
    def _on_lobe(self, *_):
        ts = self.model.value == "torrance_sparrow"
        self.lobe.visible = ts
        self.table_file.visible = self.skin_type.visible = ts and self.lobe.value == "table"

    def _on_table(self, *_):
        path = self.table_file.value
        self.skin_type.choices = []
        if not path or not str(path).strip() or not path.is_file():
            return
        try:
            table = read_specular_table(path)
        except (OSError, ValueError) as exc:
            self.error.value = str(exc)
            return
        self.error.value = ""
        self.skin_type.choices = list(table.skin_types)

    def settings(self) -> PolarisationSettings:
        """The dock's shape-from-specular settings (raises PolarisationError for an incomplete lobe choice)."""
        ts = self.model.value == "torrance_sparrow"
        lobe = self.lobe.value if ts else _DEFAULTS.lobe
        table = skin_type = None
        if lobe == "table":
            if not self.skin_type.value:
                raise PolarisationError("choose a specular table CSV (skinps specular-table) and a skin type of it")
            table, skin_type = self.table_file.value, self.skin_type.value
        return PolarisationSettings(shape_from_specular=True, model=self.model.value, lobe=lobe,
                                    specular_table=table, skin_type=skin_type, lights=self.lights.value,
                                    integrator=self.integrator.value)

    def run_shape(self, *_):
        if self.result is None:
            self.error.value = "separate first"
            return
        try:
            settings = self.settings()
        except (PolarisationError, OSError) as exc:
            self.error.value = str(exc)
            return
        self._start(create_worker(specular_channel, self.result.separation, self.channel.value, settings),
                    self._on_shape, f"shape from specular ({settings.model})…")

    def _on_shape(self, sc):
        self.shape_result = sc
        ps = self.result.separation.source.pixel_size_mm
        add_or_update_layers(self.viewer, shape_layers(sc, ps, self._translate), owner=self._owner)
        lobe = sc.lobe_text()
        self.status.value = (f"{sc.channel}: shape from specular ({sc.shape.model}), specular evidence on "
                             f"{100 * float(sc.shape.evidence[sc.shape.mask].mean()):.0f} % of the pixels"
                             + (f"; {lobe}" if lobe else ""))

    def closeEvent(self, event):  # noqa: N802 (Qt API)
        for ev in (self.viewer.layers.events.inserted, self.viewer.layers.events.removed):
            disconnect_quietly(ev, self._refresh)
        super().closeEvent(event)
