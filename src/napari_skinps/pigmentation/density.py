"""The albedo a chromophore analysis starts from, its valid pixels, and its optical density.

Public objects
--------------
AlbedoInput      per-pixel red, green, blue albedo (colour-corrected when possible), valid mask, pixel size, notes.
albedo_input     read it from a reconstruction (in memory, saved folder or its path).
optical_density  ``−ln ρ`` per channel, NaN outside the mask.
low_pass_density Gaussian low-pass of the density inside the mask (camera noise).
remove_interreflection  the maps without the colour shift interreflection leaves in the PS albedo.

Valid pixels (all channels): inside every channel's photometric-stereo mask (≥ 3 usable lights), albedo > 0
and finite, and, with ``exclude_rejected``, no observation rejected as shadow or saturated highlight (the PS
``n_lights`` below the most any pixel used): the albedo of such a pixel rests on fewer lights, and a cast shadow
or a highlight left in the others biases it.

Colour correction: the calibration's ColorChecker CCM is never applied to the images photometric stereo
uses (it mixes the channels' shading, :mod:`napari_skinps.calibration.file`), so it is applied here, to the
albedo (H, W, 3), when the reconstruction's calibration holds one: the albedo is then in the chart's linear
sRGB. A linear CCM (the default "Cheung 2004" with 3 terms) commutes with the albedo's overall scale; a
polynomial one does not, and assumes the albedo is in the units the chart photograph was.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import PigmentationError

__all__ = ["AlbedoInput", "albedo_input", "low_pass_density", "optical_density", "remove_interreflection"]

RGB = ("red", "green", "blue")


@dataclass(frozen=True, eq=False)
class AlbedoInput:
    """What the analysis runs on.

    Attributes
    ----------
    albedo : (H, W, 3) float32 ndarray
        Red, green, blue albedo (0 outside ``mask``).
    mask : (H, W) bool ndarray
        Valid pixels (module docstring).
    pixel_size_mm : float or None
    source : str or None
        The folder read, or None for an in-memory reconstruction.
    colour_corrected : bool
        The ColorChecker matrix was applied, here or (the calibration's ``"colour_correction"`` step) to the
        images photometric stereo used: the albedo is in the chart's linear sRGB reflectance.
    excluded : dict
        Pixels left out and why: ``"ps_mask"``, ``"shadow_or_highlight"``, ``"albedo"`` (≤ 0 after correction).
    notes : list of str
        E.g. a calibration named but not found.
    """

    albedo: np.ndarray
    mask: np.ndarray
    pixel_size_mm: float | None
    source: str | None = None
    colour_corrected: bool = False
    excluded: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)


def _per_channel(rec):
    """``(albedo dict, ps masks dict, n_lights dict or None, pixel size, source, calibration record)``."""
    from ..interreflection.correction import albedo_from_reconstruction

    if isinstance(rec, (str, os.PathLike)):
        from ..io.results import read_reconstruction

        rec = read_reconstruction(rec)
    missing = [c for c in RGB if c not in rec.channels]
    where = str(getattr(rec, "path", "the reconstruction"))
    if missing:
        raise PigmentationError(f"{where}: no {', '.join(missing)} channel; chromophore maps need red, green and "
                                f"blue (it has {', '.join(rec.channels) or 'none'})")
    if hasattr(rec, "masks"):  # a saved folder
        import tifffile

        albedo = albedo_from_reconstruction(rec)
        if albedo is None:
            raise PigmentationError(f"{where}: no red/green/blue albedo.tif; reconstruct again to write them")
        files = [rec.path / c / "n_lights.tif" for c in RGB]
        n_lights = {c: tifffile.imread(f) for c, f in zip(RGB, files)} if all(f.is_file() for f in files) else None
        return (albedo, {c: rec.masks[c] for c in RGB}, n_lights, rec.pixel_size_mm, str(Path(rec.path).resolve()),
                rec.report.get("calibration"))
    return ({c: np.asarray(rec[c].albedo, np.float32) for c in RGB}, {c: rec[c].mask for c in RGB},
            {c: rec[c].normal_map.n_lights for c in RGB}, rec.pixel_size_mm, None,
            rec.acquisition.metadata.extra.get("calibration_applied"))


def _colour_correction(record, source, calibration):
    """``(ColourCorrection or None, note or None)``: an explicit ``calibration`` (path or Calibration), else the
    one the reconstruction's calibration record names, unless its CCM was already applied to the images."""
    from ..calibration.file import Calibration, read_calibration

    if calibration is None:
        if not record or "colour_correction" in (record.get("steps") or ()):
            return None, None  # no calibration, or the images (hence the albedo) are colour-corrected already
        ref = record.get("reference") or ""
        candidates = [Path(ref)] + ([Path(source).parent / Path(ref).name] if source else [])
        found = next((p for p in candidates if ref and p.is_file()), None)
        if found is None:
            return None, (f"the reconstruction's calibration {ref!r} was not found: the albedo is not colour-"
                          "corrected (pass the calibration file to use its ColorChecker matrix)") if ref else None
        calibration = found
    cal = calibration if isinstance(calibration, Calibration) else read_calibration(calibration)
    return cal.colour_correction, None


def albedo_input(reconstruction, *, exclude_rejected: bool = True, colour_correction: bool = True,
                 calibration=None) -> AlbedoInput:
    """The red, green, blue albedo and valid pixels of a reconstruction.

    Parameters
    ----------
    reconstruction : Reconstruction, SavedReconstruction or path
        In memory (:func:`~napari_skinps.reconstruction.pipeline.reconstruct`) or a ``skinps reconstruct``
        output folder; needs red, green and blue.
    exclude_rejected : bool
        Leave out pixels where PS rejected an observation (shadow, highlight).
    colour_correction : bool
        Apply the ColorChecker matrix of the calibration when there is one (module docstring).
    calibration : path or Calibration, optional
        The calibration whose matrix to apply (default: the one the reconstruction records).

    Raises
    ------
    PigmentationError
        A channel or the albedo missing, shapes that disagree, no valid pixel.
    """
    albedo, masks, n_lights, ps, source, record = _per_channel(reconstruction)
    where = source or "the reconstruction"
    shapes = {np.shape(albedo[c]) for c in RGB} | {np.shape(masks[c]) for c in RGB}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise PigmentationError(f"{where}: the red, green and blue albedo and masks must be one (H, W) shape, got "
                                f"{sorted(shapes)}")
    ps_mask = np.logical_and.reduce([np.asarray(masks[c], bool) for c in RGB])
    mask = ps_mask.copy()
    for c in RGB:  # per channel (H, W): no (H, W, 3) temporaries
        a = np.asarray(albedo[c])
        mask &= (a > 0) & (a < np.inf)
    excluded = {"ps_mask": int((~ps_mask).sum())}
    if exclude_rejected and n_lights is not None:
        most = max(int(np.asarray(n_lights[c]).max()) for c in RGB)  # every light (outside the PS mask: 0)
        full = np.logical_and.reduce([np.asarray(n_lights[c]) >= most for c in RGB])
        excluded["shadow_or_highlight"] = int((mask & ~full).sum())
        mask &= full
    rho = np.stack([albedo[c] for c in RGB], axis=-1).astype(np.float32, copy=False)
    # the calibration put the ColorChecker matrix into the images already (hence into the albedo)
    corrected = calibration is None and bool(record) and "colour_correction" in (record.get("steps") or ())
    notes = []
    if colour_correction and not corrected:
        ccm, note = _colour_correction(record, source, calibration)
        if note:
            notes.append(note)
        if ccm is not None:
            from ..calibration.colour_correction import apply_colour_correction

            out = np.zeros_like(rho)
            out[mask] = apply_colour_correction(rho[mask], ccm).astype(np.float32)
            rho, corrected = out, True
            ok = mask & (rho > 0).all(axis=-1)
            excluded["albedo"] = int((mask & ~ok).sum())
            mask = ok
    if not mask.any():
        raise PigmentationError(f"{where}: no valid pixel (inside the PS masks, albedo > 0"
                                + (", no shadow or highlight rejected" if exclude_rejected else "") + ")")
    rho = np.where(mask[..., None], rho, np.float32(0))
    return AlbedoInput(rho, mask, ps, source, corrected, excluded, notes)


def optical_density(albedo, mask=None, *, planes: bool = False):
    """``−ln ρ`` per channel, float32, NaN outside ``mask`` (default: where every channel is > 0 and finite).

    Returns (H, W, 3), or with ``planes`` a list of three contiguous (H, W) planes (what the analysis projects:
    three planes times a (3, 3) matrix is ~3× faster than an ``(N, 3) @ (3, 3)`` product).
    """
    rho = np.asarray(albedo, dtype=np.float32)
    if rho.ndim != 3 or rho.shape[-1] != 3:
        raise PigmentationError(f"albedo must be (H, W, 3) red, green, blue, got shape {rho.shape}")
    ok = (rho > 0).all(axis=-1) & np.isfinite(rho).all(axis=-1) if mask is None else np.asarray(mask, bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = [-np.log(np.where(ok, rho[..., c], np.float32(np.nan))) for c in range(3)]
    return out if planes else np.stack(out, axis=-1)


def low_pass_density(planes, mask, sigma_px: float):
    """Gaussian low-pass (σ ``sigma_px``) of each (H, W) density plane over the ``mask`` pixels only:
    ``G*(p·w) / G*w`` (normalised convolution, Knutsson & Westin, CVPR 1993), so nothing from outside the mask
    (NaN there) leaks in; NaN stays outside. ``sigma_px`` 0 returns ``planes``.

    Why: camera noise is white and the 2×2 unmixing amplifies it (the chromophore directions are 20–30° apart),
    while melanin and blood vary over many pixels (and subsurface scattering blurs them in real skin anyway).
    """
    if sigma_px <= 0:
        return planes
    from scipy.ndimage import gaussian_filter

    norm = gaussian_filter(mask.astype(np.float32), sigma_px, truncate=3.0)
    scale = np.where(mask, np.float32(1) / np.maximum(norm, np.float32(1e-6)), np.float32(np.nan))
    return [gaussian_filter(np.where(mask, p, np.float32(0)), sigma_px, truncate=3.0) * scale for p in planes]


def remove_interreflection(od, maps: dict, unmix, samples) -> tuple[np.ndarray, np.ndarray, dict]:
    """Melanin and haemoglobin maps without the colour shift of one-bounce interreflection.

    Light that bounced once off the wrinkle walls raises the PS albedo by a factor ``1 + k·ρ_c`` per channel
    (the wall's albedo is the pixel's, to first order; k ≥ 0 is the geometry's form factor): the density
    shifts by ``−k·ρ`` (``ln(1 + x) ≈ x``), a direction that is *not* grey (1, 1, 1) and whose plane part lies
    within ~10° of melanin's (ρ is largest in red, melanin absorbs least there), so it reads as less melanin
    in grooves. Its grey part ``−k·ρ·(1, 1, 1)/√3`` is in the grey map: the part of the grey map the two
    pigments do not explain, ``g = grey − (a·melanin + b·haemoglobin + c)`` (a, b, c least squares over
    ``samples``: pigment and geometry are independent), is read as ``−k·Σρ/√3``; ``k·ρ`` is then added back
    to the density and unmixed. Assumes the grey error PS leaves is interreflection (specular and shadow
    residues give other directions) and that the channels share one reflectance scale (equal light per
    channel, or the ColorChecker matrix applied): an unknown gain per channel tilts ρ. k comes out per
    pixel, from the colour alone (not from the relief).

    Parameters
    ----------
    od : list of three (H, W) float32
        Red, green, blue optical density (NaN outside the mask).
    maps : dict
        ``"melanin"``, ``"haemoglobin"`` and ``"residual"`` (the grey part ``OD·(1, 1, 1)/√3``) (H, W).
    unmix : (2, 3) ndarray
        OD → (melanin, haemoglobin).
    samples : (N,) int ndarray
        Flat indices of valid pixels to fit a, b, c on.

    Returns
    -------
    melanin, haemoglobin : (H, W) float32
    fit : dict
        a, b, c and the RMS of g (OD).
    """
    mel, hb, grey = maps["melanin"], maps["haemoglobin"], maps["residual"]
    design = np.stack([mel.ravel()[samples], hb.ravel()[samples], np.ones(len(samples))], -1).astype(np.float64)
    (a, b, c), *_ = np.linalg.lstsq(design, grey.ravel()[samples].astype(np.float64), rcond=None)
    g = grey - np.float32(a) * mel - np.float32(b) * hb - np.float32(c)
    g_rms = float(np.sqrt(np.mean(g.ravel()[samples].astype(np.float64) ** 2)))
    rho = [np.exp(-o) for o in od]  # the albedo's scale cancels: only its colour (direction) is used
    # k·ρ_c = −g·√3·ρ_c / Σρ; its unmixing is Σ_c unmix[:, c]·k·ρ_c
    k = g * (np.float32(-np.sqrt(3.0)) / (rho[0] + rho[1] + rho[2]))
    u = np.asarray(unmix, np.float32)
    shift = [k * (u[i, 0] * rho[0] + u[i, 1] * rho[1] + u[i, 2] * rho[2]) for i in range(2)]
    return mel + shift[0], hb + shift[1], {"grey_per_melanin": round(float(a), 6),
                                           "grey_per_haemoglobin": round(float(b), 6),
                                           "grey_offset": round(float(c), 6),
                                           "unexplained_grey_rms_od": round(g_rms, 6)}
