"""A layered (Kubelka–Munk) skin model of the albedo and its per-pixel inversion: method ``"layered"``.

Why: in skin the epidermis remits light of its own that *adds* to the light that reached the blood,
``ρ = R_e(m) + T_e(m)² R_d(b) / (1 − R_e R_d)`` (Kubelka 1954 layer combination), so −ln ρ is not linear in
the melanin and blood contents (the Beer–Lambert model ``"ica"``/``"fixed"`` invert): blood's local direction
in the density turns by ~35° across a face's range and melanin's is nearly grey, i.e. mostly in the (1, 1, 1)
part the linear methods discard as shading (docs/pigmentation.md "Independent evidence"). Photometric stereo's
albedo has no shading, so all three channels are kept here.

Model (per wavelength, band-averaged over each LED die, :mod:`.spectra`): an epidermis of thickness
:data:`~.spectra.EPIDERMIS_MM` with melanosome volume fraction ``m`` over a semi-infinite dermis with blood volume
fraction ``b``; K = 2µa, S = ¾µs' [S88]_, µs' of skin 46 cm⁻¹ (λ/500 nm)^−1.421 [J13]_; a layer's R, T from
Kubelka's hyperbolic solution [K48]_, the semi-infinite dermis R∞ = a − √(a² − 1), a = 1 + K/S; combined
by [K54]_. Two-layer Kubelka–Munk skin colour models of this kind: Doi & Tominaga 2003 [DT03]_.

Inversion: a per-channel gain of the albedo is an offset ``q`` of the density (−ln ρ = F(m, b) + q). Known
when the albedo is a colour-calibrated reflectance (``q`` = 0, the caller's ``offset``); otherwise ``q`` is set so
that the image's median maps are the reference light skin (:data:`~.vectors.REFERENCE_SKIN`), relative units —
the one assumption that replaces a spectral calibration. Each pixel's
``OD − q`` is reduced to the two coordinates that do not change along the reference albedo ρ0 (one-bounce
interreflection raises a pixel's albedo by 1 + kρ, shifting its density by −kρ: the third direction, 30° off the
model's surface, is left out like shading is in the linear methods) and (m, b) are read from a precomputed
inverse table of the model (bilinear), so the model's curvature is inverted. The model's spectra are not the
skin's (±20 % per band, camera crosstalk): that leaves the blood estimate a smooth function of melanin, which
the chromophores' independence (the assumption ICA rests on) lets the data remove: the quadratic in melanin
that best predicts blood over the sample is subtracted (melanin, by far the larger signal, is kept as the model
gives it). No parameter is fitted to a test scene (docs/pigmentation.md "Layered model").

Public objects
--------------
forward_reflectance   band reflectance (…, 3) of the model for volume fractions m, b.
layered_maps          melanin and blood maps (volume fractions of the model) of a density, and the fit.
local_directions      the model's density per unit fraction at the reference skin (what a linear method sees).
MELANIN_RANGE, BLOOD_RANGE   the fractions the inverse table covers.

References
----------
.. [K48] P. Kubelka, "New contributions to the optics of intensely light-scattering materials. Part I",
   J. Opt. Soc. Am. 38(5), 448–457 (1948).
.. [K54] P. Kubelka, "New contributions to the optics of intensely light-scattering materials. Part II:
   Nonhomogeneous layers", J. Opt. Soc. Am. 44(4), 330–335 (1954).
.. [S88] W. M. Star, J. P. A. Marijnissen, M. J. C. van Gemert, "Light dosimetry in optical phantoms and in
   tissues: I. Multiple flux and transport theory", Phys. Med. Biol. 33(4), 437–454 (1988).
.. [J13] S. L. Jacques, "Optical properties of biological tissues: a review", Phys. Med. Biol. 58, R37–R61
   (2013), Table 2 ("skin": a = 46.0 cm⁻¹, b = 1.421).
.. [DT03] M. Doi, S. Tominaga, "Spectral estimation of human skin color using the Kubelka-Munk theory",
   Proc. SPIE 5008, Color Imaging VIII (2003) 221–228.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["BLOOD_RANGE", "MELANIN_RANGE", "forward_reflectance", "layered_maps", "local_directions"]

#: Volume fractions the inverse table covers (melanosome fraction of light to dark skin, Jacques 1998
#: "Skin optics": 1.3–43 %; blood up to erythematous dermis).
MELANIN_RANGE = (0.0, 0.45)
BLOOD_RANGE = (0.0, 0.2)
_TABLE = 160  # inverse table side (cells per coordinate)
_SCATTER_A_PER_MM, _SCATTER_B = 4.6, 1.421  # µs' = a (λ/500 nm)^−b of skin [J13]_


def _layer(k, s, d):
    """Kubelka's R and T of a layer of thickness d (K, S per mm)."""
    a = 1.0 + k / s
    b = np.sqrt(a * a - 1.0)
    x = b * s * d
    # R = sinh x / (a sinh x + b cosh x), T = b / (…), written with e^−2x (no overflow for thick layers)
    one_minus_u = -np.expm1(-2.0 * x)
    den = a * one_minus_u + b * (2.0 - one_minus_u)
    return one_minus_u / den, 2.0 * b * np.exp(-x) / den


