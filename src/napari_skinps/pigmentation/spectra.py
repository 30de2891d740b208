"""Published absorption spectra of the skin chromophores and the rig's LED bands (Qt-free, numpy only).

One place for the optical data both the pigmentation stage (its ``"fixed"`` vectors, the reference that orders
the ICA components) and the renderer's two-chromophore albedo model
(:mod:`napari_skinps.synthetic.chromophores`) use.

Public objects
--------------
melanin_mua_per_mm        µa(λ) of the melanosome interior, 6.6·10¹¹ λ^−3.33 cm⁻¹ [J98]_, in mm⁻¹.
blood_mua_per_mm          µa(λ) of whole blood (150 g Hb/l, oxygen saturation S) from Prahl's ε [P99]_, mm⁻¹.
baseline_mua_per_mm       µa(λ) of bloodless, melanin-free skin, 0.244 + 85.3 exp(−(λ − 154)/66.2) cm⁻¹ [J98]_.
led_spectrum              a die's relative emission on a wavelength grid: a Gaussian of its FWHM.
band_mean                 the mean of a spectrum weighted by a die's emission (what a channel sees).
LED_WAVELENGTH_NM         dominant wavelengths of the LZC-A0MD40 dies (:data:`~napari_skinps.hardware.protocol.DIE_WAVELENGTH_NM`).
LED_FWHM_NM               the dies' spectral widths assumed here (see below).
PRAHL_HB                  the sampled rows of Prahl's table kept here: (λ nm, ε HbO₂, ε Hb) in cm⁻¹/M.
EPIDERMIS_MM, DERMAL_PATH_MM, OXYGEN_SATURATION    the model's geometry (see :mod:`.vectors`).
WAVELENGTH_GRID_NM        the grid (1 nm) the band integrals use.

Units: wavelengths in nm, absorption coefficients in mm⁻¹ (natural log), ε in cm⁻¹/M (decadic, as tabulated).

LED widths: the LZC-A0MD40 datasheet gives the dies' dominant wavelengths (625, 523, 462 nm, thesis §4.5.1); the
spectral half-widths used here, 20 nm (AlInGaP red), 30 nm (InGaN green) and 25 nm (InGaN blue), are the
typical widths of such dies, an assumption of this model, not a measurement of the rig.

References
----------
.. [J98] S. L. Jacques, "Skin optics", Oregon Medical Laser Center News, January 1998 (omlc.org/news/jan98/
   skinoptics.html): melanosome µa = 6.6·10¹¹ λ^−3.33 cm⁻¹, baseline skin µa, epidermis ≈ 60 µm.
.. [P99] S. Prahl, "Tabulated molar extinction coefficient for hemoglobin in water", Oregon Medical Laser
   Center (omlc.org/spectra/hemoglobin/summary.html), compiled from W. B. Gratzer and N. Kollias; µa =
   2.303 ε c, c = 150 g/l / 64 500 g/mol.
"""

from __future__ import annotations

import numpy as np

from ..hardware.protocol import DIE_WAVELENGTH_NM
from ..synthetic.light_transport import PENETRATION_DEPTH_MM

__all__ = ["DERMAL_PATH_MM", "EPIDERMIS_MM", "LED_FWHM_NM", "LED_WAVELENGTH_NM", "OXYGEN_SATURATION", "PRAHL_HB",
           "WAVELENGTH_GRID_NM", "band_mean", "baseline_mua_per_mm", "blood_mua_per_mm", "led_spectrum",
           "melanin_mua_per_mm"]

#: The colour channels a chromophore analysis uses, in this order.
RGB = ("red", "green", "blue")
LED_WAVELENGTH_NM = {ch: float(DIE_WAVELENGTH_NM[ch]) for ch in RGB}
LED_FWHM_NM = {"red": 20.0, "green": 30.0, "blue": 25.0}
#: 1 nm grid covering every die to beyond 3 σ.
WAVELENGTH_GRID_NM = np.arange(420.0, 681.0, 1.0)

