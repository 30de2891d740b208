"""What the plugin's docks share for running a library call in a napari thread worker, and for teardown.

``WorkerDockMixin`` expects the dock to have magicgui ``status`` and ``error`` labels, a ``progress`` bar and an
``_update_enabled()`` method; ``_start`` shows the progress bar as busy (for library calls that report no
progress; ``busy=False`` for those that do), routes the result to a callback and an exception to the error label. ``_report`` relays a
library call's ``progress(message, fraction)`` from the worker thread to the dock's ``_relay.progress`` signal, and
``_on_progress`` (connected to it) shows it. ``disconnect_quietly``
disconnects a callback from a napari event or Qt signal that may already be gone.
"""

from __future__ import annotations

__all__ = ["WorkerDockMixin", "disconnect_quietly"]


def disconnect_quietly(emitter, callback) -> None:
    """``emitter.disconnect(callback)``, ignoring an emitter or connection that no longer exists."""
    try:
        emitter.disconnect(callback)
    except (RuntimeError, ValueError, TypeError):
        pass


class WorkerDockMixin:
    """Start one worker at a time; show busy / done / failed in the dock."""

    worker = None

    def _start(self, worker, on_returned, message: str, *, busy: bool = True) -> None:
        self.error.value = ""
        self.status.value = message
        self.progress.max = 0 if busy else 100  # 0: busy indicator
        self.progress.value = 0
        self.worker = worker
        worker.returned.connect(on_returned)
        worker.errored.connect(self._on_error)
        worker.finished.connect(self._on_finished)
        self._update_enabled()
        worker.start()

    def _report(self, message: str, fraction: float) -> None:  # called in the worker thread
        try:
            self._relay.progress.emit(message, float(fraction))
        except RuntimeError:  # the dock was closed meanwhile
            pass

    def _on_progress(self, message: str, fraction: float) -> None:
        self.status.value = message
        self.progress.value = int(round(100 * min(max(fraction, 0.0), 1.0)))

    def _on_error(self, exc: Exception) -> None:
        # napari's worker also posts the exception as an error notification
        self._show_error(f"{type(exc).__name__}: {exc}")
        self.status.value = "failed"

    def _show_error(self, message: str) -> None:
        self.error.value = message

    def _on_finished(self) -> None:
        self.worker = None
        self.progress.max = 100
        stopped = self.status.value == "failed" or self.status.value.startswith("cancelled")
        self.progress.value = 0 if stopped else 100
        self._update_enabled()
