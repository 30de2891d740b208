"""The reconstruction pipeline shared by the CLI and the napari dock: acquisition → per-channel normals → heights.

Public objects
--------------
ReconstructionSettings  channels, integrator, PS estimator, shadow threshold (defaults of the CLI and the dock).
reconstruct             photometric stereo and integration per channel: ``reconstruct(acq, settings)``.
ChannelResult           normals, albedo, height and timings of one colour channel.
Reconstruction          the results of every requested channel plus parameters, settings, timings.
evaluate                errors against the acquisition's ground truth (angular, height RMS).
summary_text            per-channel timings and errors as text (CLI output, dock results label).
write_reconstruction    write the public output layout (see README "Output layout") atomically (from ``writing``).
reconstruct_to_folder   reconstruct and write channel by channel, ``skinps reconstruct`` (from ``writing``).
resolve_integrator      what ``"auto"`` stands for on a mask.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..acquisition import Acquisition
from .integration import INTEGRATORS, IntegrationError, integrate
from .photometric_stereo import NormalMap, PhotometricStereoError, _check_dark_fraction, photometric_stereo
from ..validation.metrics import angular_error_deg, height_rms, relief

__all__ = [
    "DEFAULT_DARK_FRACTION",
    "INTEGRATOR_CHOICES",
    "RELIEF_SIGMA_MM",
    "ChannelResult",
    "Reconstruction",
    "ReconstructionSettings",
    "evaluate",
    "reconstruct",
    "reconstruct_to_folder",
    "resolve_integrator",
    "summary_text",
    "write_reconstruction",
]

#: ``"auto"`` (masked least squares on a partial mask, else DCT) and every registered integrator.
INTEGRATOR_CHOICES = ("auto", *INTEGRATORS)
#: Shadow threshold of the pipeline: observations ≤ 5 % of the pixel's reference brightness are rejected
#: (see :func:`~napari_skinps.reconstruction.photometric_stereo.photometric_stereo`); with 4 lights at 40° an unshadowed
#: skin facet is at least ~25 % of its brightest light, a cast or attached shadow keeps only ambient or
#: interreflected light.
DEFAULT_DARK_FRACTION = 0.05
#: Form removed before the "relief" errors of :func:`evaluate`: Gaussian σ in mm (wrinkles are < 1 mm wide).
RELIEF_SIGMA_MM = 2.0
_PS_LABEL = {"lsq": "least squares", "robust": "robust (trimmed + Tukey IRLS)"}

#: progress callback: (message, fraction done in [0, 1])
Progress = Callable[[str, float], None]


@dataclass(frozen=True)
class ReconstructionSettings:
    """How :func:`reconstruct` runs; the defaults are those of ``skinps reconstruct`` and the reconstruction dock.

    Parameters
    ----------
    channels : "all", str or tuple of str
        ``"all"`` = every stored channel; ``"grey"`` is derived from red, green, blue. A list becomes a tuple.
    integrator : str
        One of :data:`INTEGRATOR_CHOICES`: a registered integrator (see
        :mod:`napari_skinps.reconstruction.integration`) or ``"auto"`` (:func:`resolve_integrator`, per channel).
    robust : bool
        ``True`` is ``ps_method="robust"`` (the older spelling, kept); after construction it tells whether
        ``ps_method`` is ``"robust"``.
    ps_method : str
        PS estimator, one of :data:`~napari_skinps.reconstruction.photometric_stereo.PS_METHOD_CHOICES` (an alias
        of :data:`~napari_skinps.reconstruction.photometric_stereo.PS_METHODS` becomes its canonical name):
        ``"lsq"`` (default, least squares) or ``"robust"`` (for many lights with shadows and highlights).
    dark_fraction : float
        Shadow threshold in [0, 1), a fraction of each pixel's reference brightness; observations at or below it
        are rejected while at least 3 lights remain. Saturated observations are always rejected. 0 keeps every
        positive observation (the textbook estimator).
    polarised_images : str
        For an acquisition with parallel and crossed analyser images: which images PS uses, one of
        :data:`~napari_skinps.polarisation.paths.POLARISED_IMAGES`; default ``"crossed"`` (the diffuse-only
        images, the best path on the independent polarised bench, ``docs/polarisation-evidence.md``). Other
        acquisitions ignore it.
    near_light : sequence of LED, optional
        ``None`` (default): distant lights (``acq.light_dirs``). Else one
        :class:`~napari_skinps.reconstruction.near_light.LED` per image (e.g. from
        :func:`~napari_skinps.reconstruction.near_light.read_leds_txt`): near-light PS
        (:func:`~napari_skinps.reconstruction.near_light.near_light_ps`); the acquisition needs a pixel size.
    align : bool
        Register every frame to the first before PS (subject motion: shift + rotation,
        :func:`~napari_skinps.reconstruction.alignment.align_acquisition`); the motion goes to ``parameters``.

    Raises
    ------
    IntegrationError
        Unknown integrator (the message lists the valid ones).
    PhotometricStereoError
        ``dark_fraction`` outside [0, 1); an unknown ``ps_method``, or ``robust=True`` with another method.
    """

    channels: str | tuple[str, ...] = "all"
    integrator: str = "auto"
    robust: bool = False
    ps_method: str = "lsq"
    dark_fraction: float = DEFAULT_DARK_FRACTION
    polarised_images: str = "crossed"
    near_light: tuple | None = None
    align: bool = False

    def __post_init__(self):
        from ..polarisation.paths import POLARISED_IMAGES, PolarisationError
        from .photometric_stereo import canonical_ps_method

        if self.polarised_images not in POLARISED_IMAGES:
            raise PolarisationError(f"polarised_images {self.polarised_images!r} unknown; choose one of "
                                    f"{list(POLARISED_IMAGES)}")

        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen dataclass)
        if not isinstance(self.channels, str):
            set_("channels", tuple(self.channels))
        resolve_integrator(self.integrator, None)  # validates the name before any work
        method = canonical_ps_method(self.ps_method)
        if self.robust and method not in ("lsq", "robust"):  # "lsq" is the default: robust=True chose
            raise PhotometricStereoError(f"robust=True means ps_method='robust' but ps_method={self.ps_method!r} "
                                         "was given; give only ps_method")
        set_("ps_method", "robust" if self.robust else method)
        set_("robust", self.ps_method == "robust")
        set_("dark_fraction", _check_dark_fraction(self.dark_fraction))
        if self.near_light is not None:
            from .near_light import LED, NearLightError

            set_("near_light", tuple(self.near_light))
            if not self.near_light or not all(isinstance(x, LED) for x in self.near_light):
                raise NearLightError("near_light must be a non-empty sequence of LED (one per image) or None")


@dataclass(frozen=True, eq=False)
class ChannelResult:
    """Reconstruction of one channel.

    Attributes
    ----------
    channel : str
    normal_map : NormalMap
        Unit normals (H, W, 3) camera frame, albedo (H, W), valid mask, lights used per pixel.
    height : (H, W) float32 ndarray
        Height, NaN outside the valid mask, zero mean inside; in ``height_unit``.
    height_unit : {"mm", "px"}
    timings_s : dict
        Wall time per step (``"photometric_stereo"``, ``"integration"``) in seconds.
    integrator : str
        The integration method used (what ``"auto"`` resolved to).
    """

    channel: str
    normal_map: NormalMap
    height: np.ndarray
    height_unit: str
    timings_s: dict = field(default_factory=dict)
    integrator: str = ""

    @property
    def normals(self) -> np.ndarray:
        return self.normal_map.normals

    @property
    def albedo(self) -> np.ndarray:
        return self.normal_map.albedo

    @property
    def mask(self) -> np.ndarray:
        return self.normal_map.mask


@dataclass(frozen=True, eq=False)
class Reconstruction:
    """Per-channel results of one acquisition and how they were made."""

    results: dict[str, ChannelResult]
    pixel_size_mm: float | None
    parameters: dict
    timings_s: dict
    acquisition: Acquisition
    settings: ReconstructionSettings | None = None

    @property
    def channels(self) -> tuple[str, ...]:
        return tuple(self.results)

    def __getitem__(self, channel: str) -> ChannelResult:
        return self.results[channel]


def resolve_integrator(integrator: str, mask: np.ndarray | None) -> str:
    """The integrator ``"auto"`` stands for: ``"lsq"`` when ``mask`` leaves pixels out, else ``"dct"``.

    FFT and DCT integrate the whole rectangle and treat pixels outside the mask as flat, which bends the
    height near the mask's edge; masked least squares uses only the pixels inside.
    """
    if integrator not in INTEGRATOR_CHOICES:
        raise IntegrationError(f"integrator {integrator!r} is unknown; choose one of {list(INTEGRATOR_CHOICES)}")
    if integrator != "auto":
        return integrator
    return "lsq" if mask is not None and not mask.all() else "dct"


def _check_memory(acq: Acquisition, n_channels: int) -> None:
    """Refuse, before any work, a reconstruction whose working arrays do not fit in the available memory (the
    images are already loaded: what is left is :func:`~napari_skinps.io.header.reconstruction_bytes` minus them)."""
    from ..io.header import reconstruction_bytes
    from ..io.imagefile import check_memory

    k, (h, w) = acq.images.shape[0], acq.images.shape[1:3]
    need = reconstruction_bytes(k, h, w, n_channels, 0)
    check_memory(need, f"reconstructing {k} × {w}×{h} px × {n_channels} channel(s)")


def reconstruct(acq: Acquisition, settings: ReconstructionSettings | None = None, *,
                progress: Progress | None = None, on_channel: Callable | None = None, **options) -> Reconstruction:
    """Photometric stereo and normal integration for each requested channel.

    Parameters
    ----------
    acq : Acquisition
    settings : ReconstructionSettings, optional
        How to reconstruct; default ``ReconstructionSettings()``.
    progress : callable(message, fraction), optional
    on_channel : callable(ChannelResult, pixel_size_mm), optional
        Called with each channel's result as soon as it is done; what it returns is kept in place of the result
        (e.g. :func:`~napari_skinps.reconstruction.writing.reconstruct_to_folder` writes the channel and keeps a
        summary, so that every channel's maps are not held at once). Its time is not in the timings.
    **options
        Fields of :class:`ReconstructionSettings` (``channels``, ``integrator``, ``ps_method``, ``robust``,
        ``dark_fraction``) replacing those of ``settings``: ``reconstruct(acq, integrator="lsq")`` works without
        a settings object; ``ps_method`` replaces the method of robust ``settings`` too.

    Returns
    -------
    Reconstruction
        With ``settings`` the settings used.
    """
    from ..calibration.file import ensure_calibrated

    # validated before any work; an unknown option is the settings' TypeError ("unexpected keyword argument")
    if "ps_method" in options:  # a robust=True copied from settings would override it
        options.setdefault("robust", False)
    settings = dataclasses.replace(ReconstructionSettings() if settings is None else settings, **options)

    from ..polarisation.paths import is_polarised, polarised_images

    from .multiplex import demultiplexed

    acq, alignment = ensure_calibrated(acq), None  # the calibration the acquisition names, applied once
    if settings.align:  # before demultiplexing: the camera frames are what moved
        from .alignment import align_acquisition

        if progress is not None:
            progress("aligning the frames", 0.0)
        acq, alignment = align_acquisition(acq)
    acq = demultiplexed(acq)  # multiplexed frames → per-light images
    source_acq, pol = acq, is_polarised(acq)
    acq = polarised_images(acq, settings.polarised_images)  # parallel + crossed capture: the chosen images
    names = acq.resolve_channels(settings.channels)
    _check_memory(acq, len(names))
    report = progress or (lambda msg, frac: None)
    method = settings.ps_method
    unit = "mm" if acq.pixel_size_mm else "px"
    results: dict[str, ChannelResult] = {}
    t_all = time.perf_counter()
    n_steps = 2 * len(names)
    if settings.near_light is None:  # LEDs in the applied calibration (skinps calibrate leds): near light with them
        from .near_light import leds_from_acquisition

        settings = dataclasses.replace(settings, near_light=leds_from_acquisition(source_acq))
    if settings.near_light is not None:
        from .near_light import check_near_light, near_light_channel

        check_near_light(acq, settings.near_light)
        near_info = {}
    t_hooks = 0.0
    for i, ch in enumerate(names):
        if settings.near_light is not None:
            report(f"{ch}: near-light photometric stereo", (2 * i) / n_steps)
            res, near_info[ch] = near_light_channel(acq, ch, settings)
        else:
            res = _channel(acq, ch, settings, unit, lambda msg, k, i=i: report(msg, (2 * i + k) / n_steps))
        if on_channel is not None:
            t0 = time.perf_counter()
            res = on_channel(res, acq.pixel_size_mm)
            t_hooks += time.perf_counter() - t0
        results[ch] = res
        del res  # with on_channel, the full maps are freed before the next channel
    report("done", 1.0)
    params = {"channels": list(names), "integrator": settings.integrator,
              "integrators_used": {ch: r.integrator for ch, r in results.items()}, "ps_method": method,
              "dark_fraction": settings.dark_fraction, "height_unit": unit,
              "polarised_images": settings.polarised_images if pol else None,
              "alignment": None if alignment is None else alignment.report()}
    if settings.near_light is not None:
        from .near_light import leds_rows

        params["near_light"] = {"leds_x_y_z_dx_dy_dz_mu": leds_rows(settings.near_light), "channels": near_info}
    return Reconstruction(results, acq.pixel_size_mm, params, {"total": time.perf_counter() - t_all - t_hooks},
                          source_acq,
                          settings)


def _channel(acq: Acquisition, ch: str, settings: ReconstructionSettings, unit: str, report) -> ChannelResult:
    """Distant-light PS and integration of channel ``ch``; ``report(message, step)``, step 0 (PS) or 1.

    A function of its own so that the channel's working arrays (stack, gradients) are freed on return."""
    report(f"{ch}: photometric stereo", 0)
    t0 = time.perf_counter()
    try:
        nmap = photometric_stereo(acq.normalised_stack(ch), acq.light_dirs, mask=acq.mask, method=settings.ps_method,
                                  saturated=acq.saturated(ch), dark_fraction=settings.dark_fraction, channel=ch)
        if not nmap.mask.any():
            raise PhotometricStereoError("no pixel has 3 usable lights (images too dark or saturated?)")
        t1 = time.perf_counter()
        used = resolve_integrator(settings.integrator, nmap.mask)
        report(f"{ch}: integration ({used})", 1)
        p, q = nmap.gradients()
        height = integrate(p, q, method=used, mask=nmap.mask, pixel_size_mm=acq.pixel_size_mm)
    except (PhotometricStereoError, IntegrationError) as exc:
        raise type(exc)(f"channel {ch}: {exc}") from exc
    t2 = time.perf_counter()
    return ChannelResult(ch, nmap, height, unit, {"photometric_stereo": t1 - t0, "integration": t2 - t1},
                         integrator=used)


def evaluate(rec: Reconstruction) -> dict[str, dict]:
    """Errors of each channel against the acquisition's ground truth (empty dict when there is none).

    Returns per channel: ``mean_angular_error_deg``, ``median_angular_error_deg`` and, when a true height
    exists, in the height unit: ``height_rms`` (mean offset removed), ``height_rms_plane`` (best-fit plane
    removed) and ``relief_rms`` with ``relief_rms_truth``: the error and the size of the microrelief after
    removing the Gaussian-smoothed form (σ = :data:`RELIEF_SIGMA_MM`) from both — the form (e.g. forehead
    curvature) dominates ``height_rms`` while wrinkles are what the study is about.
    The true height is in the acquisition's unit (mm with a pixel size, else px), like the reconstruction's.
    """
    gt = rec.acquisition.ground_truth
    if gt is None:
        return {}
    out = {}
    sigma_px = RELIEF_SIGMA_MM / rec.pixel_size_mm if rec.pixel_size_mm else 30.0
    true_relief = None if gt.height_mm is None else relief(gt.height_mm, sigma_px=sigma_px)
    for ch, res in rec.results.items():
        mask = res.mask if gt.mask is None else (res.mask & gt.mask)
        entry = {}
        if gt.normals is not None:
            err = angular_error_deg(res.normals, gt.normals, mask)
            entry["mean_angular_error_deg"] = float(np.nanmean(err))
            entry["median_angular_error_deg"] = float(np.nanmedian(err))
        if gt.height_mm is not None:
            entry["height_rms"] = height_rms(res.height, gt.height_mm, mask, remove="piston")
            entry["height_rms_plane"] = height_rms(res.height, gt.height_mm, mask, remove="plane")
            rel = relief(res.height, sigma_px=sigma_px)
            entry["relief_rms"] = height_rms(rel, true_relief, mask, remove="none")
            entry["relief_rms_truth"] = float(np.sqrt(np.nanmean(np.where(mask, true_relief, np.nan) ** 2)))
            entry["height_unit"] = res.height_unit
        out[ch] = entry
    return out


def summary_text(rec: Reconstruction, errors: dict | None = None) -> str:
    """Per-channel timings and, with ground truth, errors, one channel per line (+ an indented error line).

    ``errors`` defaults to :func:`evaluate` of ``rec``; pass it when already computed.
    """
    errors = evaluate(rec) if errors is None else errors
    ps = _PS_LABEL.get(rec.parameters.get("ps_method"), rec.parameters.get("ps_method"))
    lines = [f"{len(rec.channels)} channel(s) in {rec.timings_s.get('total', 0):.2f} s — PS: {ps}, "
             f"integrator: {rec.parameters.get('integrator')}"]
    if rec.parameters.get("near_light"):
        leds = rec.parameters["near_light"]["leds_x_y_z_dx_dy_dz_mu"]
        lines[0] += f", near light ({len(leds)} LEDs)"
    for ch in rec.channels:
        t = rec[ch].timings_s
        lines.append(f"{ch}: PS {1e3 * t.get('photometric_stereo', 0):.0f} ms, "
                     f"integration ({rec[ch].integrator}) {1e3 * t.get('integration', 0):.0f} ms, "
                     f"valid px {int(rec[ch].mask.sum())}")
        e = errors.get(ch, {})
        parts = []
        if "mean_angular_error_deg" in e:
            parts.append(f"mean angular error {e['mean_angular_error_deg']:.2f}°")
        if "height_rms" in e:
            u = e.get("height_unit", "")
            parts.append(f"height RMS {e['height_rms']:.3g} {u}")
            k, ru = (1e3, "µm") if u == "mm" else (1.0, u)  # the relief is tens of µm: say it in µm
            parts.append(f"relief error RMS {k * e['relief_rms']:.3g} {ru} "
                         f"(true relief RMS {k * e['relief_rms_truth']:.3g} {ru})")
        if parts:
            lines.append("    " + ", ".join(parts))
    return "\n".join(lines)


# the writing half of the stage lives in writing.py; imported here so that ``pipeline.write_reconstruction`` works
from .writing import _versions, reconstruct_to_folder, write_reconstruction  # noqa: E402, F401 (study.tables)
