"""Near-LED calibration: positions from a chrome sphere at known positions, profile and intensity from a plane.

Public objects
--------------
SpherePose           where a chrome sphere was: centre (mm, camera frame) and radius (mm).
PlaneTarget          a flat diffuse target: its height at the origin (mm) and its unit normal (tilt).
LEDCalibration       the LEDs and the residuals: ray miss distances (mm), shading RMS (relative).
highlight_rays       per LED, the ray a chrome sphere's highlight reflects toward it (origin, direction).
refine_highlight     sub-pixel highlight position (quadratic fit of log I around the detected highlight).
intersect_rays       least-squares point nearest to a set of rays, and each ray's miss distance.
leds_from_spheres    LED positions from chrome-sphere images at two or more known positions.
fit_leds_to_plane    LED position, principal direction, µ and RGB intensity from a diffuse plane's shading.

Frame and LED model: :mod:`napari_skinps.reconstruction.near_light` (mm, x right, y up, z toward the
orthographic camera, origin at the image centre on the working plane; irradiance ``Φ (n_s·(−ŝ))^µ / |s|²``,
Quéau et al. 2018 [1]_, eq. 2.8). The plane fit evaluates that module's :func:`light_fields`: one model.

Method
------
*Sphere* ([1]_ §3.1; the highlight finding and the reflection are :mod:`.lights`'): in the image of a mirror
sphere under LED k, the highlight is where the normal ``n`` bisects the view ``v = (0, 0, 1)`` and the direction
to the LED, so the LED lies on the ray from the surface point ``P = C + R n`` along ``r = 2 (n·v) n − v``. With
the sphere at two or more positions the rays of one LED meet at it; its position is the point minimising the
sum of squared distances to the rays, ``(Σ (I − r rᵀ)) S = Σ (I − r rᵀ) P`` (closed form). ``C``'s x, y are the
circle fitted to the silhouette (in mm: the sub-pixel centre beats a hand measurement); its z and ``R`` are the
known ones (the given x, y and ``R`` are checked against the image: a wrong pixel size or frame is refused).

*Plane* ([1]_ §3.2): the image of a Lambertian plane under LED k is ``ρ Φ (n_s·(−ŝ))^µ max(0, n_p·ŝ) / |s|²``;
``S``, ``n_s`` (two angles) and µ are fitted by :func:`scipy.optimize.least_squares` (trust region, bounds
z > 0, µ ≥ 0) on the relative residual, ``ρΦ`` eliminated in closed form at each step (variable projection);
then ``Φ`` per channel is the least-squares scale of each channel. ``ρ`` is unknown, so Φ is relative (the
ratios between LEDs and channels are what reconstruction uses).

References
----------
.. [1] Y. Quéau, B. Durix, T. Wu, D. Cremers, F. Lauze, J.-D. Durou, "LED-based photometric stereo: modeling,
       calibration and numerical solution", J. Math. Imaging Vis. 60, 313-340 (2018).
       :doi:`10.1007/s10851-017-0761-1`
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..reconstruction.near_light import LED, NearLightError, light_fields
from .errors import CalibrationError
from .sphere import VIEW

__all__ = ["LEDCalibration", "PlaneTarget", "SpherePose", "fit_leds_to_plane", "highlight_rays", "intersect_rays",
           "leds_from_spheres", "refine_highlight"]

#: The sphere's x, y given may differ from the fitted silhouette's by this much (mm), its radius by this fraction.
MAX_CENTRE_OFFSET_MM, MAX_RADIUS_MISMATCH = 1.0, 0.05
#: Plane-fit sample grid (longest side, px): the shading is smooth, a few thousand points determine it.
PLANE_FIT_PX = 64
_CHANNELS = ("red", "green", "blue")


@dataclass(frozen=True)
class SpherePose:
    """A chrome sphere's known position: ``centre_mm`` (x, y, z; camera frame) and ``radius_mm``."""

    centre_mm: tuple[float, float, float]
    radius_mm: float

    def __post_init__(self):
        c = np.asarray(self.centre_mm, dtype=float)
        if c.shape != (3,) or not np.isfinite(c).all() or not float(self.radius_mm) > 0:
            raise CalibrationError(f"sphere pose: centre must be 3 finite numbers (mm) and radius > 0 mm, got "
                                   f"{self.centre_mm!r}, {self.radius_mm!r}")
        object.__setattr__(self, "centre_mm", tuple(c.tolist()))
        object.__setattr__(self, "radius_mm", float(self.radius_mm))


