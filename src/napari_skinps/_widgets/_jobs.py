"""What the dock runs off the GUI thread, and the text it shows (Qt-free; no napari import either).

Public objects
--------------
reconstruct_job  reconstruct, build the layer-data tuples, evaluate against ground truth.
load_job         read an acquisition and build its layer-data tuples.
Cancelled        raised by a :func:`cancellable` progress callback once cancellation was asked for.
cancellable      wrap a progress callback so the work stops at its next progress report.
"""

from __future__ import annotations

from ..errors import SkinpsError
from .._napari.layers import acquisition_layers

__all__ = ["Cancelled", "cancellable", "load_job", "reconstruct_job"]


class Cancelled(SkinpsError):
    """The user cancelled the running job (nothing is added to the viewer)."""


def cancellable(progress, cancel_event):
    """A progress callback that raises :class:`Cancelled` once ``cancel_event`` (a ``threading.Event``) is set.

    The pipeline reports progress between its steps (per channel: PS, gradients, integration), so a job stops
    at the next step boundary; a step already running finishes first.
    """

    def report(message: str, fraction: float) -> None:
        if cancel_event.is_set():
            raise Cancelled("cancelled")
        if progress is not None:
            progress(message, fraction)

    return report


def reconstruct_job(acq, settings, *, progress=None):
    """Everything the dock runs off the GUI thread (Qt-free): reconstruct, build the layers, evaluate.

    ``settings`` is a :class:`~napari_skinps.reconstruction.pipeline.ReconstructionSettings`, the object
    ``skinps reconstruct`` builds from its options.

    Returns ``(reconstruction, layer_data, errors)``; ``errors`` is :func:`~napari_skinps.reconstruction.pipeline.evaluate`'s
    dict, or ``{"_failed": message}`` when the evaluation raised (the reconstruction is still shown).
    """
    from .._napari.layers import reconstruction_layers
    from ..reconstruction.pipeline import evaluate, reconstruct

    rec = reconstruct(acq, settings, progress=progress)
    if progress is not None:
        progress("preparing layers", 1.0)
    layer_data = reconstruction_layers(rec)
    try:
        errors = evaluate(rec)
    except Exception as exc:  # noqa: BLE001 (an evaluation problem must not hide the result)
        errors = {"_failed": f"evaluation against ground truth failed: {exc}"}
    return rec, layer_data, errors


def load_job(path):
    """Read an acquisition and build its layers (Qt-free, off the GUI thread): ``(acquisition, layer_data)``."""
    from .._napari.reader import display_name
    from ..io.native import load_acquisition

    acq = load_acquisition(path)
    return acq, acquisition_layers(acq, name=display_name(acq, path))
