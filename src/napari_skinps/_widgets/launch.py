"""Open napari on an acquisition with the Reconstruction dock (used by ``skinps view`` and ``skinps demo --napari``)."""

from __future__ import annotations

__all__ = ["open_viewer"]


def open_viewer(acq, *, run: bool = True, integrator: str | None = None, ps_method: str | None = None,
                robust: bool = False, open_3d: bool = False, show: bool = True):
    """A napari viewer showing ``acq``, the Reconstruction dock docked, optionally already reconstructing.

    ``integrator`` and ``ps_method`` set the dock's choices (default: those of
    :class:`~napari_skinps.reconstruction.pipeline.ReconstructionSettings`; ``robust=True`` is
    ``ps_method="robust"``). When ``run``, the dock's reconstruction starts in its worker thread and, once its
    layers are shown, napari switches to 3D, where the dock shows the Surface of the height (tilted); with
    ``open_3d`` the PyVista window of the height opens too. The scale bar is on (in mm). Returns
    ``(viewer, dock)``; the caller runs ``napari.run()``.
    """
    import napari

    from .._napari.layers import acquisition_layers
    from ..reconstruction.pipeline import ReconstructionSettings
    from ._layer_update import add_or_update_layers, show_scale_bar

    chosen = {k: v for k, v in (("integrator", integrator), ("ps_method", ps_method)) if v is not None}
    settings = ReconstructionSettings(robust=robust, **chosen)  # validated before napari opens; defaults filled in
    viewer = napari.Viewer(title=f"napari-skinps — {acq.metadata.subject_id or 'acquisition'}", show=show)
    add_or_update_layers(viewer, acquisition_layers(acq))
    show_scale_bar(viewer)
    _, dock = viewer.window.add_plugin_dock_widget("napari-skinps", "Reconstruction")
    dock.integrator.value = settings.integrator
    dock.ps_method.value = settings.ps_method
    if run:
        dock.run()
        if dock.worker is not None:
            def _shown(*_):  # after the dock's own handler (connected first) added the layers
                viewer.dims.ndisplay = 3  # the dock's Surface layer: the relief in napari's own 3D view
                if open_3d:
                    dock.open_3d_view()

            dock.worker.yielded.connect(_shown)
    return viewer, dock
