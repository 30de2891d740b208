"""The relief layer: a height map with its form removed, in µm, on symmetric limits (imports neither napari nor Qt).

Public objects
--------------
relief_um         height (mm) → form-removed relief (µm) and the λc used, with the roughness stage's filters.
symmetric_limits  ``(-L, L)`` with ``L`` a percentile of ``|values|``: zero stays in the middle of the colormap.
relief_layer      the ``"relief <channel>"`` layer-data tuple (diverging colormap, visible).
RELIEF_COLORMAP   ``"coolwarm"`` (vispy's, no matplotlib needed): valleys blue, ridges red, zero white.

The separation is the one of ISO 25178-3 (the operators :mod:`napari_skinps.roughness.filters` implements): an
F-operator (least-squares polynomial of total degree :data:`FORM_DEGREE`, which removes the forehead's
curvature exactly) followed by the Gaussian L-filter (ISO 16610-61) at the λc ISO 4288 Table 1 gives for the
residual's Ra — 8 mm for skin (Ra 10–80 µm), which passes the wrinkles and lines (≲ 2 mm wide) and removes the
remaining waviness. When λc exceeds the shorter side of the map only the form is removed (ISO 4288 needs a
map longer than λc). Heights in pixels (no pixel size) get the form removal only, in their own unit.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FORM_DEGREE", "RELIEF_COLORMAP", "relief_layer", "relief_um", "symmetric_limits"]

#: total degree of the polynomial form (2: a quadric fits a forehead's or cheek's curvature over a few cm).
FORM_DEGREE = 2
RELIEF_COLORMAP = "coolwarm"
#: |relief| percentile that maps to the ends of the colormap (the deepest 1 % of wrinkle pixels saturate).
LIMIT_PERCENTILE = 99.0


def relief_um(height, *, pixel_size_mm: float | None) -> tuple[np.ndarray, float | None]:
    """Form-removed relief of a height map.

    Parameters
    ----------
    height : (H, W) array_like
        Height in mm (in pixels without ``pixel_size_mm``), NaN where unknown.
    pixel_size_mm : float or None

    Returns
    -------
    relief : (H, W) float32 ndarray
        In µm (in the height's unit without a pixel size), NaN where ``height`` is NaN.
    cutoff_mm : float or None
        The λc of the L-filter, ``None`` when only the form was removed.
    """
    from ..errors import SkinpsError
    from ..roughness.filters import fit_polynomial_form
    from ..roughness.profile import ISO4288_RA_TABLE, iso4288_cutoff

    z = np.asarray(height, dtype=np.float32)
    finite = np.isfinite(z)
    if np.count_nonzero(finite) < 100:  # too little to fit a quadric to: nothing to show
        return np.full(z.shape, np.nan, np.float32), None
    # the 6 coefficients of the quadric are fitted on every 4th row and column (62 500 samples of a 1000² map
    # instead of 10⁶: the fit is 20× faster and its coefficients agree to ~1e-4 of the relief), evaluated everywhere
    sample = np.zeros(z.shape, bool)
    sample[::4, ::4] = True
    if np.count_nonzero(sample & finite) < 100:
        sample = finite
    residual = z - fit_polynomial_form(z, degree=FORM_DEGREE, mask=sample & finite).astype(np.float32)
    if not pixel_size_mm:
        return residual, None
    px = float(pixel_size_mm)
    ra = float(np.nanmean(np.abs(residual)))
    try:
        cutoff = iso4288_cutoff(Ra_mm=ra)
    except SkinpsError:  # outside Table 1: smoother than its first row (no L-filter) or rougher than its last
        cutoff = ISO4288_RA_TABLE[-1][2] if ra > ISO4288_RA_TABLE[-1][1] else None
    if cutoff is None or cutoff > min(z.shape) * px:
        return 1e3 * residual, None
    return (1e3 * (residual - _l_filter_mean_surface(residual, cutoff, px))).astype(np.float32), cutoff


def _l_filter_mean_surface(residual: np.ndarray, cutoff_mm: float, pixel_size_mm: float) -> np.ndarray:
    """The ISO 16610-61 Gaussian low-pass (the L-filter's mean surface) of ``residual``.

    The low-pass keeps nothing shorter than ~λc/4 (transmission ``exp(-π (α λc / λ)²)`` < 1e-4 at λ = λc/4), so
    it is computed on a grid coarsened by up to 4 (≥ 16 samples per λc; block means of the finite pixels) and
    interpolated back bilinearly — 50× faster at 1000² px and λc = 8 mm, within ~0.1 % of the relief's RMS of
    the full-resolution filter (tests/test_layers.py).
    """
    import cv2

    from ..roughness.filters import areal_filter

    factor = int(min(4, cutoff_mm / (16 * pixel_size_mm)))
    h, w = residual.shape
    if factor < 2 or min(h, w) < 8 * factor:
        return areal_filter(residual, cutoff_mm=cutoff_mm, pixel_size_mm=pixel_size_mm, kind="lowpass")
    hc, wc = h // factor, w // factor
    blocks = residual[:hc * factor, :wc * factor].reshape(hc, factor, wc, factor)
    valid = np.isfinite(blocks)
    with np.errstate(invalid="ignore", divide="ignore"):
        coarse = np.where(valid, blocks, 0).sum(axis=(1, 3)) / valid.sum(axis=(1, 3))
    mean = areal_filter(coarse.astype(np.float32), cutoff_mm=cutoff_mm, pixel_size_mm=pixel_size_mm * factor,
                        kind="lowpass")
    # pixel-centre aligned resize; the last h % factor rows / columns are covered by the edge interpolation
    full = cv2.resize(mean.astype(np.float32), (wc * factor, hc * factor), interpolation=cv2.INTER_LINEAR)
    if full.shape != (h, w):
        full = np.pad(full, ((0, h - full.shape[0]), (0, w - full.shape[1])), mode="edge")
    return np.where(np.isfinite(residual), full, np.nan)


def symmetric_limits(values, percentile: float = LIMIT_PERCENTILE) -> tuple[float, float]:
    """``(-L, L)``, ``L`` the ``percentile``-th percentile of the finite ``|values|`` (of a ≤ ~1e6 subsample)."""
    a = np.asarray(values)
    step = max(1, int(np.ceil((a.size / 1e6) ** 0.5)))
    sub = np.abs(a[::step, ::step] if a.ndim == 2 else a.ravel()[::step * step])
    sub = sub[np.isfinite(sub)]
    top = float(np.percentile(sub, percentile)) if sub.size else 0.0
    if not top > 0:
        top = float(sub.max()) if sub.size and sub.max() > 0 else 1.0
    return -top, top


def relief_layer(height, *, pixel_size_mm: float | None, channel: str, metadata: dict):
    """The ``"relief <channel>"`` layer-data tuple (visible, :data:`RELIEF_COLORMAP`, symmetric limits).

    ``metadata`` (the layer group's keys) is extended with ``skinps_kind = "relief"``, the channel, the unit
    (``"µm"``, or the height's unit without a pixel size), the λc used and the form degree.
    """
    from .layers import CHANNEL_KEY, KIND_KEY, layer_scale_units

    rel, cutoff = relief_um(height, pixel_size_mm=pixel_size_mm)
    scale, units = layer_scale_units(pixel_size_mm, 2)
    meta = {**metadata, KIND_KEY: "relief", CHANNEL_KEY: channel, "unit": "µm" if pixel_size_mm else
            metadata.get("unit", "px"), "pixel_size_mm": pixel_size_mm, "cutoff_mm": cutoff,
            "form_degree": FORM_DEGREE}
    return (rel, {"name": f"relief {channel}", "scale": scale, "units": units, "colormap": RELIEF_COLORMAP,
                  "contrast_limits": symmetric_limits(rel), "metadata": meta}, "image")
