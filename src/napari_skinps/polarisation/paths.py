"""Which images a polarised acquisition is reconstructed from (the choice ``reconstruct`` makes by default).

A polarised acquisition holds, per LED, an image with the analyser parallel to the LED's polariser and one
crossed to it (:func:`~napari_skinps.polarisation.separation.polariser_pairs`). Photometric stereo can use:

- ``"crossed"``: the crossed images only — the depolarised (diffuse) light, without the specular highlights
  that bend Lambertian normals toward the light;
- ``"total"``: parallel + crossed per LED, what the camera would see without an analyser;
- ``"parallel"``: the parallel images only (diffuse/2 + all the specular);
- ``"mixed"``: every image as stored, parallel and crossed side by side with repeated light directions (what
  ``reconstruct`` did before the choice existed: close to ``"total"``).

The default, :data:`DEFAULT_POLARISED_IMAGES` = ``"crossed"``, is what the independent polarised bench shows
best (``docs/polarisation-evidence.md``, Mitsuba 3 renders: least squares on the crossed images has the
lowest error of the Lambertian paths on every scene and is within 1.2× of the best of all the paths measured,
shape from specular included). Acquisitions without both analyser states are used as they are.

Public objects
--------------
POLARISED_IMAGES          the choices, in order
DEFAULT_POLARISED_IMAGES  the default and :data:`DEFAULT_REASON`, the reason reports give
is_polarised              whether an acquisition holds parallel and crossed images
polarised_images          the acquisition made of the chosen images
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..acquisition import Acquisition
from .separation import PolarisationError, polariser_pairs

__all__ = ["DEFAULT_POLARISED_IMAGES", "DEFAULT_REASON", "POLARISED_IMAGES", "is_polarised", "polarised_images"]

POLARISED_IMAGES = ("crossed", "total", "parallel", "mixed")
DEFAULT_POLARISED_IMAGES = "crossed"
DEFAULT_REASON = ("crossed (diffuse-only) images: the lowest error of the photometric-stereo paths on every "
                  "scene of the independent polarised bench (docs/polarisation-evidence.md)")


def is_polarised(acq: Acquisition) -> bool:
    """True when ``acq`` has images in both the "parallel" and the "crossed" analyser state."""
    return acq.polariser is not None and {"parallel", "crossed"} <= set(acq.polariser)


def polarised_images(acq: Acquisition, images: str = DEFAULT_POLARISED_IMAGES) -> Acquisition:
    """The acquisition of the images ``images`` names (one of :data:`POLARISED_IMAGES`), one image per LED.

    ``"crossed"`` and ``"parallel"`` keep the stored images (dtype, light intensities, saturation level);
    ``"total"`` is the float32 sum of the pair's normalised images (light intensity and exposure divided out),
    an observation saturated in either image of the pair is set to 0 (PS rejects dark observations);
    ``"mixed"`` returns ``acq`` itself. Not polarised: ``acq`` itself.

    Raises
    ------
    PolarisationError
        Unknown ``images``, or parallel and crossed images that do not pair up by light.
    """
    if images not in POLARISED_IMAGES:
        raise PolarisationError(f"polarised images {images!r} unknown; choose one of {list(POLARISED_IMAGES)}")
    if images == "mixed" or not is_polarised(acq):
        return acq
    pairs = polariser_pairs(acq)
    ip = [p for p, _ in pairs]
    ic = [c for _, c in pairs]
    extra = {**acq.metadata.extra, "polarised_images": images, "polariser_pairs": [list(p) for p in pairs]}
    md = replace(acq.metadata, extra=extra)
    if images in ("crossed", "parallel"):
        idx = ic if images == "crossed" else ip
        li = None if acq.light_intensities is None else acq.light_intensities[idx]
        return Acquisition(acq.images[idx], acq.channels, acq.light_dirs[idx], light_intensities=li,
                           exposure_times_s=acq.exposure_times_s, pixel_size_mm=acq.pixel_size_mm, mask=acq.mask,
                           polariser=images, metadata=md, ground_truth=acq.ground_truth,
                           saturation_level=acq.saturation_level)
    stacks = []
    for ch in acq.channels:
        s = acq.normalised_stack(ch)
        total = s[ip] + s[ic]
        sat = acq.saturated(ch)
        if sat is not None:
            total[sat[ip] | sat[ic]] = 0.0
        stacks.append(total)
    return Acquisition(np.stack(stacks, axis=-1).astype(np.float32), acq.channels, acq.light_dirs[ip],
                       pixel_size_mm=acq.pixel_size_mm, mask=acq.mask, polariser="none", metadata=md,
                       ground_truth=acq.ground_truth)
