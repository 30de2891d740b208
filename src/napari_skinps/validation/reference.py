"""Accuracy against a reference device (thesis §4.6.1, §4.7.1; Tables 4.1, 4.2, 4.5–4.7).

Our heights (per channel: red, green, blue, white; per method: ``"ps"`` = the photometric-stereo heights, or a
corrected height passed in) are registered onto the reference (:func:`napari_skinps.validation.registration.register`,
once per subject on one channel, the same transform for every channel: they share the camera), resampled onto
the reference grid and compared there.

Definitions (over the *valid* pixels: finite in both maps on the reference grid, inside the optional mask)
-------------------------------------------------------------------------------------------------------
* height error ``e = h − h_ref − (a + b·col + c·row)``: the least-squares plane of the difference removed
  (piston and tilt: heights from gradients have no absolute level, the replica's tilt is arbitrary).
  ``rms_height_mm = sqrt(mean(e²))``.
* normals ``n``, ``n_ref`` from each height's central-difference gradients on the reference grid
  (``n = (−p, −q, 1)/‖·‖``, ``p = ∂z/∂x``, ``q = ∂z/∂y``; our height after the plane above is removed).
  ``l2_normal_error = mean ‖n − n_ref‖₂`` (dimensionless, ``= 2 sin(θ/2)`` for an angle θ between them) and
  ``mean_angle_deg = mean θ``.

Public objects
--------------
HeightComparison         metrics + error maps of one height against the reference.
compare_heights          compare a height already on the reference grid.
SubjectValidation        one subject: registration + comparisons per (method, channel).
validate_against_reference  register + resample + compare many heights of one subject.
ValidationTable          per-subject rows; ``summary()`` mean and SD per group × method × channel; CSV/Markdown.
method_label             a method as a reader names it ("photometric stereo (least squares) + DCT Poisson").
error_map_limit_um       the symmetric colour limit ±L (µm) to show a height-error map with, never below a floor.
ERROR_MAP_FLOOR_UM       that floor's default: the PRIMOS 4's vertical resolution, 2 µm.
simulate_reference       a PRIMOS-like reference from a known surface (tests, benchmarks, demos).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .registration import Registration, RegistrationError, register
from .registration_coarse import check_pixel_size
from .metrics import ValidationError, height_error

__all__ = ["ERROR_MAP_FLOOR_UM", "METRICS", "HeightComparison", "error_map_limit_um", "method_label", "SubjectValidation", "ValidationTable", "compare_heights",
           "simulate_reference", "validate_against_reference"]

#: Table metrics: field name → (column title, unit factor from the stored value, number format).
METRICS = {
    "rms_height_mm": ("RMS height error (µm)", 1000.0, "{:.2f}"),
    "l2_normal_error": ("l2-norm normal error", 1.0, "{:.4f}"),
    "mean_angle_deg": ("mean normal angle error (°)", 1.0, "{:.2f}"),
}

#: Default floor of an error map's colour limits, µm: the PRIMOS 4's vertical resolution (thesis §4.6.1), the
#: reference device's own noise; a smaller difference is not an error anyone can see or act on.
ERROR_MAP_FLOOR_UM = 2.0

#: How a reader names the PS estimators and the integrators (:func:`method_label`).
PS_ESTIMATOR_LABELS = {"lsq": "least squares", "robust": "robust least squares"}
INTEGRATOR_LABELS = {"dct": "DCT Poisson", "fft": "Frankot–Chellappa FFT", "lsq": "masked least squares"}


def method_label(method: str, parameters: dict | None = None) -> str:
    """A row's method as a reader names it, e.g. ``"photometric stereo (least squares) + DCT Poisson"``.

    Parameters
    ----------
    method : str
        ``"ps"`` (the channel heights) or a correction method's name (``"gradient_spread"``).
    parameters : dict, optional
        The reconstruction's parameters (``ps_method``, ``integrators_used``: a ``Reconstruction.parameters`` or
        a report's ``"parameters"``) or a correction's record (``integrator``); without them only the method.
    """
    p = parameters or {}
    used = p.get("integrators_used")
    names = list(dict.fromkeys(used.values())) if isinstance(used, dict) and used else \
        [p["integrator"]] if p.get("integrator") else []
    integrators = " / ".join(INTEGRATOR_LABELS.get(n, n) for n in names)
    if method == "ps":
        est = p.get("ps_method")
        head = f"photometric stereo ({PS_ESTIMATOR_LABELS.get(est, est)})" if est else "photometric stereo"
    else:
        head = f"{method.replace('_', ' ')} correction"
    return f"{head} + {integrators}" if integrators else head


def error_map_limit_um(height_error_mm, floor_um: float = ERROR_MAP_FLOOR_UM) -> float:
    """Symmetric colour limit ±L (µm) of a signed height-error map: ``floor_um``, or ``P99.5(|e|)`` rounded up to
    1, 2, 3, 4 or 5 × 10ᵏ µm when that is larger.

    The 99.5th percentile leaves out the few worst pixels at the overlap's edge; the floor keeps a perfect
    match (numerical noise of 10⁻³ µm) from being stretched over the whole colour map. The round limit is one a
    reader reads at a glance, and one napari's colour bar labels at both ends.

    Parameters
    ----------
    height_error_mm : array_like
        The error map, mm (NaN where not compared).
    floor_um : float
        The smallest limit, µm (default :data:`ERROR_MAP_FLOOR_UM`; e.g. the reference device's noise).
    """
    if not (np.isfinite(floor_um) and floor_um > 0):
        raise ValidationError(f"the error map's floor must be a positive number of µm, got {floor_um!r}",
                              setting="error_map_floor_um")
    e = np.abs(np.asarray(height_error_mm, dtype=np.float64))
    e = e[np.isfinite(e)]
    top = 1000.0 * float(np.percentile(e, 99.5)) if e.size else 0.0
    if top <= floor_um:
        return float(floor_um)
    decade = 10.0 ** np.floor(np.log10(top))
    # (within 0.1 %: a round error plus numerical noise keeps its round limit)
    return float(decade * next(m for m in (1, 2, 3, 4, 5, 10) if m * decade >= top * (1 - 1e-3)))


@dataclass(frozen=True, eq=False)
class HeightComparison:
    """One height against the reference, on the reference grid.

    Parameters
    ----------
    rms_height_mm : float
        RMS of the plane-removed height difference, mm.
    l2_normal_error : float
        Mean ``‖n − n_ref‖₂`` (dimensionless).
    mean_angle_deg : float
        Mean angle between ``n`` and ``n_ref``, degrees.
    n_pixels : int
    height_error_mm : (Hr, Wr) float32 ndarray
        Plane-removed ``h − h_ref``, mm; NaN outside the valid pixels.
    normal_error : (Hr, Wr) float32 ndarray
        ``‖n − n_ref‖₂`` per pixel; NaN outside the valid pixels.
    """

    rms_height_mm: float
    l2_normal_error: float
    mean_angle_deg: float
    n_pixels: int
    height_error_mm: np.ndarray = field(repr=False)
    normal_error: np.ndarray = field(repr=False)

    def metrics(self) -> dict:
        return {k: getattr(self, k) for k in (*METRICS, "n_pixels")}


def compare_heights(height, reference, *, pixel_size_mm: float, mask=None,
                    _reference_normals=None) -> HeightComparison:
    """Compare a height already resampled onto the reference grid (see the module docstring for definitions).

    Parameters
    ----------
    height, reference : (Hr, Wr) array_like
        Heights, mm, NaN where invalid.
    pixel_size_mm : float
        Pixel size of the reference grid, mm.
    mask : (Hr, Wr) bool array_like, optional
        Pixels to compare (default: all where both are finite).
    """
    from ..synthetic.rendering import normals_from_height

    h = np.asarray(height, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)
    px = check_pixel_size(pixel_size_mm, "pixel_size_mm")
    if h.ndim != 2 or h.shape != ref.shape:
        raise ValidationError(f"height must have the reference's shape {ref.shape}, got {h.shape}")
    err = height_error(h, ref, mask, remove="plane").astype(np.float64)
    aligned = ref + err  # our height with piston and tilt relative to the reference removed
    n = normals_from_height(aligned, px)
    n_ref = normals_from_height(ref, px) if _reference_normals is None else _reference_normals
    valid = np.isfinite(err) & np.isfinite(n).all(-1) & np.isfinite(n_ref).all(-1)
    if valid.sum() < 16:
        raise ValidationError(f"only {int(valid.sum())} pixels are comparable; the maps barely overlap")
    d = n.astype(np.float64) - n_ref
    l2 = np.sqrt(np.einsum("hwi,hwi->hw", d, d))
    # unit normals: ‖n − n_ref‖ = 2 sin(θ/2), so the angle follows without the cross products of
    # validation.metrics.angular_error_deg (same value, well conditioned at small angles too)
    ang = np.degrees(2.0 * np.arcsin(np.clip(l2[valid] / 2.0, 0.0, 1.0)))
    e = err[valid]
    return HeightComparison(
        rms_height_mm=float(np.sqrt(np.mean(e * e))), l2_normal_error=float(l2[valid].mean()),
        mean_angle_deg=float(ang.mean()), n_pixels=int(valid.sum()),
        height_error_mm=np.where(valid, err, np.nan).astype(np.float32),
        normal_error=np.where(valid, l2, np.nan).astype(np.float32))


@dataclass(frozen=True, eq=False)
class SubjectValidation:
    """One subject: the registration and a :class:`HeightComparison` per ``(method, channel)``."""

    registration: Registration
    comparisons: dict
    subject_id: str = ""
    group: str = ""
    reference_pixel_size_mm: float = 0.0

    def rows(self) -> list[dict]:
        return [{"subject_id": self.subject_id, "group": self.group, "method": m, "channel": c, **cmp.metrics(),
                 "icp_rms_mm": self.registration.rms_mm}
                for (m, c), cmp in self.comparisons.items()]


def validate_against_reference(heights: dict, reference, *, pixel_size_mm: float, reference_pixel_size_mm: float,
                               register_on: tuple[str, str] | None = None, registration: Registration | None = None,
                               subject_id: str = "", group: str = "", progress=None,
                               **register_options) -> SubjectValidation:
    """Register, resample and compare every height of one subject.

    Parameters
    ----------
    heights : dict of str to dict of str to (H, W) array_like
        ``{method: {channel: height}}``, e.g. ``{"ps": {"red": h_r, "green": h_g}, "spread": {"rgb": h_c}}``;
        heights in mm on our grid, NaN outside the mask.
    reference : (Hr, Wr) array_like
        Reference height, mm, NaN where invalid.
    pixel_size_mm, reference_pixel_size_mm : float
    register_on : (method, channel), optional
        The height used for the registration (default ``("ps", "red")`` when present, else the first one).
    registration : Registration, optional
        Reuse a registration instead of computing one.
    subject_id, group : str
        Labels carried into the table rows.
    progress : callable ``(message, fraction)``, optional
    **register_options
        Passed to :func:`~napari_skinps.validation.registration.register` (``coarse``, ``markers``, ``icp``, ...).

    Raises
    ------
    RegistrationError
        The registration did not converge (its message says why): no table is built on it.
    """
    if not heights or not all(isinstance(v, dict) and v for v in heights.values()):
        raise ValidationError("heights must be {method: {channel: height}} with at least one height")
    ps = check_pixel_size(pixel_size_mm, "pixel_size_mm")
    rps = check_pixel_size(reference_pixel_size_mm, "reference_pixel_size_mm")
    ref = np.asarray(reference, dtype=np.float64)
    flat = {(m, c): np.asarray(h, dtype=np.float64) for m, chans in heights.items() for c, h in chans.items()}
    shapes = {k: v.shape for k, v in flat.items()}
    if len(set(shapes.values())) != 1:
        raise ValidationError(f"heights must all have the same shape, got {shapes}")
    if register_on is None:
        register_on = ("ps", "red") if ("ps", "red") in flat else next(iter(flat))
    if register_on not in flat:
        raise ValidationError(f"register_on={register_on!r} is not among the heights {list(flat)}")
    report = progress or (lambda message, fraction: None)
    if registration is None:
        report(f"registering {subject_id or 'subject'} on {register_on[1]} ({register_on[0]})", 0.0)
        registration = register(flat[register_on], ref, pixel_size_mm=ps, reference_pixel_size_mm=rps,
                                **register_options)
    if not registration.converged:
        raise RegistrationError(f"registration of {subject_id or 'the subject'} did not converge: "
                                f"{registration.message}")
    from ..synthetic.rendering import normals_from_height

    comparisons = {}
    resample = registration.resampler(ref, pixel_size_mm=ps, reference_pixel_size_mm=rps)
    n_ref = normals_from_height(ref, rps)  # shared by every comparison
    for i, (key, h) in enumerate(flat.items()):
        report(f"comparing {key[1]} ({key[0]})", 0.2 + 0.8 * i / len(flat))
        comparisons[key] = compare_heights(resample(h), ref, pixel_size_mm=rps, _reference_normals=n_ref)
    report("done", 1.0)
    return SubjectValidation(registration, comparisons, subject_id, group, rps)


@dataclass(frozen=True)
class ValidationTable:
    """Per-subject metric rows (``subject_id, group, method, channel, <metrics>, n_pixels, icp_rms_mm``)."""

    rows: tuple = ()

    def summary(self) -> list[dict]:
        """Mean and sample SD (``ddof=1``; NaN for a single subject) per group × method × channel."""
        keys = list(dict.fromkeys((r["group"], r["method"], r["channel"]) for r in self.rows))
        out = []
        for g, m, c in keys:
            sel = [r for r in self.rows if (r["group"], r["method"], r["channel"]) == (g, m, c)]
            rec = {"group": g, "method": m, "channel": c, "n_subjects": len(sel)}
            for k in METRICS:
                v = np.array([r[k] for r in sel], dtype=np.float64)
                rec[f"{k}_mean"] = float(v.mean())
                rec[f"{k}_sd"] = float(v.std(ddof=1)) if v.size > 1 else float("nan")
            out.append(rec)
        return out

    def columns(self) -> list[tuple[str, str]]:
        """(method, channel) columns in first-seen order: ``"ps"`` channels first, as in the thesis."""
        cols = list(dict.fromkeys((r["method"], r["channel"]) for r in self.rows))
        return sorted(cols, key=lambda mc: (mc[0] != "ps", cols.index(mc)))

    def to_markdown(self) -> str:
        """One table per metric in the thesis's format (Tables 4.5–4.7): rows group × {Mean, SD}."""
        cols, summ = self.columns(), {(s["group"], s["method"], s["channel"]): s for s in self.summary()}
        groups = list(dict.fromkeys(r["group"] for r in self.rows))
        head = [c if m == "ps" else m if c == "corrected" else f"{c} ({m})" for m, c in cols]
        parts = []
        for k, (title, factor, fmt) in METRICS.items():
            lines = [f"### {title}", "", "| Group | | " + " | ".join(head) + " |",
                     "|---|---|" + "---:|" * len(cols)]
            for g in groups:
                for stat in ("mean", "sd"):
                    cells = []
                    for m, c in cols:
                        v = summ.get((g, m, c), {}).get(f"{k}_{stat}", float("nan"))
                        cells.append("–" if not np.isfinite(v) else fmt.format(v * factor))
                    lines.append(f"| {(g or 'all') if stat == 'mean' else ''} | {'Mean' if stat == 'mean' else 'SD'} | "
                                 + " | ".join(cells) + " |")
            n = {g: max(s["n_subjects"] for s in self.summary() if s["group"] == g) for g in groups}
            lines += ["", "Subjects per group: " + ", ".join(f"{g or 'all'} {n[g]}" for g in groups), ""]
            parts.append("\n".join(lines))
        return "\n".join(parts)

    def subjects_markdown(self) -> str:
        """One table per metric with a row per subject (thesis Tables 4.1 and 4.2), group in the first column."""
        cols = self.columns()
        head = [c if m == "ps" else m if c == "corrected" else f"{c} ({m})" for m, c in cols]
        values = {(r["subject_id"], r["method"], r["channel"]): r for r in self.rows}
        subjects = list(dict.fromkeys((r["subject_id"], r["group"]) for r in self.rows))
        parts = []
        for k, (title, factor, fmt) in METRICS.items():
            lines = [f"### {title}, per subject", "", "| Subject | Group | " + " | ".join(head) + " |",
                     "|---|---|" + "---:|" * len(cols)]
            for sid, g in subjects:
                cells = [fmt.format(values[(sid, m, c)][k] * factor) if (sid, m, c) in values else "–"
                         for m, c in cols]
                lines.append(f"| {sid} | {g or 'all'} | " + " | ".join(cells) + " |")
            parts.append("\n".join(lines + [""]))
        return "\n".join(parts)

    def to_csv_text(self, *, summary: bool = False) -> str:
        import csv
        import io

        rows = self.summary() if summary else list(self.rows)
        buf = io.StringIO()
        if rows:
            w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
            w.writeheader()
            w.writerows(rows)
        return buf.getvalue()


def simulate_reference(height, *, pixel_size_mm: float, reference_pixel_size_mm: float, shape,
                       rotation_deg: float, origin_mm, scale: float = 1.0, tilt=(0.0, 0.0), piston_mm: float = 0.0,
                       noise_mm: float = 0.0, seed: int = 0):
    """A PRIMOS-like reference of a known surface: other pixel size, smaller field, rotated, shifted, tilted.

    Reference pixel ``(r, c)`` at ``X = (c·rps, −r·rps)`` sees the surface at ``X_ours = scale·R(θ)·X +
    origin_mm`` (cubic-spline interpolation of ``height``); its value is ``(h − piston_mm)/scale`` plus the
    plane ``tilt[0]·x + tilt[1]·y`` plus Gaussian noise of SD ``noise_mm``. ``scale ≠ 1`` models a reference
    whose stated pixel size is off by that factor.

    Returns
    -------
    reference : (Hr, Wr) float32 ndarray
        mm, NaN where the field leaves ``height``.
    matrix : (3, 3) float64 ndarray
        The true planar transform reference mm → ours mm.
    """
    from scipy import ndimage

    h = np.asarray(height, dtype=np.float64)
    rows, cols = np.indices(tuple(shape))
    x, y = cols * reference_pixel_size_mm, -rows * reference_pixel_size_mm
    t = np.radians(rotation_deg)
    M = np.array([[scale * np.cos(t), -scale * np.sin(t), origin_mm[0]],
                  [scale * np.sin(t), scale * np.cos(t), origin_mm[1]], [0, 0, 1]])
    xo, yo = M[0, 0] * x + M[0, 1] * y + M[0, 2], M[1, 0] * x + M[1, 1] * y + M[1, 2]
    coords = [-yo / pixel_size_mm, xo / pixel_size_mm]
    z = ndimage.map_coordinates(np.nan_to_num(h), coords, order=3, cval=np.nan)
    inside = ndimage.map_coordinates(np.isfinite(h).astype(np.float32), coords, order=1, cval=0) > 0.999
    rng = np.random.default_rng(seed)
    ref = (z - piston_mm) / scale + tilt[0] * x + tilt[1] * y + rng.normal(0.0, noise_mm, z.shape)
    return np.where(inside, ref, np.nan).astype(np.float32), M

