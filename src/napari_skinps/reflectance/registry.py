"""The reflectance-model registry and what every model shares: conventions, geometry, validation, errors.

Imports no model: each model module (:mod:`.lambert`, :mod:`.torrance_sparrow`, :mod:`.phong`, :mod:`.oren_nayar`,
:mod:`.ward`) imports this one and adds its entries to :data:`REFLECTANCE_MODELS`; the package ``__init__`` imports
them all, so ``from napari_skinps.reflectance import REFLECTANCE_MODELS`` always holds every model.

Conventions
-----------
Every model is vectorised over pixels and lights: ``normals`` is any ``(..., 3)`` array of unit normals,
``light_dirs`` is ``(K, 3)`` (or a single ``(3,)`` vector) pointing from the surface toward each distant
light and ``view_dir`` is a single ``(3,)`` vector toward the (orthographic, distant) camera. Results are
``(K, ...)`` (or ``(...)`` for a single light); float32 normals give float32 results. The frame is the project's
camera frame (x right, y up, z toward the camera), so the default view direction is ``(0, 0, 1)``.

What the models return
----------------------
Without suffix: the image-forming quantity
:math:`\\pi f_r(\\mathbf{l}, \\mathbf{v}) \\max(0, \\mathbf{n}\\cdot\\mathbf{l})`, the reflected radiance
relative to that of a white Lambertian surface turned toward the light (the *radiance factor* of the BRDF times
the incidence cosine), so diffuse and specular terms add directly. ``*_brdf`` functions return :math:`f_r`
itself in sr⁻¹.

Public objects
--------------
ReflectanceModel     one registry entry: name, kind, parameter record, image-term function, reference.
REFLECTANCE_MODELS   registry ``name -> ReflectanceModel``.
reflectance_model    look a model up by name (unknown names list the valid ones).
ReflectanceError     bad model parameters or geometry (a ``ValueError``).
ReflectanceTypeError a model given another model's parameter record (a ``TypeError`` too).
VIEW_DIR             ``(0, 0, 1)``, toward the orthographic camera.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import SkinpsError

__all__ = ["REFLECTANCE_MODELS", "VIEW_DIR", "ReflectanceError", "ReflectanceModel", "ReflectanceTypeError",
           "reflectance_model"]

#: Direction toward the orthographic camera (camera frame).
VIEW_DIR = (0.0, 0.0, 1.0)

_EPS = 1e-12


class ReflectanceError(SkinpsError, ValueError):
    """A reflectance model got a bad parameter, direction or array shape (the message names which)."""


class ReflectanceTypeError(ReflectanceError, TypeError):
    """A registered model was called with a parameter record of another type."""


# ---------------------------------------------------------------------------------------------- helpers
def _float_dtype(*arrays) -> np.dtype:
    """float32 if every array is float32 (keeps large renders light), else float64."""
    return np.float32 if all(np.asarray(a).dtype == np.float32 for a in arrays) else np.float64


def _unit_rows(v, name: str) -> tuple[np.ndarray, bool]:
    """``(K, 3)`` float64 unit vectors and whether the input was a single ``(3,)`` vector."""
    a = np.asarray(v, dtype=np.float64)
    single = a.ndim == 1
    a = np.atleast_2d(a)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ReflectanceError(f"{name} must be (3,) or (K, 3), got shape {np.shape(v)}")
    norm = np.linalg.norm(a, axis=1, keepdims=True)
    if np.any(norm < _EPS) or not np.all(np.isfinite(a)):
        raise ReflectanceError(f"{name} must be finite, non-zero vectors")
    return a / norm, single


def _dots(normals: np.ndarray, dirs: np.ndarray, dtype) -> np.ndarray:
    """``(K, ...)`` dot products of ``(..., 3)`` normals with ``(K, 3)`` directions."""
    n = np.asarray(normals)
    if n.shape[-1] != 3:
        raise ReflectanceError(f"normals must be (..., 3), got shape {n.shape}")
    return np.tensordot(dirs.astype(dtype), n.astype(dtype, copy=False), axes=([1], [n.ndim - 1]))


def _expand(per_light: np.ndarray, ndim: int) -> np.ndarray:
    """Reshape a ``(K,)`` per-light value to broadcast against ``(K, ...)`` with ``ndim`` trailing axes."""
    return per_light.reshape(per_light.shape + (1,) * ndim)


def _check(name: str, value, *, positive: bool = False, upper: float | None = None) -> None:
    """Raise :class:`ReflectanceError` naming ``name`` unless ``value`` is >= 0 (> 0 if ``positive``), <= ``upper``."""
    ok = value > 0 if positive else value >= 0
    if not (ok and (upper is None or value <= upper)):  # also rejects NaN
        rng = ("> 0" if positive else ">= 0") + ("" if upper is None else f" and <= {upper}")
        raise ReflectanceError(f"{name} must be {rng}, got {value!r}")


def _check_map(name: str, value) -> None:
    """Raise :class:`ReflectanceError` unless every value of a scalar or per-pixel map lies in [0, 1]."""
    a = np.asarray(value)
    if not np.all((a >= 0) & (a <= 1)):
        raise ReflectanceError(f"{name} must be in [0, 1], got values in [{np.nanmin(a)}, {np.nanmax(a)}]")


class _Geometry:
    """Cosines shared by the models: ``nl`` (K, ...), ``nv`` (...), ``lv`` (K, 1...), half vectors (K, 3)."""

    def __init__(self, normals, light_dirs, view_dir):
        self.dtype = _float_dtype(normals)
        self.lights, self.single = _unit_rows(light_dirs, "light_dirs")
        view, _ = _unit_rows(view_dir, "view_dir")
        if view.shape[0] != 1:
            raise ReflectanceError(f"view_dir must be a single (3,) vector (distant camera), "
                                   f"got shape {np.shape(view_dir)}")
        self.v = view[0]
        self.n = np.asarray(normals)
        self.extra = self.n.ndim - 1
        self.nl = _dots(self.n, self.lights, self.dtype)                          # (K, ...)
        self.nv = _dots(self.n, view, self.dtype)[0]                              # (...)
        self.lv = _expand((self.lights @ self.v).astype(self.dtype), self.extra)  # (K, 1...)
        half = self.lights + self.v
        hnorm = np.linalg.norm(half, axis=1, keepdims=True)
        self.half = half / np.maximum(hnorm, 1e-9)                                # l = -v: no half vector,
        self.front = (self.nl > 0) & (self.nv > 0)                                # but then n·l or n·v <= 0

    def finish(self, out):
        """Zero outside the front-facing configurations, cast, drop the light axis for a single light."""
        out = np.where(self.front, out, 0.0).astype(self.dtype, copy=False)
        return out[0] if self.single else out


def _brdf_from_image(geom: _Geometry, image) -> np.ndarray:
    """:math:`f_r = I / (\\pi\\, \\mathbf{n}\\cdot\\mathbf{l})` for a front-facing image term (sr⁻¹)."""
    return geom.finish(image / (np.pi * np.maximum(geom.nl, _EPS)))


# ------------------------------------------------------------------------------------- registry
@dataclass(frozen=True)
class ReflectanceModel:
    """A registered reflectance model.

    Parameters
    ----------
    name : str
        Registry key.
    kind : {"diffuse", "specular", "diffuse+specular"}
        Diffuse models are albedo-weighted and scattered subsurface by the renderer; specular ones are not;
        "diffuse+specular" models (Phong, Blinn–Phong, Ward) return both terms in one image (zero one coefficient
        to use a single term).
    params_type : type
        Frozen dataclass of the model's parameters; its fields are the keyword arguments of ``function``.
    function : callable
        ``function(normals (..., 3), light_dirs (K, 3), view_dir (3,), **params) -> (K, ...)`` image term.
    reference : str
        Where the formula comes from.
    """

    name: str
    kind: str
    params_type: type
    function: Callable
    reference: str = ""

    def __call__(self, normals, light_dirs, view_dir=VIEW_DIR, params=None) -> np.ndarray:
        """Evaluate with a ``params_type`` instance (default parameters if None)."""
        params = self.params_type() if params is None else params
        if not isinstance(params, self.params_type):
            raise ReflectanceTypeError(f"model {self.name!r} takes {self.params_type.__name__}, "
                                       f"got {type(params).__name__}")
        return self.function(normals, light_dirs, view_dir, **dataclasses.asdict(params))


#: Every model, filled by the model modules when the package is imported.
REFLECTANCE_MODELS: dict[str, ReflectanceModel] = {}


def reflectance_model(name: str) -> ReflectanceModel:
    """Look a model up by name; unknown names raise :class:`ReflectanceError` listing the valid ones."""
    try:
        return REFLECTANCE_MODELS[name]
    except KeyError:
        raise ReflectanceError(f"unknown reflectance model {name!r}; valid: {sorted(REFLECTANCE_MODELS)}") from None


def _register(*models: ReflectanceModel) -> None:
    """Add models to :data:`REFLECTANCE_MODELS` under their names (what each model module does on import)."""
    for model in models:
        REFLECTANCE_MODELS[model.name] = model
