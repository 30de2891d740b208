"""Colour-correction matrix (CCM) from ColorChecker patches, ΔE2000, and the chart calibration step.

Public objects
--------------
ColourCorrection           a fitted CCM with ΔE2000 per patch before and after, and its summary.
CCM_METHODS                the fitting methods (colour-science): Cheung 2004, Finlayson 2015, Vandermonde.
fit_colour_correction      least-squares CCM from measured to reference patches, optional white preservation.
apply_colour_correction    apply a CCM to an image (..., 3).
delta_e_2000               CIE ΔE2000 between two sets of linear-sRGB colours (via CIE L*a*b*, D65).
ChartCalibration           corners (detected or given), patch statistics and CCM of one chart image.
calibrate_chart            the whole chart step: detect (or take the corners), sample, fit; what CLI and dock run.

Method
------
Thesis §4.5.2: the camera's R'G'B' are mapped to a device-independent sRGB by a 3 × 3 matrix that minimises the
RMS difference between the measured and the reference values of the 24 patches
(:func:`~napari_skinps.calibration.colour_checker.reference_srgb_linear`, ColorChecker24 after November 2014). The fit is
colour-science's :func:`colour.characterisation.matrix_colour_correction` (Cheung 2004 [1]_ linear or polynomial
terms, Finlayson 2015 root-polynomial [2]_, Vandermonde); the method name is passed to its dispatcher, which
lists the valid ones. **White preservation** (linear 3 × 3 only) adds the equality constraint
``M w_meas = w_ref`` for the brightest unsaturated neutral patch, so a neutral stays neutral (and its level is
exact) while the other patches are fitted in the least-squares sense; colour-science has no constrained
variant, so the equality-constrained least squares is solved here (KKT system, [3]_ §6.2).
ΔE2000 [4]_ is computed in CIE L*a*b* (D65) of the linear sRGB values; "before correction" compares the raw
camera values scaled by one number (the reference over the measured green of that neutral patch: exposure
only), so it measures the colour error a CCM removes, not the exposure.

References
----------
.. [1] V. Cheung, S. Westland, C. Li, J. Hardeberg and D. Connah, "Characterization of trichromatic colour
       cameras by using a new multispectral imaging technique", JOSA A 22(7), 1231-1240 (2005).
       :doi:`10.1364/JOSAA.22.001231` (colour-science cites the 2004 conference version).
.. [2] G. D. Finlayson, M. Mackiewicz and A. Hurlbert, "Color correction using root-polynomial regression",
       IEEE TIP 24(5), 1460-1470 (2015). :doi:`10.1109/TIP.2015.2405336`
.. [3] G. H. Golub and C. F. Van Loan, *Matrix Computations*, 4th ed., Johns Hopkins (2013), §6.2
       (least squares with linear equality constraints).
.. [4] G. Sharma, W. Wu and E. N. Dalal, "The CIEDE2000 color-difference formula", Color Research &
       Application 30(1), 21-30 (2005). :doi:`10.1002/col.20070`
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .colour_checker import (
    NEUTRAL_PATCHES,
    PATCH_NAMES,
    ChartError,
    PatchStatistics,
    _as_rgb,
    _check_patches,
    _colour,
    detect_chart,
    patch_statistics,
    reference_srgb_linear,
)

__all__ = [
    "CCM_METHODS",
    "ChartCalibration",
    "ColourCorrection",
    "apply_colour_correction",
    "calibrate_chart",
    "delta_e_2000",
    "fit_colour_correction",
]

#: colour-science's method names accepted by :func:`fit_colour_correction`.
CCM_METHODS = ("Cheung 2004", "Finlayson 2015", "Vandermonde")


def delta_e_2000(rgb_a, rgb_b) -> np.ndarray:
    """CIE ΔE2000 between linear-sRGB colours.

    Parameters
    ----------
    rgb_a, rgb_b : (..., 3) array_like
        Linear sRGB (D65), white ≈ 1.

    Returns
    -------
    (...) float64 ndarray
        ΔE2000 [4]_ of their CIE L*a*b* (D65, L* in 0–100). About 1 is a just-noticeable difference.
    """
    colour = _colour()
    a, b = np.asarray(rgb_a, dtype=np.float64), np.asarray(rgb_b, dtype=np.float64)
    if a.shape[-1:] != (3,) or b.shape[-1:] != (3,):
        raise ChartError(f"rgb_a and rgb_b must be (..., 3), got shapes {a.shape} and {b.shape}")
    d65 = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    lab = [colour.XYZ_to_Lab(colour.RGB_to_XYZ(x, "sRGB", apply_cctf_decoding=False), d65) for x in (a, b)]
    return np.asarray(colour.delta_E(lab[0], lab[1], method="CIE 2000"), dtype=np.float64)




# ---------------------------------------------------------------------------------------------- CCM
@dataclass(frozen=True, eq=False)
class ColourCorrection:
    """A colour-correction matrix fitted on the chart, with its accuracy.

    Parameters
    ----------
    matrix : (3, T) float64 ndarray
        CCM applied to the expanded camera RGB (T = 3 for the linear 3 × 3 matrix of thesis §4.5.2).
    method : str
        colour-science method (one of :data:`CCM_METHODS`).
    options : dict
        Method options (``terms`` or ``degree``/``root_polynomial_expansion``).
    white_preserved : bool
        Whether ``matrix @ white_measured == white_reference`` was imposed.
    used_patches : (N,) int ndarray
        Patches the fit used (saturated ones left out).
    delta_e_before, delta_e_after : (24,) float64 ndarray
        ΔE2000 per patch of the exposure-scaled raw values and of the corrected values, against the reference.
    """

    matrix: np.ndarray
    method: str
    options: dict = field(default_factory=dict)
    white_preserved: bool = False
    used_patches: np.ndarray = field(default_factory=lambda: np.arange(24))
    delta_e_before: np.ndarray = field(default_factory=lambda: np.zeros(24))
    delta_e_after: np.ndarray = field(default_factory=lambda: np.zeros(24))

    def summary(self) -> dict:
        """Mean and max ΔE2000 before and after, over the patches the fit used."""
        b, a = self.delta_e_before[self.used_patches], self.delta_e_after[self.used_patches]
        return {"delta_e_before_mean": float(b.mean()), "delta_e_before_max": float(b.max()),
                "delta_e_after_mean": float(a.mean()), "delta_e_after_max": float(a.max())}

    def apply(self, rgb) -> np.ndarray:
        """Corrected linear sRGB (..., 3) of camera RGB (..., 3); see :func:`apply_colour_correction`."""
        return apply_colour_correction(rgb, self)

    def to_dict(self) -> dict:
        return {"matrix": self.matrix.tolist(), "method": self.method, "options": dict(self.options),
                "white_preserved": self.white_preserved, "used_patches": self.used_patches.tolist(),
                "delta_e_before": self.delta_e_before.tolist(), "delta_e_after": self.delta_e_after.tolist(),
                **self.summary()}

    @classmethod
    def from_dict(cls, d: dict) -> "ColourCorrection":
        return cls(np.asarray(d["matrix"], dtype=np.float64), d["method"], dict(d.get("options", {})),
                   bool(d.get("white_preserved", False)), np.asarray(d.get("used_patches", range(24)), dtype=int),
                   np.asarray(d.get("delta_e_before", np.zeros(24)), dtype=np.float64),
                   np.asarray(d.get("delta_e_after", np.zeros(24)), dtype=np.float64))


def _white_patch(measured: np.ndarray, used: np.ndarray) -> int:
    """Brightest unsaturated neutral patch (by measured green)."""
    neutral = [i for i in NEUTRAL_PATCHES if i in set(used.tolist())]
    if not neutral:
        raise ChartError("every neutral patch (last row) is saturated or excluded; lower the exposure")
    return int(max(neutral, key=lambda i: measured[i, 1]))


def fit_colour_correction(measured, *, reference=None, method: str = "Cheung 2004", white_preservation: bool = False,
                          saturated=None, exclude_saturated: bool = False, **options) -> ColourCorrection:
    """Least-squares colour-correction matrix from camera patch values to the reference (thesis §4.5.2).

    Parameters
    ----------
    measured : (24, 3) array_like or PatchStatistics
        Linear camera RGB of the patches, row by row (any exposure scale). A :class:`PatchStatistics` also
        supplies ``saturated``.
    reference : (24, 3) array_like, optional
        Target linear sRGB; default :func:`reference_srgb_linear`.
    method : str
        One of :data:`CCM_METHODS`; fitted by :func:`colour.characterisation.matrix_colour_correction`.
    white_preservation : bool
        Impose ``M w_meas = w_ref`` for the brightest unsaturated neutral patch (linear 3 × 3 only: Cheung 2004
        with ``terms=3``): the neutral maps exactly to neutral (see module).
    saturated : (24,) bool array_like, optional
        Saturated patches. By default they are an error; with ``exclude_saturated`` they are left out.
    exclude_saturated : bool
    **options
        Passed to colour-science: ``terms`` (Cheung 2004, default 3), ``degree`` and
        ``root_polynomial_expansion`` (Finlayson 2015, Vandermonde).

    Returns
    -------
    ColourCorrection

    Raises
    ------
    ChartError
        Wrong patch count, saturated patches (without ``exclude_saturated``), fewer usable patches than twice
        the number of unknowns per channel, or a rank-deficient (singular) system.
    """
    if method not in CCM_METHODS:
        raise ChartError(f"CCM method {method!r} is unknown; choose one of {list(CCM_METHODS)}")
    if isinstance(measured, PatchStatistics) and saturated is None:
        saturated = measured.saturated
    m = _check_patches(measured, "measured")
    r = reference_srgb_linear() if reference is None else _check_patches(reference, "reference")
    sat = np.zeros(24, bool) if saturated is None else np.asarray(saturated, dtype=bool)
    if sat.shape != (24,):
        raise ChartError(f"saturated must be (24,) bool, got shape {sat.shape}")
    if sat.any() and not exclude_saturated:
        names = [PATCH_NAMES[i] for i in np.flatnonzero(sat)]
        raise ChartError(f"patches {np.flatnonzero(sat).tolist()} {names} are saturated; lower the exposure or "
                         "pass exclude_saturated=True to leave them out")
    used = np.flatnonzero(~sat)
    if method == "Cheung 2004":
        options.setdefault("terms", 3)
    n_terms = _expanded(m[:1], method, options).shape[-1]
    if len(used) < 2 * n_terms:
        raise ChartError(f"only {len(used)} usable patches for a {method} fit with {n_terms} terms per channel "
                         f"(need {2 * n_terms}); lower the exposure so fewer patches saturate")
    X = _expanded(m[used], method, options)
    if np.linalg.matrix_rank(X, tol=1e-9 * max(np.abs(X).max(), 1e-300)) < n_terms:
        raise ChartError(f"the measured patch values are rank-deficient for {method} with {n_terms} terms "
                         "(e.g. a channel is constant or two channels are equal): the CCM is singular")
    colour = _colour()
    white = _white_patch(m, used)
    if white_preservation:
        if method != "Cheung 2004" or options.get("terms") != 3:
            raise ChartError("white_preservation needs the linear 3 × 3 matrix (method='Cheung 2004', terms=3)")
        M = _fit_white_preserving(m[used], r[used], m[white], r[white])
    else:
        M = np.asarray(colour.characterisation.matrix_colour_correction(m[used], r[used], method=method,
                                                                         **options), dtype=np.float64)
    ccm = ColourCorrection(M, method, dict(options), bool(white_preservation), used)
    before = m * (r[white, 1] / m[white, 1])  # exposure-only scaling (module docstring)
    after = apply_colour_correction(m, ccm)
    return ColourCorrection(M, method, dict(options), bool(white_preservation), used, delta_e_2000(before, r),
                            delta_e_2000(after, r))


def _expanded(rgb: np.ndarray, method: str, options: dict) -> np.ndarray:
    """colour-science's polynomial expansion of ``rgb`` for ``method`` (the design matrix of the fit)."""
    ch = _colour().characterisation
    if method == "Cheung 2004":
        return ch.matrix_augmented_Cheung2004(rgb, options.get("terms", 3))
    if method == "Finlayson 2015":
        return ch.polynomial_expansion_Finlayson2015(rgb, options.get("degree", 1),
                                                     options.get("root_polynomial_expansion", True))
    return ch.polynomial_expansion_Vandermonde(rgb, options.get("degree", 1))


