"""The chromophore directions in the optical-density plane: estimated by ICA, or fixed published vectors.

The optical density of a pixel, ``OD = −ln ρ`` per channel (red, green, blue), is modelled as (Tsumura et al.
1999, 2003)::

    OD = m·σ_m + h·σ_h + s·(1, 1, 1) + const

with σ_m, σ_h the melanin and haemoglobin absorption vectors and ``s`` the shading/intensity term (a gain in
ρ is a shift along (1, 1, 1) in OD). Projected on the plane orthogonal to (1, 1, 1) (basis :func:`plane_basis`),
shading disappears and each pixel is ``m·P σ_m + h·P σ_h``: two directions to find, then a 2×2 solve.

Methods (:data:`VECTOR_METHODS`)
--------------------------------
``"ica"``    FastICA (scikit-learn) of the pixels' plane coordinates: the two statistically independent
             directions (Tsumura et al. 1999). Needs non-Gaussian sources (spots, nevi, erythema) and no prior
             vectors: the published ones only *name* the components (the pairing closest to them, jointly) and
             fix their signs (absorption positive), so the result is deterministic for a ``random_state``.
``"fixed"``  the published spectra (:mod:`.spectra`) over the rig's LED bands, linearised at typical light
             skin (:data:`REFERENCE_SKIN`): no estimation, but wrong when the skin or the camera differs.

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
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .errors import PigmentationError

__all__ = ["REFERENCE_SKIN", "VECTOR_METHODS", "ChromophoreVectors", "plane_basis", "published_vectors"]

#: Melanosome and blood volume fractions of light skin [J98] at which the fixed vectors are linearised.
REFERENCE_SKIN = {"melanin": 0.03, "haemoglobin": 0.01}
#: E[log cosh ν] of a standard normal ν (the Gaussian reference of the negentropy approximation, Hyvärinen & Oja).
_GAUSS_LOGCOSH = 0.3745672075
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


def _logcosh(u: np.ndarray) -> np.ndarray:
    u = np.abs(u)
    return u + np.log1p(np.exp(-2 * u)) - np.log(2.0)  # log cosh without overflow


def ica_vectors(samples: np.ndarray, settings) -> ChromophoreVectors:
    """FastICA directions of ``samples`` (N, 2) plane coordinates, named and signed by the published ones.

    ``settings`` gives ``random_state``, ``max_samples`` (an evenly spread subset when there are more pixels:
    the directions are global, the subset's statistics are theirs) and ``max_iter``.
    """
    from scipy.stats import kurtosis
    from sklearn.decomposition import FastICA
    from sklearn.exceptions import ConvergenceWarning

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
    # whitened here, so that FastICA's start is ours: FastICA can stop at a saddle of its contrast, so it starts
    # from the rotation of largest negentropy J = Σ (E[log cosh s] − E[log cosh ν])² on a 2° grid (in 2-D the
    # unmixing is a rotation of the whitened data; J has period 90°), then refines it (deterministic)
    z = x @ (v / np.sqrt(d))
    theta = np.arange(45) * np.pi / 90
    rot = np.stack([np.stack([np.cos(theta), np.sin(theta)], -1), np.stack([-np.sin(theta), np.cos(theta)], -1)],
                   axis=1)                                                          # (T, 2, 2) rows: unmixing
    grid = z[:: max(1, len(z) // 10000)]
    j = np.sum((np.mean(_logcosh(grid @ rot.transpose(0, 2, 1)), axis=1) - _GAUSS_LOGCOSH) ** 2, axis=1)
    start = rot[int(np.argmax(j))]
    ica = FastICA(n_components=2, whiten=False, random_state=settings.random_state, max_iter=settings.max_iter,
                  tol=1e-5, w_init=start)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        sources = ica.fit_transform(z)
    converged = not any(issubclass(w.category, ConvergenceWarning) for w in caught)
    negentropy = float(np.sum((np.mean(_logcosh(sources), axis=0) - _GAUSS_LOGCOSH) ** 2))
    # x = sources @ W @ diag(√d) vᵀ (W orthogonal): its rows are the components' directions in the plane
    a = (ica.components_ @ (np.sqrt(d)[:, None] * v.T)).T
    a = a / np.linalg.norm(a, axis=0)
    if abs(a[:, 0] @ a[:, 1]) > _PARALLEL_COS:
        raise PigmentationError("the optical density varies along one colour direction only: ICA finds no two "
                                "chromophores (a grey or single-pigment region?); use method 'fixed'")
    pm, ph = _published_plane()
    cos = np.abs(a.T @ np.stack([pm, ph], axis=1))  # (component, chromophore)
    i_m = 0 if cos[0, 0] + cos[1, 1] >= cos[1, 0] + cos[0, 1] else 1  # the joint pairing closest to published
    dm, dh = a[:, i_m], a[:, 1 - i_m]
    dm, dh = dm * np.sign(dm @ pm), dh * np.sign(dh @ ph)  # absorption increases along the published vector
    k = kurtosis(sources, axis=0)
    return ChromophoreVectors("ica", dm, dh, {"melanin": _angle_deg(dm, pm), "haemoglobin": _angle_deg(dh, ph)},
                              {"iterations": int(ica.n_iter_), "converged": converged, "samples": int(len(x)),
                               "negentropy": round(negentropy, 6),
                               "random_state": int(settings.random_state),
                               "excess_kurtosis": {"melanin": round(float(k[i_m]), 4),
                                                   "haemoglobin": round(float(k[1 - i_m]), 4)}})


#: Direction methods: name → ``(plane samples (N, 2), settings) -> ChromophoreVectors``.
VECTOR_METHODS = {"ica": ica_vectors, "fixed": fixed_vectors}
