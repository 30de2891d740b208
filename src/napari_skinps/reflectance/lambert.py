"""Lambert's diffuse reflectance (thesis eq. 3.10), registered as ``"lambert"``.

For Lambert the image term of :mod:`.registry` is :math:`\\rho \\max(0, \\mathbf{n}\\cdot\\mathbf{l})` (thesis
eq. 3.10 times :math:`\\pi / E`).

Public objects
--------------
lambert        image term ρ max(0, n·l).
LambertParams  frozen parameter record (albedo).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .registry import ReflectanceModel, _check, _dots, _float_dtype, _register, _unit_rows

__all__ = ["LambertParams", "lambert"]


def lambert(normals, light_dirs, view_dir=None, *, albedo=1.0) -> np.ndarray:
    """Lambertian shading :math:`\\rho \\max(0, \\mathbf{n}\\cdot\\mathbf{l})` (thesis eq. 3.10, times π/E).

    Parameters
    ----------
    normals : (..., 3) array_like
        Unit surface normals, camera frame.
    light_dirs : (K, 3) or (3,) array_like
        Directions toward the distant lights (normalised here).
    view_dir : ignored
        Present so every registered model has the same signature.
    albedo : float or array_like broadcastable to ``normals.shape[:-1]``
        Diffuse albedo ρ (dimensionless, 0–1).

    Returns
    -------
    (K, ...) or (...) ndarray
        Radiance relative to a white Lambertian surface facing the light (dimensionless).
    """
    dtype = _float_dtype(normals)
    dirs, single = _unit_rows(light_dirs, "light_dirs")
    out = np.maximum(_dots(normals, dirs, dtype), 0)
    out *= np.asarray(albedo, dtype=dtype)
    return out[0] if single else out


@dataclass(frozen=True)
class LambertParams:
    """Lambert model parameters.

    Parameters
    ----------
    albedo : float
        Diffuse albedo ρ in [0, 1].
    """

    albedo: float = 1.0

    def __post_init__(self):
        _check("albedo", self.albedo, upper=1.0)


_register(ReflectanceModel("lambert", "diffuse", LambertParams, lambert, "thesis eq. 3.10"))
