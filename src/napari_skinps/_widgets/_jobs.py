"""What the dock runs off the GUI thread, and the text it shows (Qt-free; no napari import either).

Public objects
--------------
reconstruct_steps  the dock's worker: reconstruct, build the layers and yield them, then evaluate (generator).
reconstruct_job  the same in one call: ``(reconstruction, layer_data, errors)``.
load_job         read an acquisition and build its layer-data tuples.
Cancelled        raised by a :func:`cancellable` progress callback once cancellation was asked for.
cancellable      wrap a progress callback so the work stops at its next progress report.
"""

from __future__ import annotations

import time

from ..errors import SkinpsError
from .._napari.layers import acquisition_layers

__all__ = ["Cancelled", "cancellable", "load_job", "reconstruct_job", "reconstruct_steps"]

#: seconds the evaluation waits for the dock to say the layers are drawn (a closed dock never says so).
SHOWN_TIMEOUT_S = 30.0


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


def reconstruct_steps(acq, settings, *, progress=None, shown=None, in_3d=False):
    """The Reconstruction dock's worker body (Qt-free generator): layers first, the ground-truth errors after.

    ``settings`` is a :class:`~napari_skinps.reconstruction.pipeline.ReconstructionSettings`, the object
    ``skinps reconstruct`` builds from its options.

    Yields ``(reconstruction, layer_data, surface, timings)`` per batch of layers (``surface``: the Surface
    tuple, shown in 3D only, or None): first what makes the picture, with ``{"reconstruction": s, "worker": s}``
    (the pipeline's own total and this job's time up to that yield) — in 2D the relief, opaque and on top
    (:func:`~napari_skinps._napari.layers.reconstruction_layers` ``part="top"``, with the albedo where the relief
    has unknown pixels), then the visible layers under it and the Surface (``part="below"``); in 3D (``in_3d``) the
    visible layers and the Surface at once — then the hidden layers (``part="hidden"``; ``timings`` None after
    the first batch). After the first batch it waits until ``shown`` (a ``threading.Event``, set by the dock
    when that batch is drawn) is set or :data:`SHOWN_TIMEOUT_S` passed, so that the GUI thread creates and draws
    those layers (~0.1 s each) without competing with this thread; at the end it evaluates and returns
    :func:`~napari_skinps.reconstruction.pipeline.evaluate`'s dict, or ``{"_failed": message}`` when the
    evaluation raised (the reconstruction is still shown).
    """
    from .._napari.layers import reconstruction_layers, reconstruction_surface
    from ..reconstruction.pipeline import evaluate, reconstruct

    t0 = time.perf_counter()
    rec = reconstruct(acq, settings, progress=progress)
    if progress is not None:
        progress("preparing layers", 1.0)
    first = reconstruction_layers(rec, part="shown" if in_3d else "top")
    surface = reconstruction_surface(rec, albedo=first[0][0]) if in_3d else None
    yield rec, first, surface, {"reconstruction": rec.timings_s.get("total", 0.0), "worker": time.perf_counter() - t0}
    if shown is not None:  # the GUI thread creates and draws the first layers meanwhile: leave it the CPU
        shown.wait(SHOWN_TIMEOUT_S)
    if not in_3d:
        below = reconstruction_layers(rec, part="below")
        albedo = next(data for data, kw, _ in (*first, *below) if kw["name"] == "albedo")
        yield rec, below, reconstruction_surface(rec, albedo=albedo), None
    yield rec, reconstruction_layers(rec, part="hidden"), None, None
    try:
        return evaluate(rec)
    except Exception as exc:  # noqa: BLE001 (an evaluation problem must not hide the result)
        return {"_failed": f"evaluation against ground truth failed: {exc}"}


def reconstruct_job(acq, settings, *, progress=None):
    """:func:`reconstruct_steps` in one call: ``(reconstruction, all layers + [surface], errors)``."""
    steps = reconstruct_steps(acq, settings, progress=progress)
    layers, surface, rec = [], None, None
    while True:
        try:
            rec, layer_data, batch_surface, _ = next(steps)
        except StopIteration as done:  # the generator's return value
            return rec, [*layers, surface], done.value
        layers += layer_data
        surface = batch_surface or surface


def load_job(path):
    """Read an acquisition and build its layers (Qt-free, off the GUI thread): ``(acquisition, layer_data)``."""
    from .._napari.reader import display_name
    from ..io.native import load_acquisition

    acq = load_acquisition(path)
    return acq, acquisition_layers(acq, name=display_name(acq, path))
