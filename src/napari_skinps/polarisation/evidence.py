"""Scores of the polarised reconstruction paths on the independent physics bench (issue 13 item 5).

Each polarised bench scene (:mod:`napari_skinps.validation.bench`, ``pol-*.npz``: Mitsuba 3 renders with an
aligned polariser per light and an analyser on the camera) is reconstructed by every path of :data:`PATHS`, per
colour channel, and scored against the render's exact normals:

- every scene: the mean angular error (degrees) inside the scene's mask, on the pixels that at least 3 lights
  reach directly (:func:`directly_lit`; on a 60° groove lit at 40° the lower part of each face sees only 2 —
  no photometric method can be judged there);
- groove scenes (``meta["normal_angle_deg"]``, thesis §5.7): the RMS over mirrored pixel pairs of the two faces
  of (angle between the recovered normals − the true angle between the faces' normals), eq. 5.3; pixels within
  :data:`GROOVE_EDGE_PX` of the groove's bottom and rims are left out.

Paths: Lambertian least-squares PS of the total (parallel + crossed), crossed, parallel and all images ("mixed",
what ``reconstruct`` used before :mod:`~napari_skinps.polarisation.paths`); shape from specular (thesis §5.6)
with Torrance–Sparrow and Ward lobes and the thesis's diffuse+specular Ward variant, the lobe's roughness the
render's (GGX α 0.3 as Beckmann m / Ward σ, index from the scene's meta) and its amplitude fitted
(``fit_scale``); and ``default``: :func:`~napari_skinps.reconstruction.pipeline.reconstruct` of the scene as a
polarised acquisition (parallel and crossed images with their states), i.e. what ``skinps reconstruct`` does.

Public objects
--------------
PATHS                 path name → description
polarised_acquisition a bench scene as the acquisition a polarised capture gives (2 images per light)
plane_angle_rms       thesis eq. 5.3 error of a groove's recovered normals
directly_lit          how many lights reach each pixel directly (attached and cast shadows from the truth)
shadow_rejecting_ps   least squares dropping one attached-shadow light per pixel (Barsky & Petrou 2003)
score_scene           {path: {channel: {"mean_angular_error_deg", "plane_angle_rms_deg"?}}}
best_path             the path with the lowest score of a scene and channel
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from ..acquisition import Acquisition, AcquisitionMetadata, GroundTruth
from ..reconstruction.photometric_stereo import photometric_stereo
from ..reconstruction.pipeline import DEFAULT_DARK_FRACTION, reconstruct
from ..validation.metrics import angular_error_deg
from .separation import PolarisationError

__all__ = ["GROOVE_EDGE_PX", "IMAGE_PATHS", "PATHS", "SHADOW_COS", "best_path", "directly_lit", "plane_angle_rms",
           "polarised_acquisition", "score_scene", "shadow_rejecting_ps"]

CHANNELS = ("red", "green", "blue")
#: Pixels left out next to a groove's bottom and rims (the recovered normal there mixes both sides).
GROOVE_EDGE_PX = 2
PATHS = {
    "total": "Lambertian PS (least squares), total images I_par + I_per",
    "crossed": "Lambertian PS (least squares), crossed (diffuse-only) images",
    "parallel": "Lambertian PS (least squares), parallel images",
    "mixed": "Lambertian PS (least squares), all parallel and crossed images (the former default)",
    "robust_crossed": "robust PS (trimmed + Tukey IRLS), crossed images",
    "shadow_crossed": "least squares with leave-one-out attached-shadow rejection, crossed images",
    "specular_ts": "shape from specular, Torrance–Sparrow, specular only (thesis eq. 5.4)",
    "specular_ward": "shape from specular, Ward, specular only (thesis eq. 5.4)",
    "diffspec_ward": "shape from specular, Ward, diffuse+specular (thesis §5.7)",
    "default": "`skinps reconstruct` default of the polarised acquisition",
}
#: Least-squares PS of a choice of images: what ``ReconstructionSettings.polarised_images`` chooses among.
IMAGE_PATHS = ("total", "crossed", "parallel", "mixed")
#: A light whose leave-one-out solution has n·l below this is taken as in attached shadow.
SHADOW_COS = 0.05


def polarised_acquisition(scene) -> Acquisition:
    """``scene`` (a polarised :class:`~napari_skinps.validation.bench.BenchScene`) as a capture stores it: the L
    parallel images then the L crossed ones, each with its analyser state, the lights repeated."""
    par, cro = scene.components["parallel"], scene.components["crossed"]
    n = len(scene.lights)
    return Acquisition(np.concatenate([par, cro]).astype(np.float32), CHANNELS,
                       np.concatenate([scene.lights, scene.lights]), pixel_size_mm=scene.pixel_size_mm,
                       polariser=("parallel",) * n + ("crossed",) * n,
                       metadata=AcquisitionMetadata(source=f"physics bench {scene.name}"),
                       ground_truth=GroundTruth(normals=scene.normals, height_mm=scene.height_mm, mask=scene.mask))


def directly_lit(height_mm, normals, lights, pixel_size_mm) -> np.ndarray:
    """(H, W) int: how many lights reach each pixel directly (neither attached nor cast shadow), from the truth.

    Attached: ``n·l ≤ 0``. Cast: the renderer's horizon march
    (:func:`~napari_skinps.synthetic.light_transport.cast_shadows`, 1e-4 mm margin) on the true height.
    """
    from ..synthetic.light_transport import cast_shadows

    lights = np.asarray(lights, np.float64)
    attached = np.einsum("hwc,kc->khw", np.asarray(normals, np.float64), lights) > 0
    cast = cast_shadows(height_mm, pixel_size_mm=pixel_size_mm, light_dirs=lights, tolerance_mm=1e-4)
    return (attached & ~cast).sum(axis=0)


def _faces(true_normals, mask):
    """The two faces of a groove along y (true normal tilted to +x / −x), eroded by :data:`GROOVE_EDGE_PX`."""
    nx = true_normals[..., 0]
    st = np.ones((2 * GROOVE_EDGE_PX + 1,) * 2, bool)
    left = ndimage.binary_erosion((nx > 0.05) & mask, st)
    right = ndimage.binary_erosion((nx < -0.05) & mask, st)
    return left, right


def plane_angle_rms(normals, true_normals, mask) -> float:
    """RMS over mirrored pixel pairs (column c ↔ W − 1 − c) of the angle between the recovered normals minus the
    true one (thesis eq. 5.3), for a groove along y centred on the image; NaN without pairs."""
    left, right = _faces(true_normals, mask)
    pair = left & right[:, ::-1]
    if not pair.any():
        return float("nan")
    n = np.asarray(normals, np.float64)
    t = np.asarray(true_normals, np.float64)
    ang = lambda a, b: np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1, 1)))  # noqa: E731
    err = ang(n, n[:, ::-1])[pair] - ang(t, t[:, ::-1])[pair]
    return float(np.sqrt(np.mean(err ** 2)))


def shadow_rejecting_ps(images, light_dirs, mask=None):
    """Least-squares PS that drops, per pixel, one light the surface faces away from (attached shadow).

    With K ≥ 4 lights the darkest observation of each pixel is left out: where the least-squares normal of the
    other K − 1 says the surface faces away from that light (``n·l`` below :data:`SHADOW_COS`) it stays out
    (its observation is interreflected light, which bends the normal toward it), else all K are used.
    After Barsky & Petrou, "The 4-source photometric stereo technique for three-dimensional surfaces in the
    presence of highlights and shadows", IEEE TPAMI 25(10), 1239–1252 (2003), who test the K = 4 intensities'
    consistency the same way; here only shadows (the crossed images have no highlights).

    Returns
    -------
    normals : (H, W, 3) float32
    valid : (H, W) bool
    """
    I = np.asarray(images, np.float64)
    K, H, W = I.shape
    L = np.asarray(light_dirs, np.float64)
    flat = I.reshape(K, -1)
    best_g = np.linalg.pinv(L) @ flat                                   # (3, N): all K lights
    darkest = np.argmin(flat, axis=0)                                   # a shadowed light is the darkest one
    for j in range(K):
        keep = np.arange(K) != j
        g = np.linalg.pinv(L[keep]) @ flat[keep]
        c = (L[j] @ g) / np.maximum(np.linalg.norm(g, axis=0), 1e-12)
        best_g = np.where((darkest == j) & (c < SHADOW_COS), g, best_g)
    norm = np.linalg.norm(best_g, axis=0)
    valid = norm > 0
    if mask is not None:
        valid &= np.asarray(mask, bool).ravel()
    n = np.where(valid, best_g / np.maximum(norm, 1e-12), np.array([[0.0], [0.0], [1.0]]))
    return n.T.reshape(H, W, 3).astype(np.float32), valid.reshape(H, W)


def _specular(scene, c, model, target):
    from .specular_shape import shape_from_specular
    from ..reflectance import reflectance_model

    par, cro = scene.components["parallel"][..., c], scene.components["crossed"][..., c]
    alpha, eta = float(scene.meta.get("alpha", 0.3)), float(scene.meta.get("eta", 1.4))
    ptype = reflectance_model(model).params_type
    params = ptype(rho_s=1.0, m=alpha, eta=eta) if model == "torrance_sparrow" else ptype(rho_s=1.0, sigma=alpha)
    res = shape_from_specular(np.clip(par - cro, 0, None), 2 * cro, scene.lights, model=model, params=params,
                              mask=scene.mask, target=target, fit_scale=True)
    return res.normals, res.mask


def _normals(scene, path, c, default_rec=None):
    par, cro = scene.components["parallel"][..., c], scene.components["crossed"][..., c]
    L = scene.lights
    ps = lambda I, LL, method="lsq": photometric_stereo(I, LL, mask=scene.mask, method=method,  # noqa: E731
                                                        dark_fraction=DEFAULT_DARK_FRACTION)
    if path in (*IMAGE_PATHS, "robust_crossed", "shadow_crossed"):
        if path == "mixed":
            nm = ps(np.concatenate([par, cro]), np.concatenate([L, L]))
        elif path == "robust_crossed":
            nm = ps(cro, L, "robust")
        elif path == "shadow_crossed":
            return shadow_rejecting_ps(cro, L, scene.mask)
        else:
            nm = ps({"total": par + cro, "crossed": cro, "parallel": par}[path], L)
        return nm.normals, nm.mask
    if path == "specular_ts":
        return _specular(scene, c, "torrance_sparrow", "specular")
    if path == "specular_ward":
        return _specular(scene, c, "ward", "specular")
    if path == "diffspec_ward":
        return _specular(scene, c, "ward", "diffuse+specular")
    if path == "default":
        r = default_rec[CHANNELS[c]]
        return r.normals, r.mask
    raise PolarisationError(f"unknown path {path!r}; valid: {list(PATHS)}")


def score_scene(scene, paths=tuple(PATHS), channels=CHANNELS) -> dict:
    """``{path: {channel: {"mean_angular_error_deg": …, "plane_angle_rms_deg": … (groove scenes)}}}``; the
    ``"default"`` entry also has ``"images"``: what the default reconstruction used."""
    groove = "normal_angle_deg" in scene.meta
    seen = directly_lit(scene.height_mm, scene.normals, scene.lights, scene.pixel_size_mm) >= 3
    rec = reconstruct(polarised_acquisition(scene), channels=tuple(channels)) if "default" in paths else None
    out = {}
    for path in paths:
        out[path] = {}
        for ch in channels:
            n, m = _normals(scene, path, CHANNELS.index(ch), rec)
            valid = m & scene.mask & seen
            e = {"mean_angular_error_deg": float(np.nanmean(angular_error_deg(n, scene.normals, valid)))}
            if groove:
                e["plane_angle_rms_deg"] = plane_angle_rms(n, scene.normals, valid)
            out[path][ch] = e
    if rec is not None:
        out["default"]["images"] = rec.parameters.get("polarised_images")
    out["seen_fraction"] = float(seen[scene.mask].mean())
    return out


def best_path(scores: dict, channel: str, metric: str, among=None) -> tuple[str, float]:
    """(path, value) with the lowest ``metric`` for ``channel`` among ``among`` (default every path but
    ``default``)."""
    among = [p for p in (among or PATHS) if p != "default" and p in scores]
    vals = {p: scores[p][channel][metric] for p in among}
    p = min(vals, key=lambda k: vals[k])
    return p, vals[p]
