"""napari writers: acquisitions as ``.skinps.tif``, height maps as float32 TIFF with the pixel size.

``write_acquisition`` takes the image layers of one acquisition (the ones the reader made: the
:class:`~napari_skinps.acquisition.Acquisition` is in ``metadata["skinps_acquisition"]``) and optionally one
labels layer, which becomes the acquisition's mask (so a mask painted in napari is saved with the images).
Raw acquisitions are never overwritten: an existing file is refused (``FileExistsError``).

When the layers cannot be written (no acquisition among them, a 3D "height"), the writers warn with the reason
and return an empty list — napari turns a ``ValueError`` from a writer into "not a valid writer" and would
hide the reason.

``write_height`` takes one 2D image layer (a ``"height <channel>"`` layer of the dock) and writes it with
:func:`napari_skinps.io.native.write_height_tiff`: float32 (NaN kept), the TIFF resolution tags in pixels per
centimetre and a JSON description ``{"unit": ..., "pixel_size_mm": ..., "channel": ...}``, atomically (a
temporary file beside ``path`` moved into place, so a failed write never leaves a truncated file). It passes
``overwrite=True``: napari's save dialog has already asked "replace?" before it calls a writer, so refusing
here would only turn the user's confirmed choice into an error. A height map is derived data and can be
recomputed; the raw acquisition, which cannot, is never overwritten (see above).
"""

from __future__ import annotations

import warnings

import numpy as np

from .layers import ACQUISITION_KEY, CHANNEL_KEY, KIND_KEY

__all__ = ["write_acquisition", "write_height"]


def _refuse(message: str) -> list[str]:
    warnings.warn(message, UserWarning, stacklevel=3)
    return []


def write_acquisition(path: str, layer_data: list[tuple]) -> list[str]:
    """Write the acquisition shown by the given layers to ``path`` (``.skinps.tif``); returns ``[path]``."""
    from ..io.native import write_acquisition as _write

    acqs = {}
    mask = None
    for data, meta, layer_type in layer_data:
        acq = (meta.get("metadata") or {}).get(ACQUISITION_KEY)
        if layer_type == "image" and acq is not None:
            acqs[id(acq)] = acq
        elif layer_type == "labels":
            if mask is not None:
                return _refuse("write_acquisition: select at most one labels layer (it becomes the mask)")
            mask = np.asarray(data)
    if not acqs:
        return _refuse("write_acquisition: none of the selected image layers holds a napari-skinps "
                       "acquisition (open one with the napari-skinps reader first)")
    if len(acqs) > 1:
        return _refuse(f"write_acquisition: the selected layers hold {len(acqs)} different acquisitions; "
                       "select the layers of one acquisition")
    acq = next(iter(acqs.values()))
    if mask is not None:
        if mask.shape != acq.shape:
            return _refuse(f"write_acquisition: labels layer is {mask.shape} but the images are {acq.shape}")
        acq = acq.replace(mask=mask > 0)
    return [str(_write(acq, path))]


def write_height(path: str, data, meta: dict) -> list[str]:
    """Write one 2D image layer as a float32 TIFF with its pixel size, atomically; returns ``[path]``."""
    from ..io.native import write_height_tiff

    height = np.asarray(data, dtype=np.float32)
    if height.ndim != 2:
        return _refuse(f"write_height: expected a 2D height layer, got data of shape {height.shape}")
    md = meta.get("metadata") or {}
    if md.get(KIND_KEY) not in (None, "height", "true_height"):
        return _refuse(f"write_height: layer {meta.get('name')!r} is a {md.get(KIND_KEY)!r} layer, not a height")
    px = md.get("pixel_size_mm")
    # overwrite=True: napari asks "replace?" in its save dialog before calling a writer (see module docstring)
    write_height_tiff(path, height, pixel_size_mm=px, unit=md.get("unit"), overwrite=True,
                      extra={"channel": md.get(CHANNEL_KEY)})
    return [path]
