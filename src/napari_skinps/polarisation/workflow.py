"""The polarisation stage as one Qt-free run, shared by ``skinps polarisation`` and the Polarisation dock.

Separation (thesis eq. 5.1), the Umov table and fits over named ROIs, and optionally shape from specular
(thesis §5.6) per channel, with the Torrance–Sparrow lobe chosen as :data:`LOBE_SOURCES` says. The command
runs :func:`run_polarisation` and writes :func:`write_polarisation`; the dock runs :func:`run_polarisation`
without shape from specular, then :func:`specular_channel` for the channel picked.

Public objects
--------------
LOBE_SOURCES           registry: where the Torrance–Sparrow lobe comes from (``key -> description``).
PolarisationSettings   what to compute: channels, shape from specular (model, lobe, lights, integrator).
SpecularChannel        shape from specular of one channel: the SpecularShape, its height, the lobe used.
PolarisationResult     separation, Umov table rows and fits, ROIs and their warnings, SpecularChannels.
run_polarisation       acquisition + settings (+ ROIs) → PolarisationResult.
specular_channel       shape from specular of one channel of a separation.
umov_summary           one line per channel fit (``P ≈ a/albedo + b``), weak fits marked.
polarisation_report    the ``report.json`` content of a result.
check_polarisation_output, write_polarisation
                       refuse an output folder that would lose data; write the output folder atomically.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..roi import roi_masks
from .separation import PolarisationError, PolarisationSeparation, separate_acquisition
from .skin_specular import TorranceSparrowFit, read_specular_table, skin_specular_params, specular_lobe
from .specular_shape import LIGHT_MODES, SPECULAR_MODELS, SpecularShape, shape_from_specular, specular_height
from .umov import dop_table, umov_fit, write_dop_table

__all__ = ["LOBE_SOURCES", "UMOV_WEAK_R2", "PolarisationResult", "PolarisationSettings", "SpecularChannel",
           "check_polarisation_output", "polarisation_report", "run_polarisation", "specular_channel",
           "umov_summary", "write_polarisation"]

#: Where the Torrance–Sparrow lobe of shape from specular comes from (other models use their defaults).
LOBE_SOURCES = {
    "default": "default lobe (amplitude fitted)",
    "fit": "fit ρs, m to these images",
    "table": "specular table row",
}
#: Below this R² the per-pixel fit P ≈ a/albedo + b is reported as weak.
UMOV_WEAK_R2 = 0.2
#: ``command`` of the report: what marks a folder as a previous polarisation output.
COMMAND = "skinps polarisation"

#: progress callback: (message, fraction done in [0, 1])
Progress = Callable[[str, float], None]


@dataclass(frozen=True)
class PolarisationSettings:
    """What :func:`run_polarisation` computes.

    Parameters
    ----------
    channels : "all" or tuple of str
        Stored channels to separate.
    shape_from_specular : bool
        Also recover normals and height from the specular images (thesis §5.6).
    model : str
        One of :data:`~napari_skinps.polarisation.specular_shape.SPECULAR_MODELS`.
    lobe : str
        Torrance–Sparrow lobe, a key of :data:`LOBE_SOURCES`: the built-in default, a fit of ρs and m to the
        images (near-flat skin; its amplitude is then kept), or a row of a specular table. The model scale is
        fitted with the default lobe and a table's lobe (:func:`shape_from_specular` ``fit_scale``).
    specular_table : str or path, optional
        CSV of lobes by skin type (``skinps specular-table``) for ``lobe="table"``; default the built-in table.
    skin_type : str, optional
        Row of that table (needed unless it has one row).
    lights : str
        One of :data:`~napari_skinps.polarisation.specular_shape.LIGHT_MODES`.
    integrator : str
        Normal integration method (:data:`napari_skinps.reconstruction.integration.INTEGRATORS`).

    Raises
    ------
    PolarisationError
        An unknown name (the message lists the valid ones), a table or skin type without ``lobe="table"``, a
        lobe other than the default with another model, or a skin type the table lacks (checked here, before
        any work).
    """

    channels: str | tuple = "all"
    shape_from_specular: bool = False
    model: str = "torrance_sparrow"
    lobe: str = "default"
    specular_table: str | None = None
    skin_type: str | None = None
    lights: str = "all"
    integrator: str = "dct"

    def __post_init__(self):
        from ..reconstruction.integration import INTEGRATORS

        if not isinstance(self.channels, str):
            object.__setattr__(self, "channels", tuple(dict.fromkeys(self.channels)))
        if self.specular_table is not None:
            object.__setattr__(self, "specular_table", str(self.specular_table))
        for name, valid in (("model", SPECULAR_MODELS), ("lobe", tuple(LOBE_SOURCES)), ("lights", LIGHT_MODES),
                            ("integrator", tuple(sorted(INTEGRATORS)))):
            if getattr(self, name) not in valid:
                raise PolarisationError(f"{name} {getattr(self, name)!r} is unknown; valid: {', '.join(valid)}")
        if self.lobe != "table" and (self.specular_table is not None or self.skin_type is not None):
            raise PolarisationError(f"a specular table and skin type choose lobe 'table', not {self.lobe!r}")
        if self.lobe != "default" and self.model != "torrance_sparrow":
            raise PolarisationError(f"lobe {self.lobe!r} is a Torrance–Sparrow lobe; model is {self.model!r}")
        if self.lobe == "table":
            skin_specular_params(self.skin_type, table=self.table)  # an unknown skin type fails now

    @functools.cached_property
    def table(self):
        """The :class:`~napari_skinps.polarisation.skin_specular.SpecularTable` read from ``specular_table``
        (None: the built-in table)."""
        return None if self.specular_table is None else read_specular_table(self.specular_table)


@dataclass(frozen=True, eq=False)
class SpecularChannel:
    """Shape from specular of one channel.

    Parameters
    ----------
    channel : str
    shape : SpecularShape
    height : (H, W) float32 ndarray
        mm with a pixel size, else pixels; NaN outside the mask.
    params : dataclass
        The model parameters used (the lobe).
    fit : TorranceSparrowFit, optional
        The lobe's fit to the images (``lobe="fit"``).
    """

    channel: str
    shape: SpecularShape
    height: np.ndarray
    params: object
    fit: TorranceSparrowFit | None = None

    def info(self) -> dict:
        """The channel's record in ``report.json``."""
        res = self.shape
        out = {"model_scale": res.scale, "specular_evidence_fraction": float(res.evidence[res.mask].mean()),
               "median_residual": float(np.nanmedian(res.residual))}
        if self.fit is not None:
            f = self.fit
            out["fit"] = {"rho_s": f.params.rho_s, "m": f.params.m, "eta": f.params.eta,
                          "relative_rmse": f.relative_rmse, "r2": f.r2, "success": f.success}
        return out

    def lobe_text(self) -> str:
        """``"lobe ρs …, m …"`` (and the fit's R²) for Torrance–Sparrow, else ``""``."""
        if self.shape.model != "torrance_sparrow":
            return ""
        fitted = f" (fitted, R² {self.fit.r2:.2f})" if self.fit is not None else ""
        return f"lobe ρs {self.params.rho_s:.4g}, m {self.params.m:.3f}{fitted}"


