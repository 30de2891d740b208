"""The chromophore directions in the optical-density plane: estimated by ICA, or fixed published vectors.

The optical density of a pixel, ``OD = −ln ρ`` per channel (red, green, blue), is modelled as (Tsumura et al.
1999, 2003)::

    OD = m·σ_m + h·σ_h + s·(1, 1, 1) + const

with σ_m, σ_h the melanin and haemoglobin absorption vectors and ``s`` the shading/intensity term (a gain in
ρ is a shift along (1, 1, 1) in OD). Projected on the plane orthogonal to (1, 1, 1) (basis :func:`plane_basis`),
shading disappears and each pixel is ``m·P σ_m + h·P σ_h``: two directions to find, then a 2×2 solve.

Methods (:data:`VECTOR_METHODS`)
--------------------------------
``"ica"``    ICA of the pixels' plane coordinates: the two statistically independent directions (Tsumura
             et al. 1999), solved exactly in 2-D (a rotation of the whitened data maximising Hyvärinen's 1998
             negentropy approximation, odd + even terms). Needs non-Gaussian sources (spots, nevi, erythema)
             and no prior vectors: the published ones only *name* the components (the pairing closest to them,
             jointly) and fix their signs (absorption positive); the result is deterministic.
``"fixed"``  the published spectra (:mod:`.spectra`) over the rig's LED bands, linearised at typical light
             skin (:data:`REFERENCE_SKIN`): no estimation, but wrong when the skin or the camera differs.
``"layered"`` not a pair of directions: the two-layer Kubelka–Munk model's per-pixel inversion
             (:mod:`.layered`, the default); its entry here records the model's local directions.

Public objects
--------------
ChromophoreVectors   the two unit plane directions used, their 3-vectors where known, diagnostics.
VECTOR_METHODS       name → function ``(plane_samples (N, 2), settings) -> ChromophoreVectors``.
published_vectors    σ_m, σ_h of the published spectra (OD per unit volume fraction, per channel).
plane_basis          (2, 3) orthonormal basis of the plane orthogonal to (1, 1, 1).
REFERENCE_SKIN       volume fractions the fixed vectors are linearised at.

References
----------
N. Tsumura, H. Haneishi, Y. Miyake, "Independent-component analysis of skin color image", J. Opt. Soc. Am. A
16(9), 2169–2176 (1999). N. Tsumura et al., "Image-based skin color and texture analysis/synthesis by extracting
hemoglobin and melanin information in the skin", ACM Trans. Graph. 22(3) (SIGGRAPH 2003) 770–779.
A. Hyvärinen, E. Oja, "Independent component analysis: algorithms and applications", Neural Networks 13 (2000).
A. Hyvärinen, "New approximations of differential entropy for independent component analysis and projection
pursuit", Advances in Neural Information Processing Systems 10 (1998) 273–279 (J ≈ k1 E[G1]² + k2 (E[G2] −
E[G2(ν)])², G1 = y e^{−y²/2}, G2 = e^{−y²/2}).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .errors import PigmentationError

__all__ = ["REFERENCE_SKIN", "VECTOR_METHODS", "ChromophoreVectors", "plane_basis", "published_vectors"]

#: Melanosome and blood volume fractions of light skin [J98] at which the fixed vectors are linearised.
REFERENCE_SKIN = {"melanin": 0.03, "haemoglobin": 0.01}
#: Two directions closer than this (|cos|) are one: the data have one colour axis, not two.
_PARALLEL_COS = 0.995


@dataclass(frozen=True)
class ChromophoreVectors:
    """The chromophore directions an analysis used.

    Attributes
    ----------
    method : str
    melanin, haemoglobin : (2,) float64 ndarray
        Unit directions in the plane of :func:`plane_basis` (coordinates in that basis).
    angle_to_published_deg : dict
        Angle of each direction to the published one's projection (0 for ``"fixed"``).
    details : dict
        Method diagnostics (ICA: iterations, converged, excess kurtosis of the components, samples used).
    """

    method: str
    melanin: np.ndarray
    haemoglobin: np.ndarray
    angle_to_published_deg: dict = field(default_factory=dict)
    details: dict = field(default_factory=dict)

    @property
    def separation_deg(self) -> float:
        """Angle between the two directions (degrees): the smaller, the more the unmixing amplifies noise."""
        return float(np.degrees(np.arccos(np.clip(abs(self.melanin @ self.haemoglobin), 0.0, 1.0))))

    def to_dict(self) -> dict:
        """JSON-ready description (plane basis, directions as plane coordinates and as RGB unit vectors)."""
        basis = plane_basis()
        return {"method": self.method, "plane_basis_rgb": basis.round(6).tolist(),
                "melanin_plane": self.melanin.round(6).tolist(),
                "haemoglobin_plane": self.haemoglobin.round(6).tolist(),
                "melanin_rgb": (self.melanin @ basis).round(6).tolist(),
                "haemoglobin_rgb": (self.haemoglobin @ basis).round(6).tolist(),
                "separation_deg": round(self.separation_deg, 3),
                "angle_to_published_deg": {k: round(float(v), 3) for k, v in self.angle_to_published_deg.items()},
                "details": self.details}


@lru_cache(maxsize=1)
def plane_basis() -> np.ndarray:
    """(2, 3) orthonormal rows spanning the plane orthogonal to (1, 1, 1) (red, green, blue)."""
    e1 = np.array([1.0, -1.0, 0.0]) / np.sqrt(2.0)
    e2 = np.array([1.0, 1.0, -2.0]) / np.sqrt(6.0)
    basis = np.stack([e1, e2])
    basis.flags.writeable = False
    return basis


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


@lru_cache(maxsize=1)
def _published() -> tuple[np.ndarray, np.ndarray]:
    from . import spectra as sp

    lam, rgb = sp.WAVELENGTH_GRID_NM, sp.RGB
    mua_m, mua_b, mua_0 = sp.melanin_mua_per_mm(lam), sp.blood_mua_per_mm(lam), sp.baseline_mua_per_mm(lam)
    fm, fb = REFERENCE_SKIN["melanin"], REFERENCE_SKIN["haemoglobin"]
    out_m, out_h = [], []
    for ch in rgb:
        path_e, path_d = 2 * sp.EPIDERMIS_MM, sp.DERMAL_PATH_MM[ch]
        # d(−ln Σ S e^{−OD})/df = Σ S e^{−OD} ∂OD/∂f / Σ S e^{−OD}: the band re-weighted by what skin remits
        w = sp.led_spectrum(ch) * np.exp(-(path_e * (fm * mua_m + mua_0) + path_d * (fb * mua_b + mua_0)))
        w /= w.sum()
        out_m.append(path_e * float(w @ mua_m))
        out_h.append(path_d * float(w @ mua_b))
    return np.array(out_m), np.array(out_h)


def published_vectors() -> dict[str, np.ndarray]:
    """σ_m and σ_h from the published spectra (:mod:`.spectra`) over the LED bands: OD (natural log) per unit
    volume fraction, (red, green, blue), linearised at :data:`REFERENCE_SKIN`."""
    m, h = _published()
    return {"melanin": m.copy(), "haemoglobin": h.copy()}


def _published_plane() -> tuple[np.ndarray, np.ndarray]:
    m, h = _published()
    return _unit(plane_basis() @ m), _unit(plane_basis() @ h)


def _angle_deg(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def fixed_vectors(samples: np.ndarray, settings) -> ChromophoreVectors:
    """The published directions (``samples`` unused)."""
    pm, ph = _published_plane()
    return ChromophoreVectors("fixed", pm, ph, {"melanin": 0.0, "haemoglobin": 0.0},
                              {"reference_skin": dict(REFERENCE_SKIN)})


def _subset(n: int, k: int) -> np.ndarray:
    """Indices of ≤ ``k`` of ``n`` samples spread evenly (deterministic; O(k), not a permutation of ``n``)."""
    return np.arange(0, n, -(-n // k))


#: Hyvärinen (1998) negentropy approximation J(y) ≈ k1 E[G1(y)]² + k2 (E[G2(y)] − E[G2(ν)])², G1(y) = y e^{−y²/2}
#: (odd: asymmetry), G2(y) = e^{−y²/2} (even: peakedness), ν standard normal (E[G2(ν)] = 1/√2).
_K1, _K2 = 36.0 / (8.0 * np.sqrt(3.0) - 9.0), 24.0 / (16.0 * np.sqrt(3.0) - 27.0)


def _negentropy(y: np.ndarray) -> np.ndarray:
    """J of each row of ``y`` (..., k, N) unit-variance components, summed over the components (rows: the
    reductions run along contiguous memory)."""
    e = np.exp(-0.5 * y * y)
    g1, g2 = np.mean(y * e, axis=-1), np.mean(e, axis=-1) - np.sqrt(0.5)
    return np.sum(_K1 * g1 * g1 + _K2 * g2 * g2, axis=-1)


def _rotation(theta) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], axis=-2)  # rows: unmixing


def ica_vectors(samples: np.ndarray, settings) -> ChromophoreVectors:
    """ICA directions of ``samples`` (N, 2) plane coordinates, named and signed by the published ones.

    In two dimensions the whitened data's unmixing is a rotation by one angle θ (period 90°: swapping or
    negating components changes nothing), so ICA is solved exactly: the θ of largest negentropy J (Hyvärinen's
    approximation with an odd term, :data:`_K1`: pigment maps are skewed — spots only add absorption — and the
    symmetric contrasts alone, e.g. FastICA's log cosh, let a bent (non-Beer–Lambert) mixture pull the
    directions 5–25° off on Kubelka–Munk skin renders, docs/pigmentation.md "Independent evidence") on a 1°
    grid, refined by a bounded scalar search. ``settings`` gives ``max_samples`` (an evenly spread subset when
    there are more pixels: the directions are global, the subset's statistics are theirs); ``random_state`` and
    ``max_iter`` are recorded/used as the refinement's evaluation limit; the result is deterministic.
    """
    from scipy.optimize import minimize_scalar
    from scipy.stats import kurtosis

    x = np.asarray(samples, dtype=np.float64)
    n = len(x)
    if n > settings.max_samples:
        x = x[_subset(n, settings.max_samples)]
    x = x - x.mean(axis=0)
    d, v = np.linalg.eigh(np.cov(x.T)) if len(x) > 2 else (np.zeros(2), np.eye(2))
    if not np.all(np.isfinite(d)) or d[0] <= 1e-9 * max(d[1], 1e-300) or d[1] < 1e-14:
        raise PigmentationError("the optical density varies along one colour direction only (or not at all): "
                                "ICA finds no two chromophores (uniform skin, a grey or single-pigment region?); "
                                "use method 'fixed'")
    z = np.ascontiguousarray((x @ (v / np.sqrt(d))).T)                          # (2, N) whitened
    # coarse: 1° steps over the 90° period on ≤ 4000 pixels; fine: ±1° on ≤ 20 000 (J is smooth in θ)
    grid = np.ascontiguousarray(z[:, :: max(1, z.shape[1] // 4000)])
    fine = np.ascontiguousarray(z[:, :: max(1, z.shape[1] // 20000)])
    theta = np.arange(90) * (np.pi / 180)
    j = _negentropy(_rotation(theta) @ grid)                                    # (90, 2, n) at once
    t0 = float(theta[int(np.argmax(j))])
    step = np.pi / 180
    opt = minimize_scalar(lambda t: -_negentropy(_rotation(t) @ fine), bounds=(t0 - step, t0 + step),
                          method="bounded", options={"xatol": 1e-4, "maxiter": int(settings.max_iter)})
    w = _rotation(float(opt.x))
    sources = w @ z                                                             # (2, N)
    negentropy = float(-opt.fun)
    # x = sources @ W @ diag(√d) vᵀ (W orthogonal): its rows are the components' directions in the plane
    a = (w @ (np.sqrt(d)[:, None] * v.T)).T
    a = a / np.linalg.norm(a, axis=0)
    if abs(a[:, 0] @ a[:, 1]) > _PARALLEL_COS:
        raise PigmentationError("the optical density varies along one colour direction only: ICA finds no two "
                                "chromophores (a grey or single-pigment region?); use method 'fixed'")
    pm, ph = _published_plane()
    cos = np.abs(a.T @ np.stack([pm, ph], axis=1))  # (component, chromophore)
    i_m = 0 if cos[0, 0] + cos[1, 1] >= cos[1, 0] + cos[0, 1] else 1  # the joint pairing closest to published
    dm, dh = a[:, i_m], a[:, 1 - i_m]
    dm, dh = dm * np.sign(dm @ pm), dh * np.sign(dh @ ph)  # absorption increases along the published vector
    k = kurtosis(sources, axis=1)
    return ChromophoreVectors("ica", dm, dh, {"melanin": _angle_deg(dm, pm), "haemoglobin": _angle_deg(dh, ph)},
                              {"iterations": int(opt.nfev), "converged": bool(opt.success), "samples": int(len(x)),
                               "negentropy": round(negentropy, 6), "contrast": "Hyvarinen 1998 (odd + even)",
                               "random_state": int(settings.random_state),
                               "excess_kurtosis": {"melanin": round(float(k[i_m]), 4),
                                                   "haemoglobin": round(float(k[1 - i_m]), 4)}})


def layered_vectors(samples: np.ndarray, settings) -> ChromophoreVectors:
    """The layered model's local directions at :data:`REFERENCE_SKIN`, for the record (``samples`` unused): the
    ``"layered"`` maps are not a linear unmixing but the model's inversion (:mod:`.layered`)."""
    from .layered import local_directions

    basis = plane_basis()
    jac = local_directions()
    dm, dh = _unit(basis @ jac[:, 0]), _unit(basis @ jac[:, 1])
    pm, ph = _published_plane()
    return ChromophoreVectors("layered", dm, dh, {"melanin": _angle_deg(dm, pm), "haemoglobin": _angle_deg(dh, ph)},
                              {"model": "two-layer Kubelka-Munk (pigmentation/layered.py)",
                               "reference_skin": dict(REFERENCE_SKIN),
                               "melanin_rgb_od_per_fraction": jac[:, 0].round(4).tolist(),
                               "haemoglobin_rgb_od_per_fraction": jac[:, 1].round(4).tolist()})


#: Direction methods: name → ``(plane samples (N, 2), settings) -> ChromophoreVectors``. ``"layered"`` is the
#: layered model's inversion (:mod:`.layered`); its entry records the model's local directions.
VECTOR_METHODS = {"layered": layered_vectors, "ica": ica_vectors, "fixed": fixed_vectors}
