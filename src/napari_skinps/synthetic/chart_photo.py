"""A realistic photograph of a ColorChecker 24 (Qt-free): the Calibration dock's sample chart.

Public objects
--------------
ChartPhotoSettings   what is rendered: size, the chart's corners, light fall-off, noise, camera, illuminant.
ChartPhoto           the image and its truth (corners, the patches' camera values and linear sRGB).
render_chart_photo   render it.

The patches are colour-science's published spectral reflectances (``SDS_COLOURCHECKERS["BabelColor
Average"]``, N. Ohta / BabelColor measurements of many charts), lit by a CIE illuminant and integrated with a
real camera's spectral sensitivities (``MSDS_CAMERA_SENSITIVITIES["Nikon 5100 (NPL)"]``), so the raw colours
differ from sRGB as a camera's do (a CCM is needed). The chart (patches in a near-black frame) is projected by
its four corners (:func:`napari_skinps.calibration.colour_checker.render_chart`, anti-aliased) onto a textured
grey background, under a light fall-off (a lamp off to one side: a linear gradient, and the lens' cos⁴
vignetting), then shot noise (Poisson, full well in electrons), read noise and quantisation are added.

The truth a calibration is judged against is ``patch_srgb``: the reflectances under the illuminant as CIE 1931
2° XYZ converted to linear sRGB (independent of the chart edition the CCM is fitted to, whose values differ by
about 1 ΔE2000 from these average measurements).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ChartPhoto", "ChartPhotoSettings", "render_chart_photo"]

SPECTRA = "BabelColor Average"
CAMERA = "Nikon 5100 (NPL)"


@dataclass(frozen=True)
class ChartPhotoSettings:
    """What :func:`render_chart_photo` renders.

    ``corners`` are the patch grid's corners (row, col, pixels: top-left = dark skin, top-right, bottom-right,
    bottom-left), here a chart under a slight perspective. ``falloff`` is the illumination drop
    from the lit side to the other (fraction); ``vignetting`` the cos⁴ drop at the image corners; ``white_level``
    the white patch's value (fraction of full scale); ``full_well`` electrons at full scale (shot noise);
    ``read_noise`` in full-scale units; ``bits`` the ADC depth.
    """

    shape: tuple = (720, 1080)
    corners: tuple = ((166.0, 225.0), (188.0, 848.0), (592.0, 829.0), (578.0, 248.0))
    illuminant: str = "D65"
    falloff: float = 0.10
    vignetting: float = 0.15
    white_level: float = 0.75
    full_well: float = 12000.0
    read_noise: float = 0.002
    bits: int = 12
    seed: int = 0


@dataclass(frozen=True, eq=False)
class ChartPhoto:
    """A rendered chart photograph.

    Parameters
    ----------
    image : (H, W, 3) float32 ndarray
        Linear camera RGB in [0, 1] (1 = full scale), quantised to ``bits``.
    corners : (4, 2) float64 ndarray
        True patch-grid corners (row, col), pixels.
    patch_camera : (24, 3) float64 ndarray
        Each patch's camera RGB before light fall-off and noise (same scale as ``image``).
    patch_srgb : (24, 3) float64 ndarray
        Each patch's linear sRGB under the illuminant, white ≈ its reflectance: the calibration's truth.
    """

    image: np.ndarray
    corners: np.ndarray
    patch_camera: np.ndarray
    patch_srgb: np.ndarray


def _spectral_data(illuminant: str):
    import colour

    shape = colour.SpectralShape(400, 700, 10)
    sds = colour.SDS_COLOURCHECKERS[SPECTRA]
    reflect = np.array([sd.copy().align(shape).values for sd in sds.values()])  # (24, n)
    light = colour.SDS_ILLUMINANTS[illuminant].copy().align(shape).values  # (n,)
    sens = colour.MSDS_CAMERA_SENSITIVITIES[CAMERA].copy().align(shape).values  # (n, 3)
    camera = (reflect * light) @ sens / (light @ sens).max()  # the camera's own channel balance (greenish)
    XYZ = np.array([colour.sd_to_XYZ(sd.copy().align(shape), illuminant=colour.SDS_ILLUMINANTS[illuminant]) / 100
                    for sd in sds.values()])
    srgb = colour.XYZ_to_RGB(XYZ, "sRGB", illuminant=colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]
                             [illuminant], chromatic_adaptation_transform="Bradford", apply_cctf_encoding=False)
    return camera, srgb


def _background(shape, rng) -> np.ndarray:
    """A grey card table: smooth blotches (a few cm) and fine grain, slightly warm."""
    import cv2

    h, w = shape
    coarse = cv2.resize(rng.normal(0, 1, (max(h // 120, 2), max(w // 120, 2))).astype(np.float32), (w, h),
                        interpolation=cv2.INTER_CUBIC)
    grain = cv2.GaussianBlur(rng.normal(0, 1, (h, w)).astype(np.float32), (0, 0), 1.5)
    grey = 0.30 + 0.03 * coarse + 0.01 * grain
    return grey[..., None] * np.float32([1.0, 0.95, 0.85])


def render_chart_photo(settings: ChartPhotoSettings = ChartPhotoSettings()) -> ChartPhoto:
    """Render a photograph of a ColorChecker 24 (see the module).

    Parameters
    ----------
    settings : ChartPhotoSettings

    Returns
    -------
    ChartPhoto
    """
    from ..calibration.colour_checker import render_chart

    s = settings
    rng = np.random.default_rng(s.seed)
    h, w = int(s.shape[0]), int(s.shape[1])
    corners = np.asarray(s.corners, dtype=np.float64)
    camera, srgb = _spectral_data(s.illuminant)
    gain = s.white_level / camera[18].max()  # exposure: the white patch's strongest channel at white_level
    patches = camera * gain
    frame = 0.04 * patches[18] / 0.9  # the chart's frame: a 4 % matte black
    chart = render_chart((h, w), corners, patch_rgb=patches, background=0.0, frame=frame)
    alpha = render_chart((h, w), corners, patch_rgb=np.ones((24, 3)), background=0.0, frame=1.0)
    scene = chart + (1 - alpha) * _background((h, w), rng) * np.float32(gain * patches[18] / patches[18].max())
    rr, cc = np.indices((h, w), dtype=np.float32)
    light = 1 - s.falloff * cc / (w - 1)  # a lamp on the left
    r2 = ((rr - h / 2) ** 2 + (cc - w / 2) ** 2) / ((h / 2) ** 2 + (w / 2) ** 2)
    light = light * (1 - s.vignetting * r2)
    signal = np.clip(scene * light[..., None], 0, None)
    electrons = rng.poisson(signal * s.full_well).astype(np.float32) / np.float32(s.full_well)
    raw = electrons + rng.normal(0, s.read_noise, signal.shape).astype(np.float32)
    levels = float(2 ** int(s.bits) - 1)
    image = np.clip(np.round(raw * levels), 0, levels) / levels
    return ChartPhoto(image.astype(np.float32), corners, patches, srgb)