@dataclass(frozen=True, eq=False)
class PolarisationResult:
    """Result of :func:`run_polarisation`.

    Parameters
    ----------
    settings : PolarisationSettings
    separation : PolarisationSeparation
    rows : list of DopRow
        The Umov table (per light, region, channel).
    umov : dict of str → UmovFit
        ``P ≈ a/albedo + b`` per channel, over the union of the ROIs (default the whole image).
    rois : tuple of ROI
    roi_warnings : tuple of str
        ROIs clipped to the image.
    shapes : dict of str → SpecularChannel
        With ``settings.shape_from_specular``, every channel.
    """

    settings: PolarisationSettings
    separation: PolarisationSeparation
    rows: list
    umov: dict
    rois: tuple = ()
    roi_warnings: tuple = ()
    shapes: dict = field(default_factory=dict)


def specular_channel(sep: PolarisationSeparation, channel: str, settings: PolarisationSettings) -> SpecularChannel:
    """Shape from specular (thesis §5.6) of one channel, with the model and lobe of ``settings``.

    Raises
    ------
    PolarisationError
        The channel was not separated, or the lobe fit failed (its values are never used).
    """
    if channel not in sep.channels:
        raise PolarisationError(f"channel {channel!r} was not separated; separated: {', '.join(sep.channels)}")
    c = sep.channels.index(channel)
    S, D, mask = sep.specular[..., c], sep.diffuse[..., c], sep.source.mask
    params, fit = None, None
    if settings.model == "torrance_sparrow":
        try:
            params, fit = specular_lobe(S, sep.light_dirs, diffuse=D, mask=mask, fit=settings.lobe == "fit",
                                        skin_type=settings.skin_type, table=settings.table)
        except PolarisationError as exc:
            raise PolarisationError(f"{channel} channel: {exc}") from None
    res = shape_from_specular(S, D, sep.light_dirs, model=settings.model, params=params, mask=mask,
                              lights=settings.lights, fit_scale=fit is None)  # a fitted lobe keeps its amplitude
    height = specular_height(res, pixel_size_mm=sep.source.pixel_size_mm, method=settings.integrator)
    if params is None:
        from ..reflectance import reflectance_model

        params = reflectance_model(settings.model).params_type()
    return SpecularChannel(channel, res, height, params, fit)