@dataclass(frozen=True)
class PlaneTarget:
    """A flat diffuse target through ``(0, 0, height_mm)`` with unit ``normal`` (toward the camera; tilt)."""

    height_mm: float = 0.0
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def __post_init__(self):
        n = np.asarray(self.normal, dtype=float)
        if n.shape != (3,) or not np.isfinite(n).all() or not n[2] > 0.1 or not np.isfinite(self.height_mm):
            raise CalibrationError(f"plane target: normal must face the camera (z > 0.1 × its length) and the "
                                   f"height be finite, got normal {self.normal!r}, height {self.height_mm!r}")
        object.__setattr__(self, "normal", tuple((n / np.linalg.norm(n)).tolist()))
        object.__setattr__(self, "height_mm", float(self.height_mm))

    def points(self, shape, pixel_size_mm: float, step: int = 1) -> np.ndarray:
        """(N, 3) camera-frame points (mm) of every ``step``-th pixel centre of an image of ``shape``."""
        h, w = shape
        x = (np.arange(0, w, step) - (w - 1) / 2) * pixel_size_mm
        y = ((h - 1) / 2 - np.arange(0, h, step)) * pixel_size_mm
        X, Y = np.meshgrid(x, y)
        nx, ny, nz = self.normal
        return np.stack([X, Y, self.height_mm - (nx * X + ny * Y) / nz], axis=-1).reshape(-1, 3)


@dataclass(frozen=True, eq=False)
class LEDCalibration:
    """Calibrated LEDs and what their fit left.

    Parameters
    ----------
    leds : tuple of LED
        One per image, in the acquisitions' image order.
    ray_miss_mm : (K, P) ndarray or None
        Distance (mm) of each LED from its ray of each of the P sphere positions (the sphere step's residual).
    shading_rms : (K,) ndarray or None
        RMS of the plane fit's residual relative to the mean image value (the plane step's residual).
    highlights_rc : (P, K, 2) ndarray or None
        Highlight positions (row, column) per sphere position and LED.
    method : str
        ``"sphere"``, ``"plane"`` or ``"sphere+plane"``.
    """

    leds: tuple
    ray_miss_mm: np.ndarray | None = None
    shading_rms: np.ndarray | None = None
    highlights_rc: np.ndarray | None = None
    method: str = "sphere"

    def summary(self) -> str:
        """One line per LED: position, distance, µ, residuals."""
        lines = [f"{len(self.leds)} LEDs ({self.method}):"]
        for k, led in enumerate(self.leds):
            p = np.asarray(led.position_mm)
            text = f"  LED {k}: ({p[0]:+.2f}, {p[1]:+.2f}, {p[2]:+.2f}) mm, {np.linalg.norm(p):.1f} mm away"
            if self.shading_rms is not None:
                text += f", µ {led.mu:.2f}, shading rms {100 * self.shading_rms[k]:.2f} %"
            if self.ray_miss_mm is not None:
                text += f", ray miss {self.ray_miss_mm[k].max():.3f} mm"
            lines.append(text)
        return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- sphere
def highlight_rays(images, mask, pose: SpherePose, pixel_size_mm: float, *, rel_threshold: float = 0.5,
                   min_contrast: float = 2.0):
    """Rays toward the LEDs from one chrome-sphere position: ``(origins (K, 3), directions (K, 3), LightCalibration)``.

    ``images`` (K, H, W) one per LED, ``mask`` the sphere's silhouette; highlights and reflected directions are
    :func:`~.lights.lights_from_chrome_sphere`'s.
    """
    from .lights import lights_from_chrome_sphere

    imgs = np.asarray(images, dtype=np.float64)
    lc = lights_from_chrome_sphere(imgs, mask, rel_threshold=rel_threshold, min_contrast=min_contrast)
    h, w = imgs.shape[1:]
    ps = float(pixel_size_mm)
    (r0, c0), rad_mm = lc.sphere.centre_rc, lc.sphere.radius_px * ps
    centre = np.array([(c0 - (w - 1) / 2) * ps, ((h - 1) / 2 - r0) * ps, pose.centre_mm[2]])
    offset = float(np.hypot(*(centre[:2] - pose.centre_mm[:2])))
    if offset > MAX_CENTRE_OFFSET_MM:
        raise CalibrationError(f"sphere at {pose.centre_mm} mm: its silhouette is centred at ({centre[0]:.2f}, "
                               f"{centre[1]:.2f}) mm, {offset:.2f} mm away; check the position, the pixel size "
                               f"({ps:g} mm) and that the image is framed like the acquisitions")
    if abs(rad_mm - pose.radius_mm) > MAX_RADIUS_MISMATCH * pose.radius_mm:
        raise CalibrationError(f"sphere radius {pose.radius_mm:g} mm but its silhouette measures {rad_mm:.3f} mm "
                               f"({lc.sphere.radius_px:.1f} px × {ps:g} mm); check the radius and the pixel size")
    pos = np.array([refine_highlight(img, rc) for img, rc in zip(imgs, lc.highlights_rc)])
    n = lc.sphere.normal_at(pos)
    dirs = 2 * n[:, 2:3] * n - VIEW  # lights.py's reflection, at the refined positions
    return centre + pose.radius_mm * n, dirs, dataclasses.replace(lc, highlights_rc=pos, light_dirs=dirs)


