"""Light-transport building blocks of the synthetic renderer (Qt-free, vectorised).

The effects :func:`napari_skinps.synthetic.rendering.render_height_field` adds to local shading: which pixels a
light reaches (cast shadows, ``lit_k``), the light the facets of a height field exchange (Lambertian
interreflection, 𝒢) and the light spread under the surface (subsurface scattering, ``K_c``); see the image
formation in :mod:`napari_skinps.synthetic.rendering`. Same frame and units: orthographic camera looking down −z,
x right (+column), y up (−row), heights and lengths in mm, distant lights ``(K, 3)`` toward the light.

Public objects
--------------
cast_shadows                 (K, H, W) cast-shadow masks of a height field (horizon march)
interreflection_irradiance   one bounce 𝒢 of Lambertian interreflection (gather along straight rays)
InterreflectionParams        frozen record: bounces, gather radius (mm), number of rays
subsurface_kernel            normalised radial kernel ``exp(−r/ℓ)/(2πℓ r)``
subsurface_scatter           ``(1 − f)·I + f·(K ∗ I)`` (FFT convolution)
SubsurfaceParams             frozen record: spread scale, fraction (one or per channel), penetration depth
PENETRATION_DEPTH_MM         penetration depth δ_c of light in skin per channel (thesis §4.2), mm
SKIN_OPTICS                  measured skin σ_s', σ_a per channel (Jensen et al. 2001, Skin1), mm⁻¹
diffusion_length_mm          1/σ_tr = 1/√(3σ_a(σ_a + σ_s')), the diffusion length (Jensen et al. 2001)
DIFFUSION_LENGTH_MM          the default spread length per channel: 1/σ_tr of SKIN_OPTICS
SUBSURFACE_FRACTION          default spread fraction per channel (0.5 in every channel, see below)
SUBSURFACE_SOURCE            the citation of the defaults, written into rendered acquisitions' metadata

Approximations (documented, deliberate)
---------------------------------------
* **Cast shadows**: a horizon march along the light's projected direction, sampling the height map with
  linear interpolation across the minor axis (unit steps for 32 steps, then steps growing ~6 %); points
  outside the image do not occlude.
* **Interreflection** 𝒢 (one bounce between height-field facets; repeated for more): the irradiance at x from
  the Lambertian exitance B of its neighbours y within ``radius_mm``,
  ``𝒢[B](x) = ∫ B(y) cosθx cosθy V(x,y) / (π r²) dA_y``, written for a height field as
  ``∫ B(y) [n_x·d]₊ [ñ_y·(−d)]₊ V / (π r⁴) dx dy`` with ``d = y − x``, ``ñ_y = (−p, −q, 1)`` (the un-normalised
  normal, whose length cancels the area element), evaluated in polar coordinates around x along 8/16/32
  rays of primitive integer directions (exactly straight, so no interpolation), one sample per pixel
  crossing, visibility V by the running horizon angle along each ray. The limited radius ignores
  interreflection between features farther apart than ``radius_mm``; specular light does not bounce; the
  subsurface spread is applied after the bounces (the two linear operators are commuted). Checked against
  the closed-form one-bounce irradiance inside a V-groove (tests/test_light_transport.py).
* **Subsurface scattering**: a fraction ``f`` of the diffuse exitance is spread with a normalised radial
  profile ``K(r) ∝ exp(−r/ℓ)/r`` (mean radius ℓ), with ``ℓ = scale · ℓ_c``. The defaults are derived from
  published skin optics, not chosen for an outcome: ℓ_c = 1/σ_tr, the diffusion length of the dipole model
  (Jensen et al. 2001, eq. 5: the dipole's radial profile falls as ``exp(−σ_tr r)``, the kernel's decay),
  from the measured σ_s', σ_a of their "Skin1" (Fig. 5; :data:`SKIN_OPTICS`): red 3.67 mm, green 1.37 mm,
  blue 0.68 mm. The fraction is **one value for every channel**, ``f = 0.5``, so that the channels differ
  only by their published optics. It is not derived: a homogeneous dipole spreads all the diffuse light (a
  least-squares fit of the transfer of ``(1 − f)·δ + f·K_ℓ`` to the dipole's, η = 1.4, wavelengths
  0.2–10 mm, gives f = 1.00 for every channel of Skin1 and Skin2), while real skin returns part of it after a
  few scattering events in the epidermis near where it entered (layered skin, Donner & Jensen 2005), which
  one exponential kernel cannot represent; 0.5 is the renderer's value of before 2026-12-15. With f = 1 the
  red channel's wrinkles come out at 0.22 of their depth (green 0.40, blue 0.60; with 0.5: 0.60, 0.72,
  0.85; the path-traced Skin1 slab of the physics bench: 0.42, 0.53, 0.60). Until 2026-12-20 the default was
  ``ℓ = 0.5 δ_c`` (thesis §4.2 penetration depths) with fractions red 0.5, green/blue 0.1 (illustrative values
  that made green/blue too deep, as the thesis measured).

References
----------
.. [Nay91] S. K. Nayar, K. Ikeuchi, T. Kanade, "Shape from interreflections", IJCV 6(3), 173–195 (1991),
   doi:10.1007/BF00055148 (Lambertian interreflection kernel; V-groove analysis).
.. [KvD83] J. J. Koenderink, A. J. van Doorn, "Geometrical modes as a general method to treat diffuse
   interreflections in radiometry", JOSA 73(6), 843–850 (1983).
.. [Jen01] H. W. Jensen et al., "A practical model for subsurface light transport", SIGGRAPH 2001 (dipole
   diffusion profile, exponential fall-off with the effective attenuation 1/δ).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.fft

from .errors import SyntheticError

__all__ = [
    "DIFFUSION_LENGTH_MM",
    "PENETRATION_DEPTH_MM",
    "SKIN_OPTICS",
    "SUBSURFACE_FRACTION",
    "SUBSURFACE_SOURCE",
    "InterreflectionParams",
    "SubsurfaceParams",
    "cast_shadows",
    "diffusion_length_mm",
    "interreflection_irradiance",
    "subsurface_kernel",
    "subsurface_scatter",
]

#: Penetration depth (1/e) of light in skin, thesis §4.2 (after its ref. [79]).
PENETRATION_DEPTH_MM = {"red": 1.6, "green": 0.9, "blue": 0.7}

#: Measured reduced scattering σ_s' and absorption σ_a (mm⁻¹) of skin per channel: H. W. Jensen, S. R.
#: Marschner, M. Levoy, P. Hanrahan, "A practical model for subsurface light transport", SIGGRAPH 2001,
#: Fig. 5, "Skin1" (the same values the physics bench renders, benchmarks/physics/scenes.py).
SKIN_OPTICS = {"red": (0.74, 0.032), "green": (0.88, 0.17), "blue": (1.01, 0.48)}


def diffusion_length_mm(sigma_s_reduced: float, sigma_a: float) -> float:
    """``1/σ_tr``, ``σ_tr = √(3σ_a(σ_a + σ_s'))`` (mm, from mm⁻¹): the dipole's decay length (Jensen et al. 2001)."""
    return 1.0 / float(np.sqrt(3.0 * sigma_a * (sigma_a + sigma_s_reduced)))


#: Default spread length ℓ_c per channel (mm): the diffusion length of :data:`SKIN_OPTICS`.
DIFFUSION_LENGTH_MM = {c: round(diffusion_length_mm(*SKIN_OPTICS[c]), 3) for c in ("red", "green", "blue")}

#: Default fraction of the diffuse exitance spread under the surface: one value for every channel (module
#: docstring: the homogeneous dipole would give 1; layered skin returns part of the light near its entry).
SUBSURFACE_FRACTION = {"red": 0.5, "green": 0.5, "blue": 0.5}
#: Where the default spread comes from (written into rendered acquisitions' metadata, e.g. the bundled sample).
SUBSURFACE_SOURCE = ("length = diffusion length 1/sigma_tr of Jensen, Marschner, Levoy & Hanrahan (2001) 'A practical "
                     "model for subsurface light transport', SIGGRAPH, Fig. 5 Skin1 (sigma_s' 0.74/0.88/1.01, sigma_a "
                     "0.032/0.17/0.48 per mm, red/green/blue); fraction 0.5 in every channel (not derived)")


# ----------------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class InterreflectionParams:
    """Lambertian interreflection between height-field facets.

    Parameters
    ----------
    bounces : int
        Number of bounces (≥ 1), each one application of the same gather operator.
    radius_mm : float
        Neighbourhood radius of the gather (mm). Features farther apart do not exchange light.
    n_directions : {8, 16, 32}
        Rays around each pixel (primitive integer directions).
    """

    bounces: int = 2
    radius_mm: float = 1.0
    n_directions: int = 16

    def __post_init__(self):
        if int(self.bounces) < 1:
            raise SyntheticError(f"bounces must be >= 1, got {self.bounces}")
        if not self.radius_mm > 0:
            raise SyntheticError(f"radius_mm must be > 0, got {self.radius_mm}")
        if self.n_directions not in _DIRECTION_BASES:
            raise SyntheticError(f"n_directions must be one of {sorted(_DIRECTION_BASES)}, got {self.n_directions}")


@dataclass(frozen=True)
class SubsurfaceParams:
    """Subsurface spread of the diffuse light.

    Parameters
    ----------
    scale : float
        Mean lateral spread ℓ = ``scale`` × the channel's length (:meth:`depth_mm`).
    fraction : float or dict
        Fraction (0–1) of the diffuse exitance that is spread; the rest leaves where it entered. A float is
        used for every channel. A dict ``{channel: fraction}`` gives one value per channel
        (:meth:`fraction_for`); it must hold red, green and blue, and white is the mean of those three unless
        given. Default :data:`SUBSURFACE_FRACTION` (0.5 in every channel: module docstring). Until 2026-12-20: red 0.5, green/blue 0.1 with ``scale`` 0.5 of the thesis's penetration
        depths (:data:`PENETRATION_DEPTH_MM`); until 2026-12-15: 0.5 for every channel.
    penetration_depth_mm : dict, optional
        Per channel length (mm) that ``scale`` multiplies; default :data:`DIFFUSION_LENGTH_MM` (1/σ_tr of
        Jensen et al.'s Skin1), white = mean of red, green, blue. Pass :data:`PENETRATION_DEPTH_MM` with
        ``scale=0.5`` and ``fraction={"red": 0.5, "green": 0.1, "blue": 0.1}`` for the former default.
    truncate : float
        Kernel radius in units of ℓ (the exponential tail beyond it, e^-truncate, is dropped and the kernel
        renormalised).
    """

    scale: float = 1.0
    fraction: float | dict = field(default_factory=lambda: dict(SUBSURFACE_FRACTION))
    penetration_depth_mm: dict | None = None
    truncate: float = 6.0

    def __post_init__(self):
        if not self.scale >= 0:
            raise SyntheticError(f"scale must be >= 0, got {self.scale}")
        if isinstance(self.fraction, dict):
            unknown = sorted(set(self.fraction) - {"red", "green", "blue", "white"})
            if unknown:
                raise SyntheticError(f"fraction dict keys must be red, green, blue (and white); unknown {unknown}")
            missing = [c for c in ("red", "green", "blue") if c not in self.fraction]
            if missing:
                raise SyntheticError(f"fraction dict must give red, green and blue, missing {missing}: "
                                 f"{self.fraction}")
            bad = {c: f for c, f in self.fraction.items()
                   if isinstance(f, bool) or not isinstance(f, (int, float, np.floating)) or not 0 <= f <= 1}
            if bad:
                raise SyntheticError(f"fraction values must be in [0, 1], got {bad}")
        elif isinstance(self.fraction, bool) or not isinstance(self.fraction, (int, float, np.floating)) \
                or not 0 <= self.fraction <= 1:
            raise SyntheticError(f"fraction must be in [0, 1] or a dict {{channel: fraction}}, got {self.fraction!r}")
        if not self.truncate > 0:
            raise SyntheticError("truncate must be > 0")

    def fraction_for(self, channel: str) -> float:
        """Spread fraction of ``channel``: the scalar, or the dict's value (white: mean of red, green, blue
        unless given)."""
        f = self.fraction
        if not isinstance(f, dict):
            return float(f)
        if channel == "white" and "white" not in f:
            return float(np.mean([f["red"], f["green"], f["blue"]]))
        if channel not in f:
            raise SyntheticError(f"no subsurface fraction for channel {channel!r} in {f}")
        return float(f[channel])

    def depth_mm(self, channel: str) -> float:
        d = dict(DIFFUSION_LENGTH_MM, **(self.penetration_depth_mm or {}))
        if channel == "white" and "white" not in d:
            return float(np.mean([d["red"], d["green"], d["blue"]]))
        return float(d[channel])


# ----------------------------------------------------------------------------------- geometry
def _gradients(h: np.ndarray, ps: float) -> tuple[np.ndarray, np.ndarray]:
    """``(p, q) = (∂z/∂x, ∂z/∂y)`` by central differences, y up (``q = −∂z/∂row``); also used by
    :func:`napari_skinps.synthetic.rendering.normals_from_height`."""
    d_row, d_col = np.gradient(h, ps)
    return d_col, -d_row


# ----------------------------------------------------------------------------------- shadows
def _march_steps(n_max: int) -> np.ndarray:
    steps, n = [], 1
    while n <= n_max:
        steps.append(n)
        n += 1 if n < 32 else max(1, int(n * 0.06))
    return np.asarray(steps, dtype=np.int64)


def cast_shadows(height_mm, *, pixel_size_mm: float, light_dirs, max_distance_mm: float | None = None,
                 tolerance_mm: float = 1e-5) -> np.ndarray:
    """Cast shadows of a height field under distant lights (horizon march, vectorised).

    A pixel is shadowed from light ``l`` if some point of the surface along the projected light direction
    rises above the ray ``h(x) + s·cot(slant)``. Self-shadowing (n·l ≤ 0) is not included (the shading
    clamps it).

    Parameters
    ----------
    height_mm : (H, W) array_like
    pixel_size_mm : float
    light_dirs : (K, 3) array_like
        Toward the lights; lights at or below the horizon (l_z ≤ 0) shadow everything.
    max_distance_mm : float, optional
        Horizontal march limit; default: as far as the height range allows.
    tolerance_mm : float
        Height margin for the occlusion test.

    Returns
    -------
    (K, H, W) bool ndarray
        True where the pixel is in a cast shadow.
    """
    h = np.asarray(height_mm, dtype=np.float32)
    ps = float(pixel_size_mm)
    dirs = np.atleast_2d(np.asarray(light_dirs, dtype=np.float64))
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    H, W = h.shape
    out = np.zeros((len(dirs), H, W), dtype=bool)
    h_range = float(h.max() - h.min())
    hpad = np.pad(h, 1, mode="edge")
    for k, (lx, ly, lz) in enumerate(dirs):
        horiz = np.hypot(lx, ly)
        if lz <= 0:
            out[k] = True
            continue
        if horiz < 1e-9 or h_range <= tolerance_mm:
            continue
        dc, dr = lx / horiz, -ly / horiz                  # image direction toward the light
        major = max(abs(dc), abs(dr))
        sc, sr = dc / major, dr / major                   # one of them is ±1
        step_mm = ps / major
        rise = step_mm * lz / horiz                       # ray height gained per step
        n_max = int(np.ceil(h_range / rise))
        if max_distance_mm is not None:
            n_max = min(n_max, int(np.ceil(max_distance_mm / step_mm)))
        n_max = min(n_max, max(H, W))
        acc = np.full((H, W), -np.inf, dtype=np.float32)
        row_major = abs(sr) >= abs(sc)
        for n in _march_steps(n_max):
            minor = n * (sc if row_major else sr)
            i0 = int(np.floor(minor))
            f = np.float32(minor - i0)
            maj = int(round(n * (sr if row_major else sc)))
            dr_, dc_ = (maj, i0) if row_major else (i0, maj)
            r_lo, r_hi = max(0, -dr_), min(H, H - dr_)
            c_lo, c_hi = max(0, -dc_), min(W, W - dc_)
            if r_lo >= r_hi or c_lo >= c_hi:
                break
            a = hpad[1 + r_lo + dr_:1 + r_hi + dr_, 1 + c_lo + dc_:1 + c_hi + dc_]
            if f > 1e-6:   # linear interpolation toward the next pixel across the minor axis (edge-extended)
                er, ec = (0, 1) if row_major else (1, 0)
                b = hpad[1 + r_lo + dr_ + er:1 + r_hi + dr_ + er, 1 + c_lo + dc_ + ec:1 + c_hi + dc_ + ec]
                val = a * (1 - f) + b * f
            else:
                val = a.copy()
            val -= np.float32(n * rise)
            np.maximum(acc[r_lo:r_hi, c_lo:c_hi], val, out=acc[r_lo:r_hi, c_lo:c_hi])
        out[k] = acc > h + np.float32(tolerance_mm)
    return out


# ----------------------------------------------------------------------------------- interreflection
_DIRECTION_BASES = {
    8: [(1, 0), (1, 1)],
    16: [(1, 0), (2, 1), (1, 1), (1, 2)],
    32: [(1, 0), (3, 1), (2, 1), (3, 2), (1, 1), (2, 3), (1, 2), (1, 3)],
}


def _ray_directions(n_dirs: int) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Primitive integer (x, y) directions sorted by angle, and their azimuthal quadrature weights (rad)."""
    vecs = []
    for rot in range(4):
        for x, y in _DIRECTION_BASES[n_dirs]:
            for _ in range(rot):
                x, y = -y, x
            vecs.append((x, y))
    ang = np.array([np.arctan2(y, x) for x, y in vecs]) % (2 * np.pi)
    order = np.argsort(ang)
    ang = ang[order]
    dphi = ((np.roll(ang, -1) - np.roll(ang, 1)) % (2 * np.pi)) / 2
    return [vecs[i] for i in order], dphi


def interreflection_irradiance(height_mm, exitance, *, pixel_size_mm: float, radius_mm: float = 1.0,
                               n_directions: int = 16, block_rows: int = 48) -> np.ndarray:
    """One bounce of Lambertian interreflection: irradiance at each pixel from its neighbours' exitance.

    ``E(x) = Σ_y B(y) [ñ_x·d]₊ [ñ_y·(−d)]₊ V(x, y) ΔA_y / (π r⁴ |ñ_x|)``, ``d = y − x``, ``ñ = (−p, −q, 1)``,
    over polar samples y around x: ``n_directions`` exactly straight rays of primitive integer directions,
    one sample per step of the ray up to ``radius_mm``, ΔA_y the polar cell of the sample. V is the
    running-horizon test along the ray (y is visible iff no sample between x and y rises above the segment
    x–y), which is symmetric in x ↔ y, as is the rest of the kernel except ``1/|ñ_x|`` (form-factor
    reciprocity). Each pair is therefore evaluated once, for the rays of one half-plane, and used both ways
    (gather into x, scatter into y). Outside the image the surface and exitance are edge-extended.

    For a plane E = 0; inside a long V-groove with uniform B, E/B is the point-to-strip form factor
    ``½(1 − cos γ)`` (tests/test_light_transport.py checks this).

    Parameters
    ----------
    height_mm : (H, W) array_like
    exitance : (M, H, W) or (H, W) array_like
        Lambertian radiant exitance of each pixel (any linear unit, e.g. ρ·E0 in image units).
    pixel_size_mm : float
    radius_mm : float
        Gather radius.
    n_directions : {8, 16, 32}
    block_rows : int
        Rows processed together (cache blocking; no effect on the result).

    Returns
    -------
    (M, H, W) or (H, W) float32 ndarray
        Irradiance in the unit of ``exitance``.
    """
    h = np.asarray(height_mm, dtype=np.float32)
    b = np.asarray(exitance, dtype=np.float32)
    single = b.ndim == 2
    b = b[None] if single else b
    H, W = h.shape
    M = b.shape[0]
    if b.shape[1:] != (H, W):
        raise SyntheticError(f"exitance must be (M, {H}, {W}) or ({H}, {W}), got {b.shape}")
    if n_directions not in _DIRECTION_BASES:
        raise SyntheticError(f"n_directions must be one of {sorted(_DIRECTION_BASES)}, got {n_directions}")
    ps = float(pixel_size_mm)
    p, q = (a.astype(np.float32) for a in _gradients(h.astype(np.float64), ps))
    inv_norm = (1.0 / np.sqrt(1.0 + p * p + q * q)).astype(np.float32)
    radius_px = radius_mm / ps
    reach = int(np.ceil(radius_px)) + 1
    pad = 2 * reach                  # image at [pad, pad + H); senders x range over the image ± reach
    hp = np.pad(h, pad, mode="edge")
    pp, qp = np.pad(p, pad, mode="edge"), np.pad(q, pad, mode="edge")
    bp = np.pad(b, ((0, 0), (pad, pad), (pad, pad)), mode="edge")
    acc = np.zeros(bp.shape, dtype=np.float32)
    vecs, dphi = _ray_directions(n_directions)
    x0, x1 = pad - reach, pad + H + reach            # rows (and, with W, columns) of x
    c0, c1 = pad - reach, pad + W + reach
    for (vx, vy), dp in zip(vecs, dphi):
        if not (vy > 0 or (vy == 0 and vx > 0)):     # one half-plane; the other by reciprocity
            continue
        step = float(np.hypot(vx, vy))
        n_samples = int(np.floor(radius_px / step))
        if n_samples < 1:
            continue
        s = np.arange(1, n_samples + 1) * step                     # px
        lo = np.concatenate([[0.5 * s[0]], 0.5 * (s[:-1] + s[1:])])
        hi = np.concatenate([0.5 * (s[:-1] + s[1:]), [s[-1] + 0.5 * step]])
        weight = ((hi ** 2 - lo ** 2) / 2 * dp * ps * ps / np.pi).astype(np.float32)   # ΔA/π, mm²
        s2 = ((s * ps) ** 2).astype(np.float32)
        inv_s = (1.0 / (s * ps)).astype(np.float32)
        dc, dr = vx, -vy                                          # x right = +col, y up = −row
        g = pp * np.float32(vx * ps) + qp * np.float32(vy * ps)   # tangent-plane rise per step
        for r0 in range(x0, x1, block_rows):
            r1 = min(x1, r0 + block_rows)
            hx, gx = hp[r0:r1, c0:c1], g[r0:r1, c0:c1]
            horizon = np.full(hx.shape, -np.inf, dtype=np.float32)
            kg = np.zeros(hx.shape, dtype=np.float32)
            for k in range(1, n_samples + 1):
                rows = slice(r0 + k * dr, r1 + k * dr)
                cols = slice(c0 + k * dc, c1 + k * dc)
                dz = hp[rows, cols] - hx
                tan_elev = dz * inv_s[k - 1]
                visible = tan_elev >= horizon
                np.maximum(horizon, tan_elev, out=horizon)
                kg += gx
                a = dz - kg                                       # ñ_x·d: y above x's tangent plane
                c = np.float32(k) * g[rows, cols] - dz             # ñ_y·(x − y): x above y's tangent plane
                np.maximum(a, 0, out=a)
                np.maximum(c, 0, out=c)
                r2 = dz * dz
                r2 += s2[k - 1]
                a *= c
                a *= visible
                r2 *= r2
                a /= r2
                a *= weight[k - 1]
                for m in range(M):
                    acc[m, r0:r1, c0:c1] += a * bp[m, rows, cols]   # x gathers from y
                    acc[m, rows, cols] += a * bp[m, r0:r1, c0:c1]   # y gathers from x (reciprocity)
    out = acc[:, pad:pad + H, pad:pad + W] * inv_norm
    return out[0] if single else out


# ----------------------------------------------------------------------------------- subsurface
def subsurface_kernel(length_mm: float, pixel_size_mm: float, truncate: float = 6.0) -> np.ndarray:
    """Normalised 2-D kernel with radial profile ``exp(−r/ℓ)/(2πℓ r)`` (mean radius ℓ = ``length_mm``).

    The centre pixel receives the analytic mass inside the disc of equal area, ``1 − exp(−ps/(√π ℓ))``;
    the kernel is truncated at ``truncate · ℓ`` and renormalised to sum 1.

    Returns
    -------
    (2R+1, 2R+1) float64 ndarray
    """
    ps = float(pixel_size_mm)
    ell = float(length_mm)
    radius = int(np.ceil(truncate * ell / ps)) if ell > 0 else 0
    if radius < 1:
        return np.ones((1, 1))
    yy, xx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    r = np.hypot(xx, yy) * ps
    with np.errstate(divide="ignore"):
        k = np.exp(-r / ell) / (2 * np.pi * ell * r) * ps * ps
    k[radius, radius] = 1 - np.exp(-ps / (np.sqrt(np.pi) * ell))
    k[r > truncate * ell] = 0
    return k / k.sum()


def subsurface_scatter(images, *, length_mm: float, pixel_size_mm: float, fraction: float = 0.5,
                       truncate: float = 6.0) -> np.ndarray:
    """``(1 − f)·I + f·(K ∗ I)`` with :func:`subsurface_kernel`, reflect padding, FFT convolution.

    Parameters
    ----------
    images : (..., H, W) array_like
        Diffuse exitance (linear).
    length_mm, pixel_size_mm, truncate
        Kernel (see :func:`subsurface_kernel`).
    fraction : float
        Part of the light that is spread.

    Returns
    -------
    (..., H, W) float32 ndarray
        Same total energy away from the borders.
    """
    img = np.asarray(images, dtype=np.float32)
    kern = subsurface_kernel(length_mm, pixel_size_mm, truncate)
    if kern.shape == (1, 1) or fraction == 0:
        return img.copy()
    rad = kern.shape[0] // 2
    H, W = img.shape[-2:]
    lead = img.shape[:-2]
    flat = img.reshape((-1, H, W))
    padded = np.pad(flat, ((0, 0), (rad, rad), (rad, rad)), mode="reflect")
    shape = tuple(scipy.fft.next_fast_len(n, real=True) for n in padded.shape[1:])
    kf = scipy.fft.rfft2(kern.astype(np.float32), s=shape)
    conv = scipy.fft.irfft2(scipy.fft.rfft2(padded, s=shape, workers=-1) * kf, s=shape, workers=-1)
    blurred = conv[:, 2 * rad:2 * rad + H, 2 * rad:2 * rad + W].astype(np.float32)
    return ((1 - fraction) * flat + fraction * blurred).reshape(lead + (H, W)).astype(np.float32)
