""""Polarisation" dock: thin shell over :mod:`napari_skinps.polarisation.separation`, :mod:`~napari_skinps.polarisation.umov` and
:mod:`~napari_skinps.polarisation.specular_shape`.

Pick an acquisition layer whose acquisition has parallel and crossed images (``Acquisition.polariser``) and, for
the Umov table, a Shapes layer of regions (rectangles or polygons, drawn over the image; each shape is one ROI,
named by its ``name`` feature/property when present). "Separate" runs the separation and the Umov table in a
thread worker and adds ``specular <ch>``, ``diffuse <ch>`` and ``DOP <ch>`` (one plane per light) with the
pixel size as scale. "Shape from specular" runs the thesis §5.6 algorithm with the chosen model and adds
``height specular (<model>) <ch>`` and ``normals specular <ch>``. For Torrance–Sparrow the lobe is the built-in
default, fitted to these images, or a skin type's row of a specular table CSV (``skinps specular-table``), as
:func:`napari_skinps.polarisation.skin_specular.specular_lobe` chooses it for the CLI.
"""

from __future__ import annotations

import numpy as np
from magicgui.widgets import ComboBox, Container, FileEdit, Label, ProgressBar, PushButton, Table
from napari.qt.threading import create_worker
from qtpy.QtWidgets import QVBoxLayout, QWidget

from .._napari.layers import ACQUISITION_KEY, CHANNEL_KEY, HEIGHT_COLORMAP, KIND_KEY, normals_to_rgb
from ..polarisation.separation import separate_acquisition
from ..roi import RoiError, roi_mask, rois_from_shapes
from ..polarisation.skin_specular import read_specular_table, specular_lobe
from ..polarisation.specular_shape import SPECULAR_MODELS, shape_from_specular, specular_height
from ..polarisation.umov import dop_table, umov_fit
from ._coords import to_pixels
from ._worker import WorkerDockMixin, disconnect_quietly

__all__ = ["PolarisationWidget"]


def roi_masks(shapes_layer, image_layer, shape) -> tuple[dict | None, list[str]]:
    """``({name: (H, W) bool}, [clipping warnings])`` of a Shapes layer's rectangles/polygons on an image layer.

    Each shape is mapped to ``image_layer``'s pixels through both layers' ``scale`` and ``translate``
    (:func:`._coords.to_pixels`) and rasterised by :func:`napari_skinps.roi.roi_mask`; it is named by the
    layer's ``name`` feature when present, else ``"roi <i>"``. ``(None, [])`` without a layer or shapes.

    Raises
    ------
    RoiError
        A shape that is not a rectangle or polygon, is empty or lies entirely outside the image, or two shapes
        with the same name.
    """
    if shapes_layer is None or len(shapes_layer.data) == 0:
        return None, []
    feats = getattr(shapes_layer, "features", None)
    n = len(shapes_layer.data)
    names = ([str(v) for v in feats["name"]] if feats is not None and "name" in feats
             else [f"roi {i + 1}" for i in range(n)])
    if len(set(names)) != n:
        raise RoiError(f"Shapes layer {shapes_layer.name!r}: region names must be unique, got {names}")
    pixels = [to_pixels(v, shapes_layer, image_layer) for v in shapes_layer.data]
    rois = rois_from_shapes(pixels, shapes_layer.shape_type, names=names)  # already in pixels: scale 1
    masks = [roi_mask(r, shape) for r in rois]
    return {m.roi.name: m.mask for m in masks}, [m.warning for m in masks if m.warning]


def separate_job(acq, rois):
    """Worker body (no Qt): separation, Umov table and fits."""
    sep = separate_acquisition(acq)
    mask = None if rois is None else np.any(list(rois.values()), axis=0)
    return sep, dop_table(sep, rois=rois), umov_fit(sep, mask=mask)


#: Lobe choices of the dock for Torrance–Sparrow (label → specular_lobe arguments).
LOBES = ("default lobe (amplitude fitted)", "fit ρs, m to these images", "specular table row")


