"""The reference-validation stage end to end, Qt-free: what ``skinps validate`` and the "Validation" dock both run.

Public objects
--------------
ValidationSettings   frozen record: reference pixel size override, coarse method, ICP variant, lateral scale,
                     channels; ``register_options()`` what :func:`~napari_skinps.validation.registration.register`
                     gets.
reference_scale      the one rule for the reference's pixel size: the override if set, else the file's
                     (defined beside the reader, :mod:`napari_skinps.validation.reference_io`).
run_validation       our heights {method: {channel: height}} + a reference (file or loaded) -> SubjectValidation.
validate_folder      one reconstruction folder (+ corrected heights) against one reference file.
run_study            every subject of a manifest -> ValidationTable and the per-subject results.
COARSE_CHOICES, ICP_CHOICES   the registries' names the user chooses from (markers are chosen by giving them).

Scale rules. The reference's pixel size is ``ValidationSettings.reference_pixel_size_mm`` when set (the CLI's
``--reference-pixel-size-mm``, the dock's "reference px", a manifest's ``reference_pixel_size_mm`` column), else
the one stored in the file; a reference with neither is refused. A lateral scale is estimated only by the
point-to-plane ICP (point-to-point is rigid), and only when ``with_scale``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import InputNotFoundError
from .metrics import ValidationError
from .reference import SubjectValidation, ValidationTable, validate_against_reference
from .reference_io import CORRECTED_CHANNEL, read_manifest, read_markers, read_reference, reference_scale
from .registration import COARSE_METHODS, ICP_METHODS, RegistrationError

__all__ = ["COARSE_CHOICES", "ICP_CHOICES", "ValidationSettings", "reference_scale", "run_study", "run_validation",
           "validate_folder"]

#: coarse methods without markers ("markers" is used whenever marker pairs are given).
COARSE_CHOICES = tuple(m for m in COARSE_METHODS if m != "markers")
ICP_CHOICES = tuple(ICP_METHODS)


@dataclass(frozen=True)
class ValidationSettings:
    """How a reconstruction is registered onto and compared with a reference.

    Parameters
    ----------
    reference_pixel_size_mm : float or None
        Supplies or overrides the reference's pixel size, mm (None: the file's; module docstring).
    coarse : str
        Coarse registration without markers (:data:`COARSE_CHOICES`; default ``"auto"``).
    icp : str
        ICP variant (:data:`ICP_CHOICES`; default ``"point_to_plane"``).
    with_scale : bool
        Estimate a lateral scale (point-to-plane ICP only).
    channels : tuple of str or None
        PS channels of a reconstruction folder to compare (None: all).
    reference_height_unit : str or None
        Unit of a plain reference TIFF's heights that carries none (one of
        :data:`napari_skinps.io.imagefile.HEIGHT_UNITS`; the CLI's ``--height-unit``). Files that say their unit
        (ours, ImageJ ``vunit``, X3P) are read in it.

    Raises
    ------
    ValidationError
        An unknown method or a non-positive pixel size (names the field and the valid choices).
    """

    reference_pixel_size_mm: float | None = None
    coarse: str = "auto"
    icp: str = "point_to_plane"
    with_scale: bool = True
    channels: tuple | None = None
    reference_height_unit: str | None = None

    def __post_init__(self):
        from ..io.imagefile import HEIGHT_UNITS

        if self.reference_height_unit is not None and self.reference_height_unit not in HEIGHT_UNITS:
            raise ValidationError(f"reference_height_unit must be one of {', '.join(HEIGHT_UNITS)}, got "
                                  f"{self.reference_height_unit!r}", setting="reference_height_unit")
        px = self.reference_pixel_size_mm
        if px is not None and not (isinstance(px, (int, float)) and not isinstance(px, bool) and np.isfinite(px)
                                   and px > 0):
            raise ValidationError(f"reference_pixel_size_mm must be a positive number of mm or None, got {px!r}",
                                  setting="reference_pixel_size_mm")
        for name, value, valid in (("coarse", self.coarse, COARSE_CHOICES), ("icp", self.icp, ICP_CHOICES)):
            if value not in valid:
                raise ValidationError(f"{name} must be one of {', '.join(valid)}, got {value!r}")
        if self.channels is not None:
            object.__setattr__(self, "channels", tuple(self.channels))

    def register_options(self, markers=None) -> dict:
        """Keyword arguments of :func:`~napari_skinps.validation.registration.register` (markers replace the
        coarse method)."""
        opts = {"icp": self.icp, "with_scale": self.with_scale and self.icp == "point_to_plane"}
        if markers is None:
            opts["coarse"] = self.coarse
        return opts


def run_validation(heights: dict, reference, *, pixel_size_mm: float,
                   settings: ValidationSettings = ValidationSettings(), markers=None, register_on=None,
                   subject_id: str = "", group: str = "", progress=None) -> SubjectValidation:
    """Register a reference onto our heights and compare every height with it.

    Parameters
    ----------
    heights : dict
        ``{method: {channel: (H, W) height mm}}`` on our grid (``"ps"`` = the channel heights).
    reference : path-like or (ndarray, float or None)
        A reference file (:func:`~napari_skinps.validation.reference_io.read_reference`) or a loaded
        ``(height, pixel size stored with it)``; the pixel size follows :func:`reference_scale`.
    pixel_size_mm : float
        Our pixel size, mm.
    settings : ValidationSettings
    markers : path-like or (ref (N, 2), ours (N, 2)), optional
        Marker pairs (mm) for the coarse step (a CSV file: :func:`~napari_skinps.validation.reference_io.
        read_markers`).
    register_on : (method, channel), optional
        The height registered (default ``("ps", "red")`` when present, else the first).
    subject_id, group : str
    progress : callable ``(message, fraction)``, optional

    Returns
    -------
    SubjectValidation
    """
    if isinstance(reference, tuple):
        ref, file_px = reference
        rps = reference_scale(file_px, settings.reference_pixel_size_mm)
    else:
        ref, rps = read_reference(reference, pixel_size_mm=settings.reference_pixel_size_mm,
                                  height_unit=settings.reference_height_unit)
    if markers is not None and not isinstance(markers, tuple):
        markers = read_markers(markers)
    return validate_against_reference(
        heights, ref, pixel_size_mm=pixel_size_mm, reference_pixel_size_mm=rps, register_on=register_on,
        subject_id=subject_id, group=group, progress=progress, markers=markers,
        **settings.register_options(markers))


def _corrected_height(name: str, path: Path, shape) -> np.ndarray:
    from ..io.native import read_height_tiff

    if path.is_dir():  # a `skinps correct` output folder
        path = path / "height_corrected.tif"
    if not path.is_file():
        raise InputNotFoundError(f"{path}: no corrected height {name!r} there")
    h, _px, _unit = read_height_tiff(path)
    if h.shape != tuple(shape):
        raise ValidationError(f"{path}: corrected height {name!r} is {h.shape}, the reconstruction is {tuple(shape)}")
    return h


def validate_folder(recon_dir, reference, *, settings: ValidationSettings = ValidationSettings(),
                    corrected: dict | None = None, include_ps: bool = True, markers=None, subject_id: str = "",
                    group: str = "", progress=None) -> SubjectValidation:
    """Validate one reconstruction folder against one reference file (what ``skinps validate`` runs).

    Parameters
    ----------
    recon_dir : path-like
        A reconstruction output folder (:func:`napari_skinps.io.results.read_reconstruction`).
    reference : path-like
        Reference height file.
    settings : ValidationSettings
        ``channels`` picks the folder's channels.
    corrected : dict of str to path-like, optional
        ``{method: height TIFF or a ``skinps correct`` output folder}`` corrected heights on our grid (compared
        as channel ``"corrected"``).
    include_ps : bool
        Compare the PS channel heights (method ``"ps"``).
    markers, progress
        As :func:`run_validation`.
    subject_id, group : str
        Row labels (default subject: the folder's metadata subject ID, else its name).
    """
    from ..io.results import read_reconstruction

    rec = read_reconstruction(recon_dir, channels=settings.channels)
    if rec.pixel_size_mm is None:
        raise ValidationError(f"{recon_dir}: the reconstruction has no pixel size; validation works in mm")
    heights = {"ps": dict(rec.heights)} if include_ps else {}
    for name, path in (corrected or {}).items():
        heights[name] = {CORRECTED_CHANNEL: _corrected_height(name, Path(path), rec.shape)}
    if not heights:
        raise ValidationError("nothing to validate: include the PS heights or pass corrected heights")
    register_on = ("ps", "red") if include_ps and "red" in rec.heights else None
    return run_validation(heights, reference, pixel_size_mm=rec.pixel_size_mm, settings=settings, markers=markers,
                          register_on=register_on, group=group, progress=progress,
                          subject_id=subject_id or rec.metadata.subject_id or Path(recon_dir).name)


def run_study(manifest, *, settings: ValidationSettings = ValidationSettings(), progress=None):
    """Validate every subject of a manifest: ``(ValidationTable, [SubjectValidation, ...])``.

    A manifest's ``reference_pixel_size_mm`` overrides ``settings.reference_pixel_size_mm`` for its subject. A
    subject whose registration does not converge raises (its ID in the message): no table is built on it.
    """
    entries = read_manifest(manifest)
    results = []
    for i, e in enumerate(entries):
        if progress is not None:
            progress(f"subject {e.subject_id} ({i + 1}/{len(entries)})", i / len(entries))
        own = settings if e.reference_pixel_size_mm is None else replace(
            settings, reference_pixel_size_mm=e.reference_pixel_size_mm)
        try:
            results.append(validate_folder(e.recon_dir, e.reference, settings=own, corrected=e.corrected,
                                           markers=e.markers, subject_id=e.subject_id, group=e.group))
        except ValidationError as exc:
            raise ValidationError(f"subject {e.subject_id}: {exc}", setting=exc.setting) from None
        except RegistrationError as exc:
            raise RegistrationError(f"subject {e.subject_id}: {exc}") from None
    return ValidationTable(tuple(r for res in results for r in res.rows())), results
