"""Torrance–Sparrow specular parameters of skin: one documented default, and a fit from images.

The thesis uses the Torrance–Sparrow model (§5.8, eqs. 5.6–5.12: Beckmann D with RMS slope m, the geometric
term G, the exact Fresnel F with index η) and takes ρs and m for each skin type from the MERL face-scan data
(ref. [124], [Wey06]_), but it prints no values (no table or number for ρs or m appears in Chapter 5). So
there are no thesis values to transcribe, and this module does not claim any per-skin-type values. The one
default, :data:`SKIN_SPECULAR_DEFAULT`, is the project renderer's lobe, ``TorranceSparrowParams()`` of
:mod:`napari_skinps.reflectance.torrance_sparrow` (ρs 0.15, m 0.35, η 1.38). The synthetic evidence (docs/polarisation-evidence.md)
is rendered with the same lobe. It is a plausible starting point, not a measurement of anyone's skin: fit ρs
and m to your own acquisition with :func:`fit_torrance_sparrow` (near-flat skin, separated specular images).

Conventions: ρs and m are those of thesis eq. 3.19 / 5.6 as implemented by
:func:`napari_skinps.reflectance.torrance_sparrow` (Beckmann RMS slope m; the image term is
``π ρs F D G / (n·v)``, radiance relative to a white Lambertian surface facing the light).

Per skin type: :class:`SpecularTable` holds one row (ρs, m, η, their SD, the number of fits and the source) per
skin type. The built-in table, :data:`BUILTIN_SPECULAR_TABLE`, has the single row ``"any"`` (the default lobe):
no per-type values could be verified. A laboratory builds its own table from fits of its subjects
(:func:`specular_table_from_fits`, ``skinps specular-table``), writes it as CSV (:func:`write_specular_table`)
and selects a row by skin type (:func:`skin_specular_params`, ``skinps polarisation --specular-table FILE
--skin-type TYPE``). Every row states where it comes from.

Public objects
--------------
SKIN_SPECULAR_DEFAULT    SkinSpecularDefault: the renderer's Torrance–Sparrow parameters and where they come from
BUILTIN_SPECULAR_TABLE   the one-row table ("any": the default lobe)
skin_specular_params     TorranceSparrowParams of a skin type in a table (unknown names list the valid ones)
SpecularTable, SpecularTableRow, read_specular_table, write_specular_table, specular_table_from_fits
                         re-exported from :mod:`napari_skinps.polarisation.lobe_tables`
fit_torrance_sparrow     least-squares fit of ρs and m (ρs in closed form, m by scipy.optimize); TorranceSparrowFit
specular_lobe            the lobe for shape from specular: fitted to the images, or a table's row

References
----------
.. [Wey06] T. Weyrich et al., "Analysis of human faces using a measurement-based skin reflectance model",
   ACM TOG 25(3), 1013–1024 (2006), doi:10.1145/1141911.1141987 (Torrance–Sparrow fits of 149 subjects;
   the thesis's "MERL database", ref. [124]; its values are not reproduced here).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..reflectance import SKIN_REFRACTIVE_INDEX, TorranceSparrowParams, torrance_sparrow
from .separation import PolarisationError
from .lobe_tables import (SpecularTable, SpecularTableRow, read_specular_table, specular_table_from_fits,
                             write_specular_table)

__all__ = ["BUILTIN_SPECULAR_TABLE", "SKIN_SPECULAR_DEFAULT", "SkinSpecularDefault", "SpecularTable",
           "SpecularTableRow", "TorranceSparrowFit", "fit_torrance_sparrow", "read_specular_table",
           "skin_specular_params", "specular_lobe", "specular_table_from_fits", "write_specular_table"]


@dataclass(frozen=True)
class SkinSpecularDefault:
    """A default specular lobe and its provenance.

    Parameters
    ----------
    params : TorranceSparrowParams
    source : str
        Where the values come from and how reliable they are.
    """

    params: TorranceSparrowParams
    source: str


#: The one default Torrance–Sparrow lobe: the renderer's ``TorranceSparrowParams()``.
SKIN_SPECULAR_DEFAULT = SkinSpecularDefault(
    TorranceSparrowParams(),
    "the project renderer's default lobe (reflectance.TorranceSparrowParams()); not a skin measurement: thesis "
    "§5.8 takes rho_s and m per skin type from the MERL data [124] without printing them; fit your own images "
    "with fit_torrance_sparrow")
#: The built-in table: one row, ``"any"``, the default lobe. No per-skin-type values are built in.
BUILTIN_SPECULAR_TABLE = SpecularTable((SpecularTableRow(
    "any", SKIN_SPECULAR_DEFAULT.params.rho_s, SKIN_SPECULAR_DEFAULT.params.m, SKIN_SPECULAR_DEFAULT.params.eta,
    source=SKIN_SPECULAR_DEFAULT.source),))


def skin_specular_params(skin_type: str | None = None, *, table: SpecularTable | None = None) -> TorranceSparrowParams:
    """Torrance–Sparrow parameters of a skin type.

    Parameters
    ----------
    skin_type : str, optional
        A row of ``table`` (case-insensitive). Default: the only row of a one-row table (e.g. ``"any"`` of the
        built-in table).
    table : SpecularTable, optional
        Default :data:`BUILTIN_SPECULAR_TABLE`, which has no per-type rows: the thesis (§5.8) takes ρs and m
        per skin type from the MERL face data without printing them, and none are verified here. Build a table
        from your own subjects with :func:`specular_table_from_fits`.

    Returns
    -------
    TorranceSparrowParams

    Raises
    ------
    PolarisationError
        The type is not in the table (the message lists the table's types), or no type given for a table with
        several rows.
    """
    table = BUILTIN_SPECULAR_TABLE if table is None else table
    if skin_type is None:
        if len(table.rows) != 1:
            raise PolarisationError(f"give a skin type; this table has: {', '.join(table.skin_types)}")
        skin_type = table.rows[0].skin_type
    if table is BUILTIN_SPECULAR_TABLE and str(skin_type).lower() != "any":
        raise PolarisationError(f"the built-in specular table has no values for skin type {skin_type!r}, only "
                                "'any' (the renderer's lobe): no per-skin-type values could be verified. Give a "
                                "table of your own (read_specular_table; skinps specular-table builds one from "
                                "fits) or fit the subject (fit_torrance_sparrow, --fit-specular)")
    return table.params(skin_type)


@dataclass(frozen=True)
class TorranceSparrowFit:
    """Result of :func:`fit_torrance_sparrow`.

    Parameters
    ----------
    params : TorranceSparrowParams
        Fitted ρs and m (η and the Fresnel form as given).
    rmse : float
        RMS residual (image units).
    relative_rmse : float
        ``rmse`` / mean observed specular intensity.
    n_observations : int
        Pixels × lights used.
    success : bool
        The search for m converged away from its bounds, the error depends on m (m is identifiable) and the lobe
        explains the images (R² ≥ :data:`MIN_FIT_R2`).
    r2 : float
        1 − SSE / (total sum of squares about the mean); NaN for constant images.
    message : str
        Why ``success`` is False ("" when it is True).
    """

    params: TorranceSparrowParams
    rmse: float
    relative_rmse: float
    n_observations: int
    success: bool
    r2: float = float("nan")
    message: str = ""


#: Least R² of a fit that :func:`fit_torrance_sparrow` reports as a success.
MIN_FIT_R2 = 0.5


def fit_torrance_sparrow(specular, light_dirs, *, normals=None, mask=None, eta: float = SKIN_REFRACTIVE_INDEX,
                         fresnel: str = "exact", light_gain=None, max_pixels: int = 20000,
                         seed: int = 0) -> TorranceSparrowFit:
    """Fit ρs and m of the Torrance–Sparrow lobe to specular images of near-flat skin.

    Minimises ``Σ (S_k(x) − ρs · g_k · TS₁(n(x), l_k; m))²`` over the pixels of ``mask`` and all lights
    (``TS₁``: the lobe with ρs = 1). ρs enters linearly, so for each m it has the closed form
    ``ρs(m) = max(0, ⟨f, S⟩ / ⟨f, f⟩)`` with ``f = g·TS₁(m)`` (variable projection); the remaining 1-D problem in
    m ∈ [0.02, 2] is solved on a log grid of 40 values and refined by bounded Brent search
    (:func:`scipy.optimize.minimize_scalar`) around the best one. ρs is therefore in the images' units (camera
    counts or relative radiance alike) and there is no start value to choose.

    Parameters
    ----------
    specular : (K, H, W) array_like
        Specular images (e.g. :attr:`PolarisationSeparation.specular` of one channel). In camera counts ρs comes
        out in counts; divide by the count of a white Lambertian surface facing the light for the model's units.
    light_dirs : (K, 3) array_like
    normals : (H, W, 3) array_like, optional
        Surface normals; default ``(0, 0, 1)`` (near-flat skin facing the camera). Diffuse PS normals are a good
        choice for gently curved skin.
    mask : (H, W) bool array_like, optional
        Pixels to use.
    eta : float
        Refractive index (kept fixed).
    fresnel : {"exact", "schlick"}
    light_gain : (K,) array_like, optional
        Per-light factor on the model (``f_par − f_cr`` of
        :func:`napari_skinps.synthetic.rendering_polarised.specular_polarisation` for separated polarised images).
    max_pixels : int
        Random subsample of the mask (seeded) to bound the cost.
    seed : int

    Returns
    -------
    TorranceSparrowFit
    """
    S = np.asarray(specular, np.float64)
    if S.ndim != 3 or not np.all(np.isfinite(S)):
        raise PolarisationError(f"specular must be a finite (K, H, W) array, got shape {S.shape}")
    K, H, W = S.shape
    L = np.asarray(light_dirs, np.float64)
    if L.shape != (K, 3):
        raise PolarisationError(f"light_dirs must be ({K}, 3), got {L.shape}")
    n = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (H, W, 3)) if normals is None else np.asarray(normals, np.float64)
    if n.shape != (H, W, 3):
        raise PolarisationError(f"normals must be ({H}, {W}, 3), got {n.shape}")
    m = np.ones((H, W), bool) if mask is None else np.asarray(mask, bool)
    if m.shape != (H, W) or not m.any():
        raise PolarisationError(f"mask must be a non-empty ({H}, {W}) bool array")
    g = np.ones(K) if light_gain is None else np.asarray(light_gain, np.float64).reshape(K)
    idx = np.flatnonzero(m)
    if idx.size > max_pixels:
        idx = np.sort(np.random.default_rng(seed).choice(idx, int(max_pixels), replace=False))
    nn = n.reshape(-1, 3)[idx]
    obs = S.reshape(K, -1)[:, idx]
    if not np.any(obs > 0):
        raise PolarisationError("specular images are all zero in the mask; nothing to fit")

    def project(m_):
        """``(ρs(m), SSE)`` of the best amplitude at roughness m."""
        f = torrance_sparrow(nn, L, rho_s=1.0, m=m_, eta=eta, fresnel=fresnel) * g[:, None]
        ff = float(np.sum(f * f))
        rho = max(0.0, float(np.sum(f * obs)) / ff) if ff > 0 else 0.0
        return rho, float(np.sum((rho * f - obs) ** 2))

    lo, hi = 0.02, 2.0
    grid = np.geomspace(lo, hi, 40)
    sse = np.array([project(v)[1] for v in grid])
    i = int(np.argmin(sse))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    from scipy.optimize import minimize_scalar  # here: the CLI parser imports this module (scipy.optimize ~0.1 s)

    sol = minimize_scalar(lambda v: project(v)[1], bounds=(a, b), method="bounded", options={"xatol": 1e-5})
    m_fit = float(sol.x) if sol.success and sol.fun <= sse[i] else float(grid[i])
    rho, err = project(m_fit)
    rmse = float(np.sqrt(err / obs.size))
    rel = rmse / max(float(obs.mean()), 1e-300)
    sst = float(np.sum((obs - obs.mean()) ** 2))
    r2 = 1.0 - err / sst if sst > 0 else float("nan")
    problems = []
    if not sol.success:
        problems.append("the search for m did not converge")
    if i <= 1 or i >= grid.size - 2:  # a spike no normal reaches, or a lobe flat over all observations
        problems.append(f"m ran to its search bound ({m_fit:.3g})")
    if sse.max() < 1.01 * sse.min():
        problems.append("the error hardly depends on m (e.g. every light at one angle to flat normals)")
    if not r2 >= MIN_FIT_R2:
        problems.append(f"the lobe explains little of the images (R² {r2:.2f} < {MIN_FIT_R2})")
    if rho <= 0:
        problems.append("no positive amplitude fits")
    return TorranceSparrowFit(TorranceSparrowParams(rho_s=rho, m=m_fit, eta=eta, fresnel=fresnel),
                              rmse, rel, int(obs.size), not problems, r2, "; ".join(problems))


def specular_lobe(specular, light_dirs, *, diffuse=None, mask=None, fit: bool = False, skin_type: str | None = None,
                  table: SpecularTable | None = None):
    """The Torrance–Sparrow lobe for shape from specular, as the CLI and the dock choose it.

    Parameters
    ----------
    specular : (K, H, W) array_like
        One channel's separated specular images.
    light_dirs : (K, 3) array_like
    diffuse : (K, H, W) array_like, optional
        The same channel's diffuse images: the fit then uses their Lambertian PS normals instead of flat ones
        (better on gently curved skin; on a 16° sinusoid m came out 0.30 for a true 0.35, against a degenerate
        fit with flat normals).
    mask : (H, W) bool array_like, optional
    fit : bool
        Fit ρs and m to these images (:func:`fit_torrance_sparrow`); ``skin_type`` and ``table`` must then be
        None.
    skin_type, table
        Otherwise the row of a table (:func:`skin_specular_params`; default the built-in ``"any"``).

    Raises
    ------
    PolarisationError
        The fit failed (``TorranceSparrowFit.message`` says why): its values are not used.

    Returns
    -------
    (TorranceSparrowParams, TorranceSparrowFit or None)
        With a fit, its amplitude is in the images' units (shape from specular keeps it, ``fit_scale=False``);
        a table's lobe has its amplitude fitted by shape from specular (``fit_scale=True``).
    """
    if fit:
        if skin_type is not None or table is not None:
            raise PolarisationError("fitting the lobe to the images replaces a skin type / table; give one or the "
                                    "other")
        normals = None
        if diffuse is not None:
            from ..reconstruction.photometric_stereo import photometric_stereo

            normals = photometric_stereo(np.asarray(diffuse, np.float32), light_dirs, mask=mask).normals
            normals = np.where(np.isfinite(normals), normals, (0.0, 0.0, 1.0))
        result = fit_torrance_sparrow(specular, light_dirs, normals=normals, mask=mask)
        if not result.success:
            raise PolarisationError(f"the Torrance–Sparrow fit failed: {result.message}; use the default lobe, a "
                                    "specular table row, or images with lights at two or more elevations")
        return result.params, result
    return skin_specular_params(skin_type, table=table), None