def shape_job(sep, channel, model, pixel_size_mm, lobe=LOBES[0], table=None, skin_type=None):
    """Worker body (no Qt): shape from specular of one channel. Torrance–Sparrow takes its lobe from
    :func:`~napari_skinps.polarisation.skin_specular.specular_lobe` (the model scale is fitted unless the lobe was)."""
    c = sep.channels.index(channel)
    params, fit_scale, fit = None, True, None
    if model == "torrance_sparrow":
        use_table = lobe == LOBES[2]
        params, fit = specular_lobe(sep.specular[..., c], sep.light_dirs, diffuse=sep.diffuse[..., c],
                                    mask=sep.source.mask,
                                    fit=lobe == LOBES[1], skin_type=skin_type if use_table else None,
                                    table=table if use_table else None)
        fit_scale = fit is None
    res = shape_from_specular(sep.specular[..., c], sep.diffuse[..., c], sep.light_dirs, model=model,
                              params=params, mask=sep.source.mask, fit_scale=fit_scale)
    lobe_text = "" if params is None else (f"lobe ρs {params.rho_s:.4g}, m {params.m:.3f}" +
                                           (f" (fitted, R² {fit.r2:.2f})" if fit is not None else ""))
    return channel, model, res, specular_height(res, pixel_size_mm=pixel_size_mm), lobe_text