def run_polarisation(acq, settings: PolarisationSettings | None = None, *, rois=None,
                     progress: Progress | None = None) -> PolarisationResult:
    """Separate an acquisition with parallel and crossed images, tabulate P, fit Umov, and shape from specular.

    Parameters
    ----------
    acq : Acquisition
        With ``polariser`` states (:func:`~napari_skinps.polarisation.separation.polariser_pairs`).
    settings : PolarisationSettings, optional
    rois : sequence of ROI, optional
        Named regions of the Umov table (:mod:`napari_skinps.roi`; clipped to the image with a warning);
        default the whole image. The Umov fit uses their union.
    progress : callable(message, fraction), optional

    Returns
    -------
    PolarisationResult
    """
    settings = PolarisationSettings() if settings is None else settings
    say = progress or (lambda message, fraction: None)
    rois = tuple(rois or ())
    masks, warnings = roi_masks(rois, acq.shape) if rois else (None, [])
    say("separating specular and diffuse light (thesis eq. 5.1)", 0.0)
    sep = separate_acquisition(acq, channels=settings.channels)
    rows = dop_table(sep, rois=masks)
    say("fitting P = a/albedo + b per channel", 0.2)
    fits = umov_fit(sep, mask=None if masks is None else np.any(list(masks.values()), axis=0))
    shapes = {}
    if settings.shape_from_specular:
        for i, ch in enumerate(sep.channels):
            say(f"{ch}: shape from specular ({settings.model})", 0.3 + 0.7 * i / len(sep.channels))
            shapes[ch] = specular_channel(sep, ch, settings)
            if shapes[ch].fit is not None:
                say(f"{ch}: {shapes[ch].lobe_text()}", 0.3 + 0.7 * (i + 1) / len(sep.channels))
    return PolarisationResult(settings, sep, rows, fits, rois, tuple(warnings), shapes)


def umov_summary(fits: dict) -> list[str]:
    """One line per channel: mean P and ``P ≈ a/albedo + b (R²)``; a fit below :data:`UMOV_WEAK_R2` is marked."""
    weak = ("  — weak: the albedo varies too little over these pixels to show the Umov relation; compare regions "
            "or subjects (the table)")
    return [f"{ch}: mean P {f.mean_dop:.3f}, P ≈ {f.a:.4g}/albedo {'−' if f.b < 0 else '+'} {abs(f.b):.4f} "
            f"(R² {f.r2:.3f})"
            + ("" if f.r2 >= UMOV_WEAK_R2 else weak) for ch, f in fits.items()]