#: Prahl [P99]_, every 4 nm from 420 to 680 nm (the table has 2 nm steps; log-linear in between is within 3 %):
#: λ (nm), ε HbO₂, ε Hb (cm⁻¹/M).
PRAHL_HB = np.array([
    (420, 480360, 407560), (424, 376236, 461200), (428, 283112, 500840), (432, 214120, 552160),
    (436, 132820, 547040), (440, 102580, 413280), (444, 81444, 282724), (448, 67044, 173320),
    (452, 58864, 62640), (456, 49496, 30698.8), (460, 44480, 23388.8), (464, 39807.2, 19260.8),
    (468, 34870.8, 17025.6), (472, 31620, 15310), (476, 28850.8, 14792.8), (480, 26629.2, 14550),
    (484, 25180.4, 15212.4), (488, 24174.8, 15898), (492, 23086.8, 17469.6), (496, 21850.4, 19041.2),
    (500, 20932.8, 20862), (504, 20418, 22803.6), (508, 19996, 24745.2), (512, 20150.4, 26936.8),
    (516, 21001.6, 29263.2), (520, 24202.4, 31589.6), (524, 29269.2, 34397.6), (528, 35990, 37490),
    (532, 43876, 40584), (536, 49752, 43592), (540, 53236, 46592), (544, 52096, 49708),
    (548, 46660, 52496), (552, 39675.2, 54080), (556, 34476.8, 54540), (560, 32613.2, 53788),
    (564, 33915.6, 50572), (568, 40172, 46948), (572, 49172, 43340), (576, 55540, 40092),
    (580, 50104, 37020), (584, 34639.6, 34332.8), (588, 19763.2, 31075.2), (592, 10468.4, 25470),
    (596, 5683.6, 19800), (600, 3200, 14677.2), (604, 2128, 12567.6), (608, 1647.6, 10477.6),
    (612, 1364.4, 8591.2), (616, 1110, 7344.8), (620, 942, 6509.6), (624, 774, 5906.8),
    (628, 658.8, 5366.8), (632, 561.2, 4930.8), (636, 478.8, 4602.4), (640, 442, 4345.2),
    (644, 405.2, 4088.4), (648, 379.2, 3857.6), (652, 356.8, 3642.64), (656, 335.2, 3427.68),
    (660, 319.6, 3226.56), (664, 308.4, 3053.96), (668, 298, 2881.4), (672, 290, 2708.84),
    (676, 282, 2554.4), (680, 277.6, 2407.92)], dtype=np.float64)

#: Epidermis thickness (mm) [J98]_; light crosses it twice.
EPIDERMIS_MM = 0.06
#: Mean path of remitted light in the dermis per channel (mm): twice the penetration depth δ_c (down and back,
#: thesis §4.2), so red light samples more blood than its small µa alone says.
DERMAL_PATH_MM = {ch: 2.0 * PENETRATION_DEPTH_MM[ch] for ch in RGB}
#: Oxygen saturation of the dermal blood (a mix of arterial ~0.97 and venous ~0.6).
OXYGEN_SATURATION = 0.75
_HB_G_PER_L, _HB_G_PER_MOL = 150.0, 64500.0


def melanin_mua_per_mm(wavelength_nm) -> np.ndarray:
    """Absorption coefficient of the melanosome interior, mm⁻¹ ([J98]_: 6.6·10¹¹ λ^−3.33 cm⁻¹, λ in nm)."""
    return 6.6e11 * np.asarray(wavelength_nm, dtype=np.float64) ** -3.33 / 10.0


def baseline_mua_per_mm(wavelength_nm) -> np.ndarray:
    """Absorption coefficient of bloodless, melanin-free skin, mm⁻¹ ([J98]_)."""
    lam = np.asarray(wavelength_nm, dtype=np.float64)
    return (0.244 + 85.3 * np.exp(-(lam - 154.0) / 66.2)) / 10.0


def blood_mua_per_mm(wavelength_nm, saturation: float = OXYGEN_SATURATION) -> np.ndarray:
    """Absorption coefficient of whole blood (150 g Hb/l, oxygen saturation ``saturation``), mm⁻¹ ([P99]_,
    interpolated log-linearly between the kept rows)."""
    lam = np.asarray(wavelength_nm, dtype=np.float64)
    table = PRAHL_HB
    eps = [np.exp(np.interp(lam, table[:, 0], np.log(table[:, i]))) for i in (1, 2)]
    eps_mix = saturation * eps[0] + (1.0 - saturation) * eps[1]
    return 2.303 * eps_mix * _HB_G_PER_L / _HB_G_PER_MOL / 10.0


def led_spectrum(channel: str, grid_nm=WAVELENGTH_GRID_NM, *, fwhm_nm: float | None = None) -> np.ndarray:
    """Relative emission of the ``channel`` die on ``grid_nm``: a Gaussian at its dominant wavelength with
    FWHM ``fwhm_nm`` (default :data:`LED_FWHM_NM`), summing to 1."""
    sigma = (LED_FWHM_NM[channel] if fwhm_nm is None else float(fwhm_nm)) / (2.0 * np.sqrt(2.0 * np.log(2.0)))
    s = np.exp(-0.5 * ((np.asarray(grid_nm, dtype=np.float64) - LED_WAVELENGTH_NM[channel]) / sigma) ** 2)
    return s / s.sum()


def band_mean(spectrum: np.ndarray, channel: str, *, fwhm_nm: float | None = None) -> float:
    """``Σ S_c(λ) f(λ)`` of a spectrum sampled on :data:`WAVELENGTH_GRID_NM` over the die's emission."""
    return float(np.dot(led_spectrum(channel, fwhm_nm=fwhm_nm), spectrum))
