"""The "Height profiles" dock: height along the lines of a Shapes layer, per channel, and their ISO 4287 values.

A thin view over :func:`napari_skinps.roughness.profiles.sample_profile`, :func:`~napari_skinps.roughness.profiles.profile_roughness`
and :func:`~napari_skinps.roughness.profiles.profile_components`:
for every ``line`` / ``path`` shape it plots the profile of each height layer (``metadata["skinps_kind"] ==
"height"``, coloured by channel) against the distance in mm, and lists Ra, Rq, ... per line and channel.
Shape coordinates are mapped to each height layer's pixels through ``scale`` and ``translate`` (world =
data · scale + translate), so the lines need not share the height layer's scale. Edits of the lines are
debounced (``DEBOUNCE_MS``) so dragging a vertex does not recompute on every mouse event.
"""

from __future__ import annotations

import numpy as np
from magicgui.widgets import ComboBox, Container, Label, PushButton
from qtpy.QtCore import QTimer
from qtpy.QtWidgets import QAbstractItemView, QTableWidget, QTableWidgetItem

from .._napari.layers import CHANNEL_KEY, KIND_KEY
from ..roughness.profiles import ISO_CUTOFFS_MM, ProfileError, profile_components, profile_roughness, sample_profile
from ..roughness.profile import PROFILE_PARAMETERS
from ..roughness.result import HEIGHT_AXIS
from ._coords import pixel_size_of, to_pixels
from ._plot_base import PlotDock
from ._worker import disconnect_quietly

__all__ = ["ProfilesWidget"]

DEBOUNCE_MS = 150
LINE_TYPES = ("line", "path")
#: matplotlib colour per channel
CHANNEL_COLOURS = {"red": "#e8453c", "green": "#3cb44b", "blue": "#4a7bd8", "white": "#b0b0b0",
                   "grey": "#8c8c8c"}
LINE_STYLES = ("-", "--", ":", "-.")
#: y-axis / table unit -> factor from mm
HEIGHT_UNITS = {"µm": 1e3, "mm": 1.0}
PROFILE_LAYER_NAME = "profiles"
#: what the plot shows -> key of :func:`~napari_skinps.roughness.profiles.profile_components` (None: the heights as read)
SHOW_CHOICES = {"height": None, "primary (line removed)": "primary", "roughness (high-pass λc)": "roughness"}


def _is_shapes(layer) -> bool:
    return type(layer).__name__ == "Shapes"