def polarisation_report(result: PolarisationResult, *, source) -> dict:
    """The ``report.json`` of :func:`write_polarisation` (source, pairs, invalid fractions, fits, settings)."""
    from .. import __version__
    from ..io.privacy import export_path  # the export policy: the file name, not the user's absolute path

    sep, s = result.separation, result.settings
    ps = sep.source.pixel_size_mm
    report = {"command": COMMAND, "software": {"napari-skinps": __version__}, "source": export_path(source),
              "channels": list(sep.channels), "pairs": [list(p) for p in sep.pairs],
              "invalid_fractions": sep.fractions, "rois": [r.to_dict(ps) for r in result.rois],
              "umov_fit": {ch: dataclasses.asdict(f) for ch, f in result.umov.items()}}
    if s.shape_from_specular:
        report["shape_from_specular"] = {
            "model": s.model, "lobe": s.lobe, "lights": s.lights, "integrator": s.integrator,
            "specular_table": s.specular_table, "skin_type": s.skin_type,
            "channels": {ch: sc.info() for ch, sc in result.shapes.items()}}
    return report


def _not_a_polarisation_output(folder: Path) -> str | None:
    try:
        ours = json.loads((folder / "report.json").read_text()).get("command") == COMMAND
    except (OSError, ValueError, AttributeError):
        ours = False
    return None if ours else f"no '{COMMAND}' report.json in it"


def _folder_args(overwrite: bool, source) -> dict:
    return dict(overwrite=overwrite, inputs=[] if source is None else [source],
                not_ours=_not_a_polarisation_output, what=f"'{COMMAND}'")


def check_polarisation_output(out_dir, *, overwrite: bool = False, source=None) -> Path:
    """Refuse an output folder that would lose data, before any work
    (:func:`napari_skinps.io.output.check_output_folder`; only a previous polarisation output is replaced)."""
    from ..io.output import check_output_folder

    return check_output_folder(out_dir, **_folder_args(overwrite, source))


def write_polarisation(result: PolarisationResult, out_dir, *, source, overwrite: bool = False) -> Path:
    """Write the output folder of ``skinps polarisation`` atomically (:func:`napari_skinps.io.output.output_folder`).

    Layout: ``specular.skinps.tif``, ``diffuse.skinps.tif`` (separated acquisitions), ``dop_<channel>.tif``
    ((K, H, W) float32 P, NaN where invalid), ``umov_table.csv`` / ``.md``, ``report.json``
    (:func:`polarisation_report`, strict JSON) and with shape from specular ``height_<channel>.tif``,
    ``normals_<channel>.npy``. Returns the folder.
    """
    import tifffile

    from ..io.jsonio import json_text
    from ..io.native import write_acquisition, write_height_tiff
    from ..io.output import output_folder

    sep, ps = result.separation, result.separation.source.pixel_size_mm
    text = json_text(polarisation_report(result, source=source))  # built first: a bad value writes nothing
    with output_folder(out_dir, **_folder_args(overwrite, source)) as tmp:
        write_acquisition(sep.specular_acquisition(), tmp / "specular.skinps.tif")
        write_acquisition(sep.diffuse_acquisition(), tmp / "diffuse.skinps.tif")
        for c, ch in enumerate(sep.channels):
            tifffile.imwrite(tmp / f"dop_{ch}.tif", sep.dop[..., c], photometric="minisblack",
                             metadata={"quantity": "degree of polarisation", "channel": ch})
        write_dop_table(result.rows, tmp, title=f"Umov table: {Path(source).name}")
        for ch, sc in result.shapes.items():
            write_height_tiff(tmp / f"height_{ch}.tif", sc.height, pixel_size_mm=ps,
                              extra={"method": f"shape from specular ({sc.shape.model})", "channel": ch})
            np.save(tmp / f"normals_{ch}.npy", sc.shape.normals)
        (tmp / "report.json").write_text(text, encoding="utf-8")
    return Path(out_dir)
