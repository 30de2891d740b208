""""Study" dock: browse a study folder (``skinps study run``'s), open an acquisition's results, compare a pair,
re-run one acquisition. A thin shell over :mod:`napari_skinps.study.browse` (the model: rows with their status)
and :mod:`._study_parts` (the layers, the re-run job; Qt-free).

*Study folder* → *Open study* fills the table (the study's manifest, which says where the acquisitions are, is
found by the path study.json records relative to the folder; *Manifest* names another one, e.g. when the study
folder moved without its data): one row per subject × zone × visit with its status (done,
failed with its reason, pending, changed since its run). Clicking a row shows its acquisition (when the manifest
is given), its reconstruction heights, corrected height and relief as layers (scale = pixel size, mm). *Before /
after* shows the row's pair: baseline and follow-up relief side by side on the same µm limits and the pair's
difference map (µm, diverging colormap centred on 0). *Re-run selected* re-runs that acquisition with the
settings below — the study's (``study.json``) with the PS method, the integrator and the correction method as
chosen here (choices from the registries) — in a thread worker, then its pairs, and reads the study again.
"""

from __future__ import annotations

from pathlib import Path

from magicgui.widgets import ComboBox, Container, FileEdit, Label, ProgressBar, PushButton
from qtpy.QtCore import QObject, Signal
from qtpy.QtGui import QColor
from qtpy.QtWidgets import QAbstractItemView, QHeaderView, QTableWidget, QTableWidgetItem, QWidget

from ..errors import SkinpsError
from ..interreflection.correction import CORRECTION_METHODS
from ..interreflection.workflow import CorrectionSettings
from ..reconstruction.photometric_stereo import PS_METHOD_CHOICES
from ..reconstruction.pipeline import INTEGRATOR_CHOICES, ReconstructionSettings
from ._layer_update import add_or_update_layers, show_scale_bar
from ._scroll import scrolled_layout
from ._study_parts import before_after_layers, edited_settings, rerun_job, row_layers
from ._worker import WorkerDockMixin

__all__ = ["COLUMNS", "StudyWidget"]

COLUMNS = ("subject", "zone", "visit", "group", "status", "reason")
_STATUS_COLOURS = {"failed": "#e05050", "pending": "#a0a0a0", "changed": "#e0a030"}


class _ProgressRelay(QObject):
    """Carries the re-run's progress from the worker thread to the GUI thread (queued signal)."""

    progress = Signal(str, float)


def _path(edit) -> Path | None:
    value = str(edit.value or "")
    return Path(value) if value not in ("", ".") else None