def refine_highlight(image, rc, *, half: int = 2) -> np.ndarray:
    """Sub-pixel (row, col) of a highlight near ``rc``: the vertex of a quadratic fitted to ``log I`` on the
    (2 half + 1)² pixels around the brightest pixel near ``rc`` (a Gaussian-like spot's log is quadratic; the
    thresholded centroid of :func:`~.lights.find_highlight` is biased toward the brightest pixel when the spot
    spans few pixels). Falls back to ``rc`` when the fit has no maximum inside the window."""
    img = np.asarray(image, dtype=np.float64)
    r0, c0 = (int(round(v)) for v in rc)
    h, w = img.shape
    win = img[max(r0 - 1, 0):r0 + 2, max(c0 - 1, 0):c0 + 2]
    dr, dc = np.unravel_index(int(np.argmax(win)), win.shape)
    r0, c0 = max(r0 - 1, 0) + dr, max(c0 - 1, 0) + dc
    if not (half <= r0 < h - half and half <= c0 < w - half):
        return np.asarray(rc, dtype=np.float64)
    patch = img[r0 - half:r0 + half + 1, c0 - half:c0 + half + 1]
    y, x = (a.ravel() - half for a in np.mgrid[-half:half + 1, -half:half + 1] + half)
    v = patch.ravel()
    ok = v > 0.05 * v.max()
    if ok.sum() < 6:
        return np.asarray(rc, dtype=np.float64)
    A = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=1)[ok]
    sw = v[ok]  # weights I: the bright core dominates, the noisy tails little
    a = np.linalg.lstsq(A * sw[:, None], np.log(v[ok]) * sw, rcond=None)[0]
    hess = np.array([[2 * a[3], a[4]], [a[4], 2 * a[5]]])
    if not (np.linalg.eigvalsh(hess) < 0).all():
        return np.asarray(rc, dtype=np.float64)
    dx, dy = np.linalg.solve(hess, -a[1:3])
    if abs(dx) > half or abs(dy) > half:
        return np.asarray(rc, dtype=np.float64)
    return np.array([r0 + dy, c0 + dx])