@lru_cache(maxsize=1)
def _spectral():
    from . import spectra as sp

    lam = sp.WAVELENGTH_GRID_NM
    w = np.stack([sp.led_spectrum(c, lam) for c in sp.RGB])
    s = 0.75 * _SCATTER_A_PER_MM * (lam / 500.0) ** -_SCATTER_B
    return (w / w.sum(axis=1, keepdims=True), s, sp.melanin_mua_per_mm(lam), sp.blood_mua_per_mm(lam),
            sp.baseline_mua_per_mm(lam), sp.EPIDERMIS_MM)


def forward_reflectance(melanin, blood) -> np.ndarray:
    """Band reflectance (red, green, blue) of the two-layer model, shape ``(*broadcast shape, 3)``.

    Parameters
    ----------
    melanin, blood : array_like
        Melanosome volume fraction of the epidermis, blood volume fraction of the dermis.
    """
    w, s, mu_m, mu_b, mu_0, d_e = _spectral()
    m = np.asarray(melanin, dtype=np.float64)[..., None]
    b = np.asarray(blood, dtype=np.float64)[..., None]
    r_e, t_e = _layer(2.0 * (m * mu_m + mu_0), s, d_e)
    a = 1.0 + 2.0 * (b * mu_b + mu_0) / s
    r_d = a - np.sqrt(a * a - 1.0)
    return (r_e + t_e * t_e * r_d / (1.0 - r_e * r_d)) @ w.T


def _density(m, b):
    return -np.log(forward_reflectance(m, b))


@lru_cache(maxsize=2)
def _tables(interreflection: bool = True):
    """Reference density f0, the (3, 2) Jacobian there, the (2, 3) projection that ignores the density along the
    reference albedo ρ0 = e^−f0 (the direction interreflection shifts it; without ``interreflection``: along the
    surface's normal, i.e. the nearest point of the linearised surface), and the inverse table of its
    coordinates → (m, b): its lower corner, cell size and (2, T, T) values."""
    from scipy.ndimage import zoom
    from scipy.spatial import cKDTree

    from .vectors import REFERENCE_SKIN

    m0, b0 = REFERENCE_SKIN["melanin"], REFERENCE_SKIN["haemoglobin"]
    f0 = _density(m0, b0)
    e = 1e-5
    jac = np.stack([(_density(m0 + e, b0) - f0) / e, (_density(m0, b0 + e) - f0) / e], axis=1)   # (3, 2)
    left_out = np.exp(-f0) if interreflection else np.cross(jac[:, 0], jac[:, 1])
    proj = np.linalg.qr(np.stack([left_out, *jac.T], axis=1))[0][:, 1:].T                     # (2, 3)
    # the forward model on a grid dense at small fractions (square-root spacing), refined bilinearly; each
    # table cell then takes its nearest forward point (cell 1/160 of the range: far below the maps' noise)
    s = np.linspace(0.0, 1.0, 64) ** 2
    uv = _density(*np.meshgrid(MELANIN_RANGE[1] * s, BLOOD_RANGE[1] * s, indexing="ij")) @ proj.T - f0 @ proj.T
    fine = np.stack([zoom(uv[..., i], 6, order=1) for i in range(2)], -1).reshape(-1, 2)
    sf = zoom(s, 6, order=1)
    mm, bb = np.meshgrid(MELANIN_RANGE[1] * sf, BLOOD_RANGE[1] * sf, indexing="ij")
    lo, hi = fine.min(axis=0), fine.max(axis=0)
    gu, gv = np.meshgrid(*[np.linspace(lo[i], hi[i], _TABLE) for i in range(2)], indexing="ij")
    idx = cKDTree(fine).query(np.stack([gu.ravel(), gv.ravel()], -1))[1]
    inv = np.stack([mm.ravel()[idx], bb.ravel()[idx]]).reshape(2, _TABLE, _TABLE)
    return f0, proj, jac, lo, (hi - lo) / (_TABLE - 1), np.ascontiguousarray(inv, dtype=np.float32)