class StudyWidget(WorkerDockMixin, QWidget):
    """Dock widget: a study's table of acquisitions, their layers, a pair's before/after, one re-run."""

    def __init__(self, napari_viewer):
        super().__init__()
        self.viewer = napari_viewer
        self.view = None  #: the open :class:`~napari_skinps.study.browse.StudyView`
        self.outcome = None  #: the last :class:`~napari_skinps.study.browse.RerunOutcome`
        self.worker = None
        self._relay = _ProgressRelay()
        self._relay.progress.connect(self._on_progress)
        rec, corr = ReconstructionSettings(), CorrectionSettings()
        self.folder = FileEdit(label="Study folder", mode="d", value="",
                               tooltip="a folder `skinps study run` wrote (with its study.json)")
        self.manifest = FileEdit(label="Manifest", mode="r", filter="*.csv", value="",
                                 tooltip="optional: the study's manifest, where the acquisitions are (default the "
                                         "one study.json records; needed to show the raw acquisition, detect "
                                         "changed files and re-run)")
        self.open_button = PushButton(text="Open study")
        self.summary = Label(value="no study open")
        self.table = QTableWidget(0, len(COLUMNS))
        self.table.setHorizontalHeaderLabels(list(COLUMNS))
        self.table.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        self.table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.verticalHeader().setVisible(False)
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.table.setMinimumHeight(160)
        self.pair_button = PushButton(text="Before / after", tooltip="baseline | follow-up | difference (µm)")
        self.ps_method = ComboBox(label="PS method", choices=PS_METHOD_CHOICES, value=rec.ps_method)
        self.integrator = ComboBox(label="integrator", choices=INTEGRATOR_CHOICES, value=rec.integrator)
        self.correction = ComboBox(label="correction method", choices=sorted(CORRECTION_METHODS),
                                   value=corr.method)
        self.rerun_button = PushButton(text="Re-run selected",
                                       tooltip="this acquisition with the settings above, then its pairs")
        self.progress = ProgressBar(min=0, max=100, value=0)
        self.status, self.error = Label(value=""), Label(value="")
        self.error.native.setStyleSheet("color: #e05050")
        for label in (self.summary, self.status, self.error):
            label.native.setWordWrap(True)
        layout = scrolled_layout(self)
        layout.addWidget(Container(widgets=[self.folder, self.manifest, self.open_button, self.summary]).native)
        layout.addWidget(self.table)
        layout.addWidget(Container(widgets=[self.pair_button, self.ps_method, self.integrator, self.correction,
                                            self.rerun_button, self.progress, self.status, self.error]).native)
        layout.addStretch(1)
        self.open_button.changed.connect(self.open)
        self.table.itemSelectionChanged.connect(self._on_selected)
        self.pair_button.changed.connect(self.show_before_after)
        self.rerun_button.changed.connect(self.rerun)
        self._update_enabled()

    # ------------------------------------------------------------------ the study
    def open(self, *_) -> None:
        """Read the study folder (and manifest) into the table; the settings editor takes the study's."""
        from ..study.browse import open_study

        self.error.value = ""
        folder = _path(self.folder)
        if folder is None:
            self._show_error("Study folder: choose the folder `skinps study run` wrote")
            return
        try:
            self.view = open_study(folder, manifest=_path(self.manifest))
        except (SkinpsError, OSError) as exc:
            self._show_error(f"Study folder: {exc}")
            return
        s = self.view.settings
        self.ps_method.value = s.reconstruction.ps_method
        self.integrator.value = s.reconstruction.integrator
        self.correction.value = s.correction.method
        self._fill()

    def _fill(self) -> None:
        view = self.view
        selected = self.selected_row()
        self.table.blockSignals(True)
        self.table.setRowCount(len(view.rows))
        for i, r in enumerate(view.rows):
            values = (r.subject_id, r.zone, r.visit, r.group, r.status + (" (baseline)" if r.baseline else ""),
                      r.reason)
            for j, v in enumerate(values):
                item = QTableWidgetItem(v)
                item.setToolTip(r.reason or r.label)
                if r.status in _STATUS_COLOURS and j == COLUMNS.index("status"):
                    item.setForeground(QColor(_STATUS_COLOURS[r.status]))
                self.table.setItem(i, j, item)
        self.table.blockSignals(False)
        counts = ", ".join(f"{view.count(s)} {s}" for s in ("done", "failed", "pending", "changed"))
        where = "" if view.manifest is not None else " (no manifest: acquisitions cannot be opened or re-run)"
        self.summary.value = f"{view.study_dir.name}: {len(view.rows)} acquisitions, {counts}{where}"
        if selected is not None:
            self.table.selectRow(next(i for i, r in enumerate(view.rows) if r.key == selected.key))
        self._update_enabled()

    def selected_row(self):
        """The selected :class:`~napari_skinps.study.browse.StudyRow` (None: none)."""
        rows = self.table.selectionModel().selectedRows() if self.view is not None else []
        return self.view.rows[rows[0].row()] if rows and rows[0].row() < len(self.view.rows) else None

    def _on_selected(self) -> None:
        row = self.selected_row()
        self._update_enabled()
        if row is not None:
            self.show_row(row)

    def show_row(self, row) -> list:
        """Show ``row``'s acquisition and results as layers."""
        self.error.value = ""
        try:
            layers = add_or_update_layers(self.viewer, row_layers(row), owner=row.label)
        except (SkinpsError, OSError) as exc:
            self._show_error(f"{row.label}: {exc}")
            return []
        if layers:
            show_scale_bar(self.viewer)
        self.status.value = f"{row.label}: {row.status}" + (f" ({row.reason})" if row.reason else "")
        return layers

    def show_before_after(self, *_) -> list:
        """The selected row's pair: baseline | follow-up | difference (µm)."""
        row = self.selected_row()
        if row is None:
            return []
        self.error.value = ""
        try:
            layers = add_or_update_layers(self.viewer, before_after_layers(self.view, row))
        except (SkinpsError, OSError) as exc:
            self._show_error(str(exc))
            return []
        for ly in self.viewer.layers:  # only the comparison stays in sight
            ly.visible = ly in layers
        self.viewer.reset_view()
        show_scale_bar(self.viewer)
        return layers

    # ------------------------------------------------------------------ re-run
    def settings(self):
        """The study's settings with this dock's PS method, integrator and correction method."""
        return edited_settings(self.view.settings, ps_method=self.ps_method.value,
                               integrator=self.integrator.value, correction_method=self.correction.value)

    def rerun(self, *_) -> None:
        """Re-run the selected acquisition (thread worker), then its pairs; the table is read again."""
        from napari.qt.threading import create_worker

        row = self.selected_row()
        if row is None or self.worker is not None:
            return
        try:
            settings = self.settings()
        except SkinpsError as exc:
            self._show_error(f"settings: {exc}")
            return
        worker = create_worker(rerun_job, self.view, row, settings, progress=self._report, _ignore_errors=True)
        self._start(worker, self._on_rerun, f"re-running {row.label}…", busy=False)

    def _on_rerun(self, result) -> None:
        self.outcome, self.view = result
        self._fill()
        o = self.outcome
        if o.status == "failed":
            self._show_error(f"{'/'.join(o.row)}: {o.reason}")
            self.status.value = "failed"
            return
        pairs = "; ".join(f"pair {p} {s}" + (f": {why}" if why else "") for p, s, why in o.pairs)
        self.status.value = f"{'/'.join(o.row)} re-run in {o.seconds:.1f} s" + (f"; {pairs}" if pairs else "")

    def _update_enabled(self) -> None:
        row = self.selected_row()
        idle = self.worker is None
        self.open_button.enabled = idle
        self.pair_button.enabled = row is not None
        self.rerun_button.enabled = idle and row is not None and row.manifest_row is not None