def intersect_rays(origins, directions) -> tuple[np.ndarray, np.ndarray]:
    """The point nearest (least squares) to rays ``origins + t directions`` (P, 3), and each ray's distance to it.

    Raises
    ------
    CalibrationError
        Fewer than 2 rays, or (nearly) parallel rays: the point is not determined.
    """
    o = np.asarray(origins, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    proj = np.eye(3)[None] - d[:, :, None] * d[:, None, :]  # (I − d dᵀ): the distance from each ray
    a, b = proj.sum(axis=0), np.einsum("pij,pj->i", proj, o)
    if len(o) < 2 or np.linalg.cond(a) > 1e6:
        raise CalibrationError(f"{len(o)} ray(s), (nearly) parallel: place the sphere at two or more positions "
                               "a few millimetres apart (sideways or in height)")
    s = np.linalg.solve(a, b)
    miss = np.linalg.norm(np.einsum("pij,pj->pi", proj, s[None] - o), axis=1)
    return s, miss


def leds_from_spheres(stacks, masks, poses, pixel_size_mm: float, *, rel_threshold: float = 0.5,
                      min_contrast: float = 2.0) -> LEDCalibration:
    """LED positions from K images of a chrome sphere at each of P ≥ 2 known positions (isotropic LEDs).

    Parameters
    ----------
    stacks : sequence of (K, H, W) array_like
        One stack per sphere position, image k under LED k.
    masks : sequence of (H, W) array_like
        The sphere's silhouette in each stack.
    poses : sequence of SpherePose
    pixel_size_mm : float or sequence of float
        One for all stacks, or one per stack.
    rel_threshold, min_contrast
        Highlight detection (:func:`~.lights.find_highlight`).
    """
    if not (len(stacks) == len(masks) == len(poses)) or len(stacks) < 2:
        raise CalibrationError(f"LED positions need the chrome sphere at 2 or more positions, each with its mask "
                               f"and pose; got {len(stacks)} stack(s), {len(masks)} mask(s), {len(poses)} pose(s)")
    rays = []
    for i, (stack, mask, pose, ps) in enumerate(zip(stacks, masks, poses, np.broadcast_to(pixel_size_mm, len(poses)))):
        try:
            rays.append(highlight_rays(stack, mask, pose, float(ps), rel_threshold=rel_threshold,
                                       min_contrast=min_contrast))
        except CalibrationError as exc:
            raise CalibrationError(f"sphere position {i + 1}: {exc}") from None
    counts = {len(o) for o, _, _ in rays}
    if len(counts) != 1:
        raise CalibrationError(f"the sphere stacks have different image counts {sorted(counts)}: one image per LED")
    leds, miss = [], []
    for k in range(counts.pop()):
        try:
            s, m = intersect_rays([o[k] for o, _, _ in rays], [d[k] for _, d, _ in rays])
            leds.append(LED(tuple(s)))
        except (CalibrationError, NearLightError) as exc:
            raise CalibrationError(f"LED {k}: {exc}") from None
        miss.append(m)
    return LEDCalibration(tuple(leds), np.array(miss), None, np.array([lc.highlights_rc for _, _, lc in rays]))


# ---------------------------------------------------------------------------------------------- plane
def _angles(direction) -> tuple[float, float]:
    """(θ, φ) of a unit vector pointing down: θ from −z, φ the azimuth of its x, y."""
    d = np.asarray(direction, dtype=float)
    return float(np.arccos(np.clip(-d[2], -1, 1))), float(np.arctan2(d[1], d[0]))


def _direction(theta, phi) -> tuple[float, float, float]:
    return (float(np.sin(theta) * np.cos(phi)), float(np.sin(theta) * np.sin(phi)), float(-np.cos(theta)))


def _shading(x, pts, normal):
    """Unit-Φ shading ``(n_s·(−ŝ))^µ max(0, n_p·ŝ) / |s|²`` of ``x = (Sx, Sy, Sz, θ, φ, µ)``; normals (3,) or (N, 3)."""
    led = LED(tuple(x[:3]), _direction(x[3], x[4]), x[5])
    dirs, att = light_fields([led], pts)
    cos = np.einsum("nj,nj->n", dirs[0], np.broadcast_to(np.asarray(normal, np.float32), dirs[0].shape))
    return (att[0] * np.maximum(cos, 0)).astype(np.float64)


def _fit_one(img, pts, normal, x0, fit_position: bool):
    """least_squares of ``x = (Sx, Sy, Sz, θ, φ, µ)`` (the position fixed unless ``fit_position``): (x, rms)."""
    from scipy.optimize import least_squares

    scale, x0 = float(np.mean(img)), np.asarray(x0, float)
    free = slice(0, 6) if fit_position else slice(3, 6)

    def resid(y):
        x = x0.copy()
        x[free] = y
        g = _shading(x, pts, normal)
        a = float(g @ img) / max(float(g @ g), 1e-300)  # ρΦ in closed form (variable projection)
        return (a * g - img) / scale

    lo = np.array([-np.inf, -np.inf, 1e-3, 0.0, -np.inf, 0.0])[free]
    hi = np.array([np.inf, np.inf, np.inf, np.pi / 2, np.inf, 50.0])[free]
    res = least_squares(resid, np.clip(x0[free], lo + 1e-9, hi - 1e-9), bounds=(lo, hi), diff_step=1e-4,
                        x_scale="jac", xtol=1e-10, ftol=1e-12, max_nfev=400)
    x = x0.copy()
    x[free] = res.x
    return x, float(np.sqrt(np.mean(res.fun ** 2)))


def _plane_samples(images, pixel_size_mm, plane: PlaneTarget, mask, n_leds):
    """(points (N, 3) float32, values (K, N, C), normal) of one plane stack on the fit's sample grid."""
    imgs = np.asarray(images, dtype=np.float64)
    if imgs.ndim == 3:
        imgs = imgs[..., None]
    if imgs.ndim != 4 or len(imgs) != n_leds:
        raise CalibrationError(f"plane images must be (K, H, W[, C]) with one initial LED each; got shape "
                               f"{np.shape(images)} and {n_leds} LED(s)")
    k, h, w, c = imgs.shape
    step = max(1, int(np.ceil(max(h, w) / PLANE_FIT_PX)))
    keep = (np.ones((h, w), bool) if mask is None else np.asarray(mask, bool))[::step, ::step].ravel()
    pts = plane.points((h, w), pixel_size_mm, step).astype(np.float32)[keep]
    if len(pts) < 50:
        raise CalibrationError(f"plane target: only {len(pts)} sample points inside the mask; use a larger target")
    return pts, imgs[:, ::step, ::step].reshape(k, -1, c)[:, keep], plane.normal


def fit_leds_to_plane(images, pixel_size_mm: float, initial, *, plane: PlaneTarget = PlaneTarget(), mask=None,
                      channels=_CHANNELS, fit_position: bool = True) -> LEDCalibration:
    """LED position, principal direction, µ and per-channel intensity from images of a flat diffuse target.

    Parameters
    ----------
    images : (K, H, W) or (K, H, W, C) array_like
        Linear images, image k under LED k (C channels named by ``channels``; one channel: every Φ the same).
    pixel_size_mm : float (or one per plane stack)
    initial : sequence of LED
        Starting points (e.g. :func:`leds_from_spheres`' positions, aimed at the centre, µ = 1).
    plane : PlaneTarget, or a list of them
        Where the target is (height at the origin, normal); known. A list: ``images`` and ``mask`` are lists
        too (one stack per target position; the same target material: one ρΦ per LED and channel).
    mask : (H, W) array_like of bool, optional
        The target's pixels (default: all).
    fit_position : bool
        False keeps the initial positions (e.g. from the sphere) and fits direction, µ and Φ only.

    Returns
    -------
    LEDCalibration
        ``method`` "plane" and ``shading_rms`` per LED (relative to the mean value).
    """
    multi = isinstance(plane, (list, tuple)) and not isinstance(plane, PlaneTarget)
    planes, stacks = (list(plane), list(images)) if multi else ([plane], [images])
    masks = list(mask) if multi and mask is not None else [mask] * len(planes)
    if not (len(planes) == len(stacks) == len(masks)):
        raise CalibrationError(f"{len(stacks)} plane stack(s) for {len(planes)} plane target(s): one each")
    pss = np.broadcast_to(pixel_size_mm, len(planes)).astype(float)
    samples = [_plane_samples(st, ps, pl, m, len(initial)) for st, ps, pl, m in zip(stacks, pss, planes, masks)]
    pts = np.concatenate([p for p, _, _ in samples])
    sub = np.concatenate([v for _, v, _ in samples], axis=1)
    normals = np.concatenate([np.broadcast_to(np.float32(n), p.shape) for p, _, n in samples])
    c = sub.shape[-1]
    leds, rms = [], []
    for i, led0 in enumerate(initial):
        grey = sub[i].mean(axis=1)
        if not (grey > 0).any():
            raise CalibrationError(f"plane image {i}: no light on the target")
        x, r = _fit_one(grey, pts, normals, [*led0.position_mm, *_angles(led0.direction), led0.mu],
                        fit_position)
        g = _shading(x, pts, normals)
        phi = np.array([float(g @ sub[i, :, j]) / float(g @ g) for j in range(c)])
        if np.any(phi <= 0):
            raise CalibrationError(f"plane image {i}: the fit found no light in channel(s) "
                                   f"{[channels[j] for j in np.flatnonzero(phi <= 0)]}")
        named = dict(zip(channels, phi.tolist()))  # a channel not measured: the mean of those that are
        rgb = tuple(named.get(n, float(phi.mean())) for n in _CHANNELS)
        leds.append(LED(tuple(x[:3]), _direction(x[3], x[4]), float(x[5]), rgb))
        rms.append(r)
    return LEDCalibration(tuple(leds), None, np.array(rms), None, "plane")

