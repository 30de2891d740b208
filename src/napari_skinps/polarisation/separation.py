"""Diffuse/specular separation and degree of polarisation from parallel and crossed analyser images.

With a linear polariser on every LED and an analyser on the camera, light reflected once at the skin surface
keeps the incident polarisation while light scattered under the skin or bounced between facets is depolarised
(thesis §5.2). Per thesis eq. 5.1, with ``S`` the single-reflection (specular) part and ``M`` the multiply
scattered (diffuse) part::

    I_par = S + M/2,   I_per = M/2   →   S = I_par − I_per,   D = M = 2·I_per,
    P = (I_par − I_per) / (I_par + I_per) = S / (S + M)

Measured images are noisy, so the separation is noise-aware: ``S`` is clipped at 0 (a crossed image brighter
than the parallel one within the noise is 0 specular), and pixels that are dark (``I_par + I_per`` at or below a
black level) or saturated in either image are invalid (NaN ``P``, 0 ``S`` and ``D``); the fractions of dark,
saturated and negative-beyond-noise pixels are reported. A stack where the parallel image is darker than the
crossed one beyond the noise on many pixels is an error (the analyser states are probably swapped).

Public objects
--------------
separate                 arrays: parallel + crossed → specular, diffuse, P, valid mask, invalid fractions
separate_acquisition     Acquisition with "parallel"/"crossed" images → per light and channel maps + Acquisitions
polariser_pairs          indices of the (parallel, crossed) image pairs of an acquisition, matched by light
Separation               result record of :func:`separate`
PolarisationSeparation   result record of :func:`separate_acquisition`
PolarisationError        bad input (a ``ValueError``)

References
----------
.. [Soh] A. Sohaib, thesis, §5.2, eq. 5.1 (the separation and P).
.. [Ghosh08] A. Ghosh et al., "Practical modeling and acquisition of layered facial reflectance", ACM TOG 27(5),
   139 (2008), doi:10.1145/1409060.1409092 (cross/parallel polarisation difference imaging of faces).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import SkinpsError
from ..acquisition import Acquisition

__all__ = [
    "PolarisationError",
    "PolarisationSeparation",
    "Separation",
    "polariser_pairs",
    "separate",
    "separate_acquisition",
]

#: Cosine above which two light directions are taken as the same LED (0.03° apart).
_SAME_LIGHT_COS = 1.0 - 1e-7


class PolarisationError(SkinpsError, ValueError):
    """Polarisation input is invalid; the message names the argument and the offending value."""


@dataclass(frozen=True, eq=False)
class Separation:
    """Result of :func:`separate` (any leading shape ``(...)``, typically ``(K, H, W)``).

    Parameters
    ----------
    specular : (...) float32 ndarray
        ``S = max(0, I_par − I_per)``, image units; 0 where invalid.
    diffuse : (...) float32 ndarray
        ``D = 2·I_per``, image units; 0 where invalid.
    dop : (...) float32 ndarray
        Degree of polarisation ``P = S / (I_par + I_per)`` in [0, 1]; NaN where invalid.
    valid : (...) bool ndarray
        Neither dark nor saturated.
    fractions : dict
        ``{"dark", "saturated", "negative", "invalid"}``: fractions of the input pixels (within ``mask``) that
        are dark, saturated in either image, have ``I_par < I_per`` beyond the noise tolerance, or are invalid
        (dark or saturated).
    """

    specular: np.ndarray
    diffuse: np.ndarray
    dop: np.ndarray
    valid: np.ndarray
    fractions: dict = field(default_factory=dict)


def separate(parallel, crossed, *, saturated=None, mask=None, black_level: float = 0.0,
             noise_tolerance: float = 0.05, noise_floor: float = 0.0,
             max_negative_fraction: float = 0.25) -> Separation:
    """Specular, diffuse and degree of polarisation from parallel and crossed images (thesis eq. 5.1).

    Parameters
    ----------
    parallel, crossed : (...) array_like, float
        Linear images with the analyser parallel and crossed to the LED polariser, same shape, same units
        (e.g. :meth:`Acquisition.normalised_stack`), finite.
    saturated : (...) bool array_like, optional
        Observations saturated in *either* image (they are invalid).
    mask : bool array_like broadcastable to the images, optional
        Pixels to analyse; fractions are over these. Default all.
    black_level : float
        A pixel is dark (invalid) where ``I_par + I_per <= black_level`` (image units, ≥ 0).
    noise_tolerance : float
        Relative noise tolerance: ``I_per − I_par > noise_tolerance·(I_par + I_per) + noise_floor`` counts as
        "negative beyond noise".
    noise_floor : float
        Absolute noise tolerance (image units, ≥ 0), e.g. 3 quantisation steps.
    max_negative_fraction : float
        Raise if more than this fraction of the valid pixels is negative beyond noise.

    Returns
    -------
    Separation

    Raises
    ------
    PolarisationError
        Shapes differ, NaN/inf values, bad tolerances, or the parallel images are darker than the crossed ones
        beyond the noise on more than ``max_negative_fraction`` of the valid pixels (states swapped?).

    Examples
    --------
    >>> sep = separate(np.array([0.5, 0.3]), np.array([0.2, 0.3]))
    >>> [np.round(a.astype(float), 3).tolist() for a in (sep.specular, sep.diffuse, sep.dop)]
    [[0.3, 0.0], [0.4, 0.6], [0.429, 0.0]]
    """
    i_par = np.asarray(parallel, dtype=np.float32)
    i_per = np.asarray(crossed, dtype=np.float32)
    if i_par.shape != i_per.shape:
        raise PolarisationError(f"parallel {i_par.shape} and crossed {i_per.shape} images must have the same shape")
    for name, a in (("parallel", i_par), ("crossed", i_per)):
        if not np.all(np.isfinite(a)):
            raise PolarisationError(f"{name} images contain NaN or inf; mask those pixels instead")
    for name, v in (("black_level", black_level), ("noise_tolerance", noise_tolerance),
                    ("noise_floor", noise_floor)):
        if not (np.isfinite(v) and v >= 0):
            raise PolarisationError(f"{name} must be finite and >= 0, got {v}")
    if not 0 <= max_negative_fraction <= 1:
        raise PolarisationError(f"max_negative_fraction must be in [0, 1], got {max_negative_fraction}")
    region = np.ones(i_par.shape, bool) if mask is None else np.broadcast_to(np.asarray(mask, bool), i_par.shape)
    sat = np.zeros(i_par.shape, bool) if saturated is None else np.broadcast_to(np.asarray(saturated, bool),
                                                                                  i_par.shape)
    total = i_par + i_per
    dark = total <= np.float32(black_level)
    valid = region & ~dark & ~sat
    diff = i_par - i_per
    negative = valid & (-diff > np.float32(noise_tolerance) * total + np.float32(noise_floor))
    n_region = max(int(region.sum()), 1)
    n_valid = int(valid.sum())
    neg_frac_valid = float(negative.sum()) / max(n_valid, 1)
    if n_valid and neg_frac_valid > max_negative_fraction:
        raise PolarisationError(
            f"the parallel images are darker than the crossed ones beyond the noise on {100 * neg_frac_valid:.0f} % "
            f"of the valid pixels (limit {100 * max_negative_fraction:.0f} %); check that the analyser states "
            "'parallel' and 'crossed' are not swapped")
    spec = np.where(valid, np.maximum(diff, 0), 0).astype(np.float32)
    diffuse = np.where(valid, 2 * i_per, 0).astype(np.float32)
    with np.errstate(invalid="ignore", divide="ignore"):
        dop = np.where(valid, np.clip(spec / total, 0, 1), np.nan).astype(np.float32)
    fractions = {
        "dark": float((dark & region).sum()) / n_region,
        "saturated": float((sat & region).sum()) / n_region,
        "negative": float(negative.sum()) / n_region,
        "invalid": float((region & ~valid).sum()) / n_region,
    }
    return Separation(specular=spec, diffuse=diffuse, dop=dop, valid=valid, fractions=fractions)


def polariser_pairs(acq: Acquisition) -> list[tuple[int, int]]:
    """Indices ``(i_parallel, i_crossed)`` of the images of one LED under both analyser states.

    Images are matched by light direction (same LED: directions within 0.03°), in the order of the parallel
    images.

    Raises
    ------
    PolarisationError
        The acquisition has no polariser states, or a parallel image has no crossed partner (or vice versa).
    """
    if acq.polariser is None:
        raise PolarisationError(
            "acquisition has no polariser states; set Acquisition.polariser to 'parallel'/'crossed' per image")
    par = [i for i, s in enumerate(acq.polariser) if s == "parallel"]
    cro = [i for i, s in enumerate(acq.polariser) if s == "crossed"]
    if not par or not cro:
        raise PolarisationError(
            f"acquisition needs images with both analyser states; it has {len(par)} 'parallel' and {len(cro)} "
            f"'crossed' (states: {sorted(set(acq.polariser))})")
    L = acq.light_dirs
    pairs, used = [], set()
    for i in par:
        match = [j for j in cro if j not in used and float(L[i] @ L[j]) >= _SAME_LIGHT_COS]
        if not match:
            raise PolarisationError(
                f"parallel image {i} (light {np.round(L[i], 4).tolist()}) has no crossed image under the same light")
        used.add(match[0])
        pairs.append((i, match[0]))
    left = sorted(set(cro) - used)
    if left:
        raise PolarisationError(f"crossed image(s) {left} have no parallel image under the same light")
    return pairs


@dataclass(frozen=True, eq=False)
class PolarisationSeparation:
    """Result of :func:`separate_acquisition` for ``K`` lights and ``C`` channels.

    Parameters
    ----------
    specular, diffuse : (K, H, W, C) float32 ndarray
        Specular ``S`` and diffuse ``D`` images (linear, divided by light intensity and exposure).
    dop : (K, H, W, C) float32 ndarray
        Degree of polarisation per light and channel, NaN where invalid.
    valid : (K, H, W, C) bool ndarray
    light_dirs : (K, 3) float64 ndarray
    channels : tuple of str
    fractions : dict
        ``{channel: {"dark", "saturated", "negative", "invalid"}}`` over all lights.
    pairs : list of (int, int)
        Source image indices (parallel, crossed) per light.
    source : Acquisition
        The input acquisition.
    """

    specular: np.ndarray
    diffuse: np.ndarray
    dop: np.ndarray
    valid: np.ndarray
    light_dirs: np.ndarray
    channels: tuple
    fractions: dict
    pairs: list
    source: Acquisition

    @property
    def diffuse_specular(self) -> np.ndarray:
        """(K, H, W, C) float32: ``S + D = I_par + I_per``, what the camera sees without an analyser."""
        return self.specular + self.diffuse

    def _acquisition(self, images: np.ndarray, what: str) -> Acquisition:
        src = self.source
        md = src.metadata
        extra = {**md.extra, "polarisation_component": what, "polariser_pairs": [list(p) for p in self.pairs]}
        md = replace(md, extra=extra)  # replace, not a rebuild: an old file's ID read as stored is kept
        return Acquisition(images=images.astype(np.float32), channels=self.channels, light_dirs=self.light_dirs,
                           pixel_size_mm=src.pixel_size_mm, mask=src.mask, polariser="none", metadata=md,
                           ground_truth=src.ground_truth)

    def specular_acquisition(self) -> Acquisition:
        """The specular images as an Acquisition (float32, polariser ``"none"``, same pixel size and mask)."""
        return self._acquisition(self.specular, "specular")

    def diffuse_acquisition(self) -> Acquisition:
        """The diffuse images ``D = 2 I_per`` as an Acquisition."""
        return self._acquisition(self.diffuse, "diffuse")

    def diffuse_specular_acquisition(self) -> Acquisition:
        """``I_par + I_per`` as an Acquisition (the diffuse+specular images of thesis §5.4)."""
        return self._acquisition(self.diffuse_specular, "diffuse+specular")


def separate_acquisition(acq: Acquisition, *, channels="all", black_level: float | None = None,
                         saturation_fraction: float = 0.98, noise_tolerance: float = 0.05,
                         max_negative_fraction: float = 0.25) -> PolarisationSeparation:
    """Separate every light and channel of an acquisition holding parallel and crossed images.

    Parameters
    ----------
    acq : Acquisition
        ``polariser`` gives ``"parallel"`` or ``"crossed"`` per image; each LED appears once in each state
        (:func:`polariser_pairs`).
    channels : "all", str or sequence of str
        Stored channels to separate.
    black_level : float, optional
        Dark threshold on ``I_par + I_per`` in normalised image units. Default: 2 quantisation steps of the
        raw images (``2 / saturation_level`` divided by the light intensity × exposure) for integer images,
        0 for float images.
    saturation_fraction : float
        Raw value ≥ this × saturation level is saturated (:meth:`Acquisition.saturated`).
    noise_tolerance, max_negative_fraction
        As :func:`separate`; the absolute noise floor is 2 quantisation steps for integer images.

    Returns
    -------
    PolarisationSeparation
    """
    pairs = polariser_pairs(acq)
    chans = acq.resolve_channels(channels)
    stored = [c for c in chans if c in acq.channels]
    if len(stored) != len(chans):
        raise PolarisationError(f"separate stored channels only; {sorted(set(chans) - set(stored))} are derived")
    ip = np.array([p for p, _ in pairs])
    ic = np.array([c for _, c in pairs])
    K, (H, W), C = len(pairs), acq.shape, len(chans)
    out = {k: np.empty((K, H, W, C), dt) for k, dt in
           (("specular", np.float32), ("diffuse", np.float32), ("dop", np.float32), ("valid", bool))}
    fractions = {}
    for c, ch in enumerate(chans):
        stack = acq.normalised_stack(ch)
        sat = acq.saturated(ch, fraction=saturation_fraction)
        sat_pair = None if sat is None else (sat[ip] | sat[ic])
        step = 0.0
        if acq.images.dtype.kind == "u":
            raw = acq.raw_stack(ch)[ip].astype(np.float32)
            norm = stack[ip]
            with np.errstate(invalid="ignore", divide="ignore"):
                ratio = np.nanmedian(np.where(raw > 0, norm / raw, np.nan))  # normalised units per count
            step = float(ratio) if np.isfinite(ratio) else 0.0
        bl = 2 * step if black_level is None else float(black_level)
        sep = separate(stack[ip], stack[ic], saturated=sat_pair,
                       mask=None if acq.mask is None else acq.mask[None], black_level=bl,
                       noise_tolerance=noise_tolerance, noise_floor=2 * step,
                       max_negative_fraction=max_negative_fraction)
        out["specular"][..., c], out["diffuse"][..., c] = sep.specular, sep.diffuse
        out["dop"][..., c], out["valid"][..., c] = sep.dop, sep.valid
        fractions[ch] = sep.fractions
    return PolarisationSeparation(light_dirs=acq.light_dirs[ip].copy(), channels=tuple(chans), fractions=fractions,
                                  pairs=pairs, source=acq, **out)