def _fit_white_preserving(X: np.ndarray, Y: np.ndarray, w_meas: np.ndarray, w_ref: np.ndarray) -> np.ndarray:
    """3 × 3 M minimising ||X Mᵀ - Y||_F subject to M w_meas = w_ref (equality-constrained LS, [3]_).

    Each output row m_i solves min ||X m_i - y_i||² s.t. w · m_i = t_i; the KKT system
    [[2 XᵀX, w], [wᵀ, 0]] [m_i; λ] = [2 Xᵀ y_i; t_i] is shared by the three rows.
    """
    A = np.zeros((4, 4))
    A[:3, :3] = 2 * X.T @ X
    A[:3, 3] = A[3, :3] = w_meas
    rhs = np.vstack([2 * X.T @ Y, w_ref[None, :]])  # (4, 3): one column per output channel
    sol = np.linalg.solve(A, rhs)
    return sol[:3].T


def apply_colour_correction(rgb, ccm: ColourCorrection) -> np.ndarray:
    """Apply a fitted CCM to camera RGB.

    Parameters
    ----------
    rgb : (..., 3) array_like
        Linear camera RGB (an image (H, W, 3) or patch values (24, 3)), in the units the CCM was fitted in.
    ccm : ColourCorrection

    Returns
    -------
    (..., 3) float64 ndarray
        Linear sRGB (D65) by :func:`colour.characterisation.apply_matrix_colour_correction`; not clipped.
    """
    x = np.asarray(rgb, dtype=np.float64)
    if x.shape[-1:] != (3,):
        raise ChartError(f"rgb must be (..., 3), got shape {x.shape}")
    return np.asarray(_colour().characterisation.apply_matrix_colour_correction(x, ccm.matrix, method=ccm.method,
                                                                                **ccm.options))