class PolarisationWidget(WorkerDockMixin, QWidget):
    """Dock: specular/diffuse separation, DOP maps, Umov table and shape from specular."""

    def __init__(self, napari_viewer):
        super().__init__()
        self.viewer = napari_viewer
        self.separation = None     #: the last :class:`~napari_skinps.polarisation.separation.PolarisationSeparation`
        self.rows = None           #: the last Umov table rows
        self.fits = None           #: the last Umov fits
        self.shape_result = None   #: the last :class:`~napari_skinps.polarisation.specular_shape.SpecularShape`
        self._roi_warnings = []    #: clipping warnings of the ROIs of the last separation
        self.acquisition = ComboBox(label="acquisition", choices=self._acquisition_choices, nullable=True)
        self.rois = ComboBox(label="ROIs (shapes)", choices=self._shapes_choices, nullable=True,
                             tooltip="each shape is one region of the Umov table; empty: the whole image")
        self.separate_button = PushButton(text="Separate (S, D, P) + Umov table")
        self.table = Table(value={"data": [], "index": [], "columns": []})
        self.fit_label = Label(value="")
        self.model = ComboBox(label="model", choices=list(SPECULAR_MODELS), value="torrance_sparrow")
        self.channel = ComboBox(label="channel", choices=[])
        self.lobe = ComboBox(label="lobe", choices=list(LOBES), value=LOBES[0],
                             tooltip="Torrance–Sparrow ρs, m: the built-in default, a fit to these images (near-flat "
                                     "skin), or a skin type's row of a specular table (skinps specular-table)")
        self.table_file = FileEdit(label="specular table", mode="r", filter="*.csv")
        self.skin_type = ComboBox(label="skin type", choices=[])
        self.specular_table = None  #: the SpecularTable read from ``table_file``
        self.shape_button = PushButton(text="Shape from specular", enabled=False)
        self.progress = ProgressBar(min=0, max=100, value=0)
        self.status = Label(value="")
        self.error = Label(value="")
        self.error.native.setStyleSheet("color: #e05050")
        for label in (self.status, self.error, self.fit_label):
            label.native.setWordWrap(True)
        self._form = Container(widgets=[self.acquisition, self.rois, self.separate_button, self.table,
                                        self.fit_label, self.model, self.lobe, self.table_file,
                                        self.skin_type, self.channel, self.shape_button,
                                        self.progress, self.status, self.error])
        layout = QVBoxLayout(self)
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
        self.shape_button.enabled = not busy and self.separation is not None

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
        try:
            rois, self._roi_warnings = roi_masks(self.rois.value, layer, acq.shape)
        except RoiError as exc:
            self.error.value = str(exc)
            return
        self._start(create_worker(separate_job, acq, rois), self._on_separated, "separating…")

    def _on_separated(self, out):
        sep, rows, fits = out
        self.separation, self.rows, self.fits = sep, rows, fits
        ps = sep.source.pixel_size_mm or 1.0
        scale = (ps, ps)
        for c, ch in enumerate(sep.channels):
            base = {CHANNEL_KEY: ch, "pixel_size_mm": sep.source.pixel_size_mm}
            self._set_layer(f"specular {ch}", sep.specular[..., c], scale, {KIND_KEY: "specular", **base},
                            colormap="gray")
            self._set_layer(f"diffuse {ch}", sep.diffuse[..., c], scale, {KIND_KEY: "diffuse", **base},
                            colormap="gray")
            self._set_layer(f"DOP {ch}", sep.dop[..., c], scale, {KIND_KEY: "dop", **base}, colormap="magma",
                            contrast_limits=(0.0, float(np.nanpercentile(sep.dop[..., c], 99.5)) or 1.0))
        channels = list(sep.channels)
        keys = list(dict.fromkeys((r.light, r.phase_angle_deg, r.region) for r in rows))
        cell = {(r.light, r.region, r.channel): r for r in rows}
        self.table.value = {
            "data": [[k[0], f"{k[1]:.1f}", k[2], *[f"{cell[(k[0], k[2], ch)].mean:.4f} ± "
                                                    f"{cell[(k[0], k[2], ch)].sd:.4f}" for ch in channels]]
                     for k in keys],
            "index": list(range(len(keys))), "columns": ["light", "phase (°)", "region", *channels]}
        self.fit_label.value = "; ".join(f"{ch}: P ≈ {f.a:.3g}/albedo + {f.b:.3f} (R² {f.r2:.2f})"
                                         for ch, f in fits.items())
        self.channel.choices = channels
        self.channel.value = channels[0]
        inv = max(f["invalid"] for f in sep.fractions.values())
        self.status.value = "; ".join([f"separated {len(sep.pairs)} lights × {len(channels)} channels; invalid ≤ "
                                       f"{100 * inv:.1f} %", *self._roi_warnings])

    # ------------------------------------------------------------------ shape from specular
    def _on_lobe(self, *_):
        ts = self.model.value == "torrance_sparrow"
        self.lobe.visible = ts
        self.table_file.visible = self.skin_type.visible = ts and self.lobe.value == LOBES[2]

    def _on_table(self, *_):
        path = self.table_file.value
        self.specular_table, self.skin_type.choices = None, []
        if not path or not str(path).strip() or not path.is_file():
            return
        try:
            self.specular_table = read_specular_table(path)
        except (OSError, ValueError) as exc:
            self.error.value = str(exc)
            return
        self.error.value = ""
        self.skin_type.choices = list(self.specular_table.skin_types)

    def run_shape(self, *_):
        if self.separation is None:
            self.error.value = "separate first"
            return
        table = skin_type = None
        if self.model.value == "torrance_sparrow" and self.lobe.value == LOBES[2]:
            if self.specular_table is None or self.skin_type.value is None:
                self.error.value = "choose a specular table CSV (skinps specular-table) and a skin type of it"
                return
            table, skin_type = self.specular_table, self.skin_type.value
        self._start(create_worker(shape_job, self.separation, self.channel.value, self.model.value,
                                  self.separation.source.pixel_size_mm, self.lobe.value, table, skin_type),
                    self._on_shape, f"shape from specular ({self.model.value})…")

    def _on_shape(self, out):
        ch, model, res, height, lobe_text = out
        self.shape_result = res
        ps = self.separation.source.pixel_size_mm or 1.0
        meta = {CHANNEL_KEY: ch, "pixel_size_mm": self.separation.source.pixel_size_mm,
                "unit": "mm" if self.separation.source.pixel_size_mm else "px", "model": model}
        self._set_layer(f"height specular ({model}) {ch}", height, (ps, ps), {KIND_KEY: "height", **meta},
                        colormap=HEIGHT_COLORMAP)
        self._set_layer(f"normals specular {ch}", normals_to_rgb(res.normals, res.mask), (ps, ps),
                        {KIND_KEY: "normals", **meta}, rgb=True)
        self.status.value = (f"{ch}: shape from specular ({model}), specular evidence on "
                             f"{100 * float(res.evidence[res.mask].mean()):.0f} % of the pixels"
                             + (f"; {lobe_text}" if lobe_text else ""))

    def _set_layer(self, name, data, scale, metadata, **kwargs):
        # per-light stacks (K, H, W) get leading axes of scale 1 / translate 0
        lead = (data.ndim - (3 if kwargs.get("rgb") else 2))
        scale = (1.0,) * lead + tuple(scale)
        translate = (0.0,) * lead + tuple(getattr(self, "_translate", (0.0, 0.0)))
        if name in self.viewer.layers:
            layer = self.viewer.layers[name]
            layer.data, layer.scale, layer.translate, layer.metadata = data, scale, translate, metadata
        else:
            self.viewer.add_image(data, name=name, scale=scale, translate=translate, metadata=metadata, **kwargs)

    def closeEvent(self, event):  # noqa: N802 (Qt API)
        for ev in (self.viewer.layers.events.inserted, self.viewer.layers.events.removed):
            disconnect_quietly(ev, self._refresh)
        super().closeEvent(event)