class ProfilesWidget(PlotDock):
    """Dock widget: height profiles along the line/path shapes of a Shapes layer."""

    def __init__(self, napari_viewer):
        super().__init__(napari_viewer, figsize=(4.5, 3.0))
        #: ``[(line index, height layer, HeightProfile, λc in mm or None), ...]`` of the last update
        self.profiles: list = []
        self.rows: list = []  #: ``[(line, channel/layer, {name: value (mm units)}), ...]`` shown in the table
        self._watched = None
        self._timer = QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.setInterval(DEBOUNCE_MS)
        self._timer.timeout.connect(self.update_profiles)

        self.shapes = ComboBox(label="lines", choices=self._shapes_choices, nullable=True,
                               tooltip="Shapes layer whose line and path shapes are the profiles")
        self.add_button = PushButton(text="Add profile layer")
        self.cutoff = ComboBox(label="cut-off λc", value=None,
                               choices=[("auto (ISO 4288)", None), *[(f"{c:g} mm", c) for c in ISO_CUTOFFS_MM]],
                               tooltip="Gaussian high-pass cut-off (ISO 16610-21) for the roughness parameters; "
                                       "auto: ISO 4288 table, else the largest cut-off fitting the line")
        self.unit = ComboBox(label="height unit", choices=list(HEIGHT_UNITS), value="µm")
        self.plot_what = ComboBox(label="plot", choices=list(SHOW_CHOICES), value="height",
                             tooltip="height as read; primary profile (least-squares line removed); roughness "
                                     "profile (Gaussian high-pass at the table's λc) that Ra, Rq, … describe")
        self.status = Label(value="")
        self.error = Label(value="")
        self.error.native.setStyleSheet("color: #e05050")
        for label in (self.status, self.error):
            label.native.setWordWrap(True)
        self._form = Container(widgets=[self.shapes, self.add_button, self.cutoff, self.unit, self.plot_what,
                                        self.status, self.error])
        self.table = QTableWidget(0, 0)
        self.table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.setMinimumHeight(120)
        self.plot_layout.insertWidget(0, self._form.native)
        self.plot_layout.addWidget(self.table, stretch=1)

        self.shapes.changed.connect(self._on_shapes_changed)
        self.add_button.changed.connect(self.add_profile_layer)
        self.cutoff.changed.connect(self.update_profiles)
        self.unit.changed.connect(self.update_profiles)
        self.plot_what.changed.connect(self.update_profiles)
        self._heights_watched: list = []
        for ev in (napari_viewer.layers.events.inserted, napari_viewer.layers.events.removed):
            ev.connect(self._on_layers_changed)
        self._on_layers_changed()
        self.update_profiles()

    # ------------------------------------------------------------------ layers
    def _shapes_choices(self, _widget=None):
        return [(ly.name, ly) for ly in self.viewer.layers if _is_shapes(ly)]

    def height_layers(self) -> list:
        """Image layers holding a reconstructed height (``metadata["skinps_kind"] == "height"``)."""
        return [ly for ly in self.viewer.layers
                if type(ly).__name__ == "Image" and ly.metadata.get(KIND_KEY) == "height"]

    def _on_layers_changed(self, *_):
        self._watch_heights()
        self.shapes.reset_choices()
        choices = [ly for ly in self.shapes.choices if ly is not None]
        if self.shapes.value is None and choices:
            self.shapes.value = choices[-1]
        self._on_shapes_changed(self.shapes.value)

    def _on_shapes_changed(self, layer):
        if layer is not self._watched:
            self._unwatch()
            if layer is not None:
                layer.events.data.connect(self.schedule_update)
                layer.events.set_data.connect(self.schedule_update)
            self._watched = layer
        self.schedule_update()

    def _watch_heights(self):
        """Recompute when a height layer's data are replaced (e.g. a new reconstruction run)."""
        for layer in self.height_layers():
            if not any(layer is w for w in self._heights_watched):
                layer.events.data.connect(self.schedule_update)
                self._heights_watched.append(layer)

    def _unwatch(self):
        if self._watched is not None:
            for ev in (self._watched.events.data, self._watched.events.set_data):
                disconnect_quietly(ev, self.schedule_update)
        self._watched = None

    def add_profile_layer(self, *_):
        """Add a Shapes layer in line-drawing mode with the first height layer's scale and translate."""
        heights = self.height_layers()
        if not heights:
            self.error.value = "no height layer: run the reconstruction first"
            return None
        ref = heights[0]
        layer = self.viewer.add_shapes(ndim=2, name=PROFILE_LAYER_NAME, scale=tuple(ref.scale), units=ref.units,
                                       translate=tuple(ref.translate), edge_color="yellow", edge_width=1.5,
                                       face_color="transparent")
        self.viewer.layers.selection.active = layer
        layer.mode = "add_line"
        self.shapes.value = layer
        self.error.value = ""
        return layer

    # ------------------------------------------------------------------ computation
    def schedule_update(self, *_):
        """Recompute after ``DEBOUNCE_MS`` without further edits."""
        self._timer.start()

    def lines(self) -> list[tuple[int, np.ndarray]]:
        """``[(shape index, (K, D) vertices in the Shapes layer's data coordinates)]`` of line/path shapes."""
        layer = self.shapes.value
        if layer is None:
            return []
        return [(i, np.asarray(v, dtype=np.float64))
                for i, (v, kind) in enumerate(zip(layer.data, layer.shape_type)) if kind in LINE_TYPES]

    def update_profiles(self, *_):
        """Sample every line on every height layer, redraw the plot and refill the table."""
        self._timer.stop()
        self.error.value = ""
        self.profiles, self.rows = [], []
        lines, heights = self.lines(), self.height_layers()
        problems = []
        if not heights:
            problems.append("no height layer: run the reconstruction first")
        elif self.shapes.value is None:
            problems.append("no Shapes layer: click 'Add profile layer' and draw lines")
        for layer in heights:
            try:
                px = pixel_size_of(layer)
            except ValueError as exc:  # non-square pixels, or scale ≠ metadata
                problems.append(str(exc))
                continue
            if px is None:
                problems.append(f"{layer.name}: no pixel size in mm (scale 1 and no metadata['pixel_size_mm']); "
                                f"profiles need a calibrated map")
                continue
            for n, (_index, vertices) in enumerate(lines):
                try:
                    prof = sample_profile(np.asarray(layer.data), to_pixels(vertices, self.shapes.value, layer),
                                          pixel_size_mm=px)
                except ProfileError as exc:
                    problems.append(f"line {n + 1}: {exc}")
                    continue
                (z,) = prof.heights_mm.values()
                try:
                    res = profile_roughness(z, spacing_mm=prof.spacing_mm, cutoff_mm=self.cutoff.value)
                except ProfileError as exc:  # e.g. a line too short for any cut-off: plotted, not measured
                    values, note = {}, str(exc)
                else:
                    values = {**res.values, "λc": res.settings["cutoff_mm"]}
                    note = "" if res.settings["cutoff_rule"] == "given" else res.settings["cutoff_rule"]
                self.profiles.append((n, layer, prof, values.get("λc")))
                self.rows.append((n, layer.name, values, note))
        n_other = 0 if self.shapes.value is None else len(self.shapes.value.data) - len(lines)
        self.status.value = (f"{len(lines)} line(s) × {len(heights)} height layer(s)"
                             + (f"; {n_other} non-line shape(s) ignored" if n_other else ""))
        if problems:
            self.error.value = "\n".join(dict.fromkeys(problems))
        self._fill_table()
        self.redraw()

    # ------------------------------------------------------------------ display
    def draw_plot(self):
        factor = HEIGHT_UNITS[self.unit.value]
        part = SHOW_CHOICES[self.plot_what.value]
        for n, layer, prof, cutoff in self.profiles:
            channel = layer.metadata.get(CHANNEL_KEY, "")
            (z,) = prof.heights_mm.values()
            if part is not None:
                if cutoff is None:  # no parameters for this line (see the table's note): nothing to split
                    continue
                z = profile_components(z, spacing_mm=prof.spacing_mm, cutoff_mm=cutoff)[part]
            self.axes.plot(prof.distance_mm, z * factor, color=CHANNEL_COLOURS.get(channel),
                           linestyle=LINE_STYLES[n % len(LINE_STYLES)], linewidth=1.2,
                           label=f"line {n + 1} · {layer.name}")
        self.axes.set_xlabel("distance along the line (mm)")
        what = "height" if part is None else part
        self.axes.set_ylabel(f"{what} ({self.unit.value})")
        if self.profiles:
            self.axes.legend(fontsize="small")

    def _fill_table(self):
        factor = HEIGHT_UNITS[self.unit.value]
        names = [*PROFILE_PARAMETERS, "λc"]
        units = {**PROFILE_PARAMETERS, "λc": "mm"}
        # heights in the chosen unit; lateral lengths (Rsm, λc) stay mm
        shown = {n: (self.unit.value if u == "mm" and n in HEIGHT_AXIS else u) for n, u in units.items()}
        headers = ["line", "height layer", *[f"{n} ({shown[n]})" for n in names], "note"]
        self.table.clear()
        self.table.setColumnCount(len(headers))
        self.table.setHorizontalHeaderLabels(headers)
        self.table.setRowCount(len(self.rows))
        for r, (n, layer_name, values, note) in enumerate(self.rows):
            cells = [str(n + 1), layer_name]
            for name in names:
                v = values.get(name)
                scale = factor if units[name] == "mm" and name in HEIGHT_AXIS else 1.0
                cells.append("" if v is None else f"{v * scale:.4g}")
            cells.append(note)
            for c, text in enumerate(cells):
                self.table.setItem(r, c, QTableWidgetItem(text))
        self.table.resizeColumnsToContents()

    # ------------------------------------------------------------------ teardown
    def closeEvent(self, event):  # noqa: N802 (Qt API)
        self._timer.stop()
        self._unwatch()
        for layer in self._heights_watched:
            disconnect_quietly(layer.events.data, self.schedule_update)
        for ev in (self.viewer.layers.events.inserted, self.viewer.layers.events.removed):
            disconnect_quietly(ev, self._on_layers_changed)
        super().closeEvent(event)