# ---------------------------------------------------------------------------------------------- workflow
@dataclass(frozen=True, eq=False)
class ChartCalibration:
    """Result of :func:`calibrate_chart`.

    Parameters
    ----------
    corners : (4, 2) float64 ndarray
        Patch grid corners (row, col) used, pixels.
    detected : bool
        True when the corners came from the detector.
    patches : PatchStatistics
    colour_correction : ColourCorrection
    """

    corners: np.ndarray
    detected: bool
    patches: PatchStatistics
    colour_correction: ColourCorrection

    def delta_e_table(self) -> list[tuple[str, float, float]]:
        """(patch name, ΔE2000 before, after) per patch, row by row."""
        c = self.colour_correction
        return [(n, float(b), float(a)) for n, b, a in zip(PATCH_NAMES, c.delta_e_before, c.delta_e_after)]


def calibrate_chart(image, *, corners=None, margin: float = 0.2, statistic: str = "median",
                    saturation_level: float | None = None, method: str = "Cheung 2004",
                    white_preservation: bool = False, exclude_saturated: bool = False,
                    **options) -> ChartCalibration:
    """Chart step in one call: corners (given, else :func:`detect_chart`), :func:`patch_statistics`,
    :func:`fit_colour_correction`.

    Parameters
    ----------
    image : (H, W, 3) array_like
        Linear camera RGB of the chart (black level subtracted).
    corners : (4, 2) array_like, optional
        Patch grid corners (row, col); default: detect them.
    margin, statistic, saturation_level
        See :func:`patch_statistics`.
    method, white_preservation, exclude_saturated, **options
        See :func:`fit_colour_correction`.

    Returns
    -------
    ChartCalibration
    """
    img = _as_rgb(image, "image")
    detected = corners is None
    if detected:
        scale = float(np.iinfo(img.dtype).max) if img.dtype.kind in "ui" else max(float(np.max(img)), 1e-12)
        corners = detect_chart(img.astype(np.float32) / np.float32(scale))
    stats = patch_statistics(img, corners, margin=margin, statistic=statistic, saturation_level=saturation_level)
    ccm = fit_colour_correction(stats, method=method, white_preservation=white_preservation,
                                exclude_saturated=exclude_saturated, **options)
    return ChartCalibration(np.asarray(stats.corners), detected, stats, ccm)