def local_directions() -> np.ndarray:
    """The model's density per unit melanin and blood fraction at the reference skin, (3, 2) (a column per
    chromophore): what a linear method would see there."""
    return _tables(True)[2].copy()


def layered_maps(od, sample, *, interreflection: bool = True, offset=None):
    """Melanin and blood maps of an optical density by the layered model (module docstring).

    Parameters
    ----------
    od : list of three (H, W) float32
        Red, green, blue ``−ln ρ`` (NaN outside the mask).
    sample : (N,) int ndarray
        Flat indices of valid pixels to estimate the offset and the blood map's dependence on melanin on.
    interreflection : bool
        Leave out the density's shift along the albedo (one-bounce interreflection); False: the nearest point
        of the (linearised) model surface, whatever the shift's direction.
    offset : (3,) array_like, optional
        The density offset q (−ln of the per-channel gains) when it is known, e.g. 0 for an albedo calibrated
        to reflectance: the maps are then not pinned. Default: q such that the sample's median maps are the
        reference skin (relative units).

    Returns
    -------
    melanin, blood : (H, W) float32
        Volume fractions of the model (without ``offset``, relative: the image's median is the reference
        skin's); NaN where ``od`` is.
    fit : dict
        The density offset per channel (−ln of the gains), the quadratic in melanin removed from the blood map,
        the RMS distance of the sample from the model's surface (OD).
    """
    import cv2

    from .vectors import REFERENCE_SKIN

    f0, proj, jac, lo, step, inv = _tables(bool(interreflection))
    ref = np.array([REFERENCE_SKIN["melanin"], REFERENCE_SKIN["haemoglobin"]])
    samples = np.stack([o.ravel()[sample] for o in od], axis=-1).astype(np.float64)
    p = proj.astype(np.float32)

    def invert(planes, q):
        """(m, b) of density planes (or sample columns) for the offset q: table cells, then bilinear."""
        shift = (q + f0) @ proj.T + lo
        coords = np.stack([(p[i, 0] * planes[0] + p[i, 1] * planes[1] + p[i, 2] * planes[2]
                            - np.float32(shift[i])) * np.float32(1.0 / step[i]) for i in range(2)])
        nan = ~np.isfinite(coords[0])
        coords[:, nan] = 0.0
        # bilinear lookup by OpenCV's remap (x is the table's column, i.e. the second coordinate; weights in
        # 1/32 cell), on the pixels laid out as rows of 1024 (remap takes < 32 767 rows and columns)
        shape, n = coords.shape[1:], coords[0].size
        uv = np.zeros((2, -(-n // 1024) * 1024), np.float32)
        uv[:, :n] = coords.reshape(2, -1)
        u, v = (c.reshape(-1, 1024) for c in uv)
        out = [cv2.remap(inv[i], v, u, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).ravel()[:n].reshape(shape)
               for i in range(2)]
        return out, nan

    if offset is not None:  # a known gain (calibrated reflectance): nothing pinned
        q = np.asarray(offset, dtype=np.float64).reshape(3)
    else:  # the offset that puts the sample's median maps at the reference skin (a first guess from the
        # median density, then Newton steps through the model's Jacobian)
        q = np.median(samples, axis=0) - f0
        cols = [np.ascontiguousarray(samples[:, c], dtype=np.float32) for c in range(3)]
        for _ in range(3):
            (ms, bs), _ = invert(cols, q)
            q = q + jac @ (np.array([np.median(ms), np.median(bs)]) - ref)
    (mel, blood), nan = invert(od, q)
    ms, bs = mel.ravel()[sample].astype(np.float64), blood.ravel()[sample].astype(np.float64)
    # independence: E[blood | melanin] is constant; the model's spectra are not the skin's, which leaves the
    # blood estimate a smooth function of melanin (to second order) that is removed here
    poly = np.polyfit(ms - ms.mean(), bs, 2) if np.ptp(ms) > 0 else np.array([0.0, 0.0, bs.mean()])
    poly[-1] -= bs.mean()  # keep the blood map's mean
    x = mel - np.float32(ms.mean())
    blood -= (np.float32(poly[0]) * x + np.float32(poly[1])) * x + np.float32(poly[2])
    mel[nan] = np.nan
    blood[nan] = np.nan
    few = slice(None, None, max(1, len(ms) // 1000))  # a diagnostic: the forward model is ~30 µs per pixel
    off = samples[few] - q - _density(ms[few], bs[few])
    return mel, blood, {"density_offset_od": [round(float(v), 6) for v in q],
                        "blood_vs_melanin_quadratic_removed": [round(float(v), 6) for v in poly],
                        "surface_distance_rms_od": round(float(np.sqrt(np.mean(off ** 2))), 6)}
