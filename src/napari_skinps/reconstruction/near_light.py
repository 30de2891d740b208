"""Near point-light (LED) photometric stereo: the LED model, ``leds.txt``, per-pixel light fields, the solver.

Public objects
--------------
LED                 one LED: position (mm), optional principal direction and anisotropy µ, RGB intensity.
led_ring            LEDs on a ring around the camera axis at a given distance, aimed at the patch centre.
read_leds_txt       a plain ``leds.txt`` (one row per image: ``x y z`` or ``x y z dx dy dz mu``) → LEDs.
write_leds_txt      LEDs → ``leds.txt`` (exclusive unless ``overwrite``, atomic).
light_fields        per-point unit light vectors and attenuations of a set of LEDs.
surface_points      camera-frame points (mm) of a height map's pixel centres.
near_light_ps       the solver (:mod:`.near_light_solver`): per-pixel-light PS alternated with integration.
NearLightResult     its result (normal map, height, iterations, last height change).
near_light_channel  one channel of ``reconstruct`` with near lights; check_near_light (pixel size, LED count).
leds_rows           ``[x, y, z, dx, dy, dz, mu]`` per LED.
leds_to_json        LEDs → the versioned JSON section (calibration file, acquisition metadata); leds_from_json back.
leds_from_acquisition  the LEDs of an acquisition's applied calibration (``skinps calibrate leds``), or None.
NearLightError      invalid LED input (a ``ValueError``).

Model (Quéau, Durix, Wu, Cremers, Lauze & Durou 2018 [1]_, eqs. 2.4-2.8): the LED at ``S`` with principal
direction ``n_s`` and anisotropy µ lights the surface point ``P`` along ``s = S − P`` with irradiance
``Φ (n_s · (−ŝ))^µ / |s|²``, ``ŝ = s / |s|`` (µ = 0 isotropic, µ = 1 Lambertian emitter, > 1 narrower);
a Lambertian point then has brightness ``ρ Φ (n_s·(−ŝ))^µ / |s|² · max(0, n · ŝ)``.

Frame: mm, x right, y up, z toward the camera, origin at the patch centre on the working plane; the camera is
orthographic (telecentric) so pixel ``(row, col)`` is at ``x = (col − (W−1)/2) ps``, ``y = ((H−1)/2 − row) ps``.
The integrated height has zero mean over the valid pixels: the working plane is the patch's mean height.

References
----------
.. [1] Y. Quéau, B. Durix, T. Wu, D. Cremers, F. Lauze, J.-D. Durou, "LED-based photometric stereo: modeling,
       calibration and numerical solution", J. Math. Imaging Vis. 60, 313-340 (2018).
       :doi:`10.1007/s10851-017-0761-1`
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputNotFoundError, SkinpsError
from .photometric_stereo import PhotometricStereoError

__all__ = ["LED", "LEDS_EXTRA_KEY", "LEDS_FORMAT_VERSION", "NearLightError", "NearLightResult", "check_near_light",
           "led_ring", "leds_from_acquisition", "leds_from_json", "leds_rows", "leds_to_json", "light_fields",
           "near_light_channel", "near_light_ps", "read_leds_txt", "surface_points", "write_leds_txt"]

_RGB = {"red": 0, "green": 1, "blue": 2}


class NearLightError(SkinpsError, ValueError):
    """Invalid LED model or ``leds.txt``; the message names the input and what is wrong."""


@dataclass(frozen=True)
class LED:
    """One LED of the rig.

    Parameters
    ----------
    position_mm : (x, y, z)
        Camera frame, origin at the patch centre on the working plane, z toward the camera.
    direction : (dx, dy, dz), optional
        Principal direction ``n_s`` (normalised here); default: aimed at the origin.
    mu : float
        Anisotropy µ ≥ 0 of the emission profile ``(n_s · (−ŝ))^µ``; 0 (default) is isotropic.
    intensity : (r, g, b)
        Radiant intensity Φ per colour channel (relative; 1 when the acquisition's light intensities apply).
    """

    position_mm: tuple[float, float, float]
    direction: tuple[float, float, float] | None = None
    mu: float = 0.0
    intensity: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self):
        pos = np.asarray(self.position_mm, dtype=float)
        if pos.shape != (3,) or not np.isfinite(pos).all():
            raise NearLightError(f"LED position must be 3 finite numbers (mm), got {self.position_mm!r}")
        if pos[2] <= 0:
            raise NearLightError(f"LED position z must be > 0 (toward the camera, mm), got {pos[2]:g}")
        d = -pos if self.direction is None else np.asarray(self.direction, dtype=float)
        if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) == 0:
            raise NearLightError(f"LED direction must be 3 finite numbers, not all 0, got {self.direction!r}")
        mu = float(self.mu)
        if not (math.isfinite(mu) and mu >= 0):
            raise NearLightError(f"LED mu (anisotropy) must be finite and >= 0, got {self.mu!r}")
        phi = np.broadcast_to(np.asarray(self.intensity, dtype=float), (3,))
        if not (np.isfinite(phi).all() and (phi > 0).all()):
            raise NearLightError(f"LED intensity must be > 0 per channel, got {self.intensity!r}")
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen dataclass)
        set_("position_mm", tuple(pos.tolist()))
        set_("direction", tuple((d / np.linalg.norm(d)).tolist()))
        set_("mu", mu)
        set_("intensity", tuple(phi.tolist()))

    def intensity_for(self, channel: str) -> float:
        """Φ of ``channel`` (red, green, blue; any other channel: the mean of the three)."""
        i = _RGB.get(channel)
        return float(np.mean(self.intensity)) if i is None else self.intensity[i]


def led_ring(n: int = 4, *, distance_mm: float, slant_deg: float = 40.0, mu: float = 1.0,
             azimuth0_deg: float = 0.0) -> tuple[LED, ...]:
    """``n`` LEDs at ``distance_mm`` from the patch centre, ``slant_deg`` from the camera axis, aimed at it.

    Their intensity is ``distance_mm²`` so that each gives irradiance 1 at the centre, facing it.
    """
    a = np.deg2rad(azimuth0_deg + 360.0 * np.arange(int(n)) / int(n))
    s = np.deg2rad(slant_deg)
    pos = distance_mm * np.stack([np.sin(s) * np.cos(a), np.sin(s) * np.sin(a), np.full_like(a, np.cos(s))], 1)
    return tuple(LED(tuple(p), None, mu, (distance_mm ** 2,) * 3) for p in pos)


def read_leds_txt(path: str | os.PathLike, *, n_images: int | None = None) -> tuple[LED, ...]:
    """Read ``leds.txt``: one row per image, ``x y z`` (mm; isotropic) or ``x y z dx dy dz mu``.

    Blank lines and ``#`` comments are skipped. ``n_images``: the acquisition's image count, checked.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputNotFoundError(f"LED file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise NearLightError(f"LED file {path}: cannot be read as text ({exc})") from None
    leds = []
    for i, line in enumerate(text.splitlines(), 1):
        fields = line.split("#", 1)[0].replace(",", " ").split()
        if not fields:
            continue
        try:
            v = [float(f) for f in fields]
        except ValueError:
            raise NearLightError(f"LED file {path}, line {i}: {line.strip()!r} is not numeric; expected "
                                 "'x y z' or 'x y z dx dy dz mu'") from None
        if len(v) not in (3, 7):
            raise NearLightError(f"LED file {path}, line {i}: {len(v)} values; expected 3 (x y z) or 7 "
                                 "(x y z dx dy dz mu)")
        try:
            leds.append(LED(tuple(v[:3])) if len(v) == 3 else LED(tuple(v[:3]), tuple(v[3:6]), v[6]))
        except NearLightError as exc:
            raise NearLightError(f"LED file {path}, line {i}: {exc}") from None
    if not leds:
        raise NearLightError(f"LED file {path} has no LED row")
    if n_images is not None and len(leds) != n_images:
        raise NearLightError(f"LED file {path} has {len(leds)} row(s) but the acquisition has {n_images} "
                             "image(s); give one row per image")
    return tuple(leds)


def write_leds_txt(path: str | os.PathLike, leds, *, overwrite: bool = False) -> Path:
    """Write ``leds.txt`` (7 columns; µ = 0 rows as 3); refuses an existing file unless ``overwrite``."""
    from ..io.native import atomic_write

    path = Path(path)
    rows = ["# x y z [dx dy dz mu]  (mm, camera frame, origin at the patch centre, z toward the camera)"]
    for led, v in zip(leds, leds_rows(leds)):
        rows.append(" ".join(f"{x:.9g}" for x in (v[:3] if led.mu == 0 else v)))
    with atomic_write(path, overwrite=overwrite) as tmp:
        tmp.write_text("\n".join(rows) + "\n", encoding="utf-8")
    return path


def surface_points(height_mm: np.ndarray, pixel_size_mm: float) -> np.ndarray:
    """(H, W, 3) float32 camera-frame points of the pixel centres at ``height_mm`` (module frame)."""
    h, w = height_mm.shape
    x = ((np.arange(w) - (w - 1) / 2) * pixel_size_mm).astype(np.float32)
    y = (((h - 1) / 2 - np.arange(h)) * pixel_size_mm).astype(np.float32)
    pts = np.empty((h, w, 3), np.float32)
    pts[..., 0], pts[..., 1], pts[..., 2] = x[None, :], y[:, None], height_mm
    return pts


def light_fields(leds, points, *, channel: str = "red") -> tuple[np.ndarray, np.ndarray]:
    """Unit light vectors and attenuations of ``leds`` at ``points`` (N, 3) mm ([1]_ eq. 2.8).

    Returns
    -------
    dirs : (K, N, 3) float32
        ``ŝ = (S − P) / |S − P|``, from the surface toward each LED.
    attenuation : (K, N) float32
        ``Φ_channel · max(0, n_s · (−ŝ))^µ / |S − P|²``.
    """
    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    *dirs, att = _fields(leds, pts[:, 0], pts[:, 1], pts[:, 2], channel)
    return np.stack(dirs, axis=-1), att


def _fields(leds, x, y, z, channel):
    """``light_fields`` as components: lx, ly, lz, attenuation, each (K, N) float32 (contiguous: fast)."""
    S = np.array([led.position_mm for led in leds], dtype=np.float32)
    lx, ly, lz = S[:, 0, None] - x, S[:, 1, None] - y, S[:, 2, None] - z
    r2 = lx * lx
    r2 += ly * ly
    r2 += lz * lz
    inv = 1 / np.sqrt(r2)
    lx *= inv
    ly *= inv
    lz *= inv
    att = np.float32([led.intensity_for(channel) for led in leds])[:, None] / r2
    for k, led in enumerate(leds):
        if led.mu:
            nx, ny, nz = (np.float32(c) for c in led.direction)
            cos = -(nx * lx[k] + ny * ly[k] + nz * lz[k])
            np.maximum(cos, 0, out=cos)
            att[k] *= cos if led.mu == 1 else cos ** np.float32(led.mu)
    return lx, ly, lz, att


def leds_rows(leds) -> list[list[float]]:
    """``[x, y, z, dx, dy, dz, mu]`` per LED (the report's and ``leds.txt``'s columns)."""
    return [[*led.position_mm, *led.direction, led.mu] for led in leds]


#: Version of the LED section (calibration file ``"leds"``, acquisition ``metadata.extra[LEDS_EXTRA_KEY]``).
LEDS_FORMAT_VERSION = 1
#: Where :func:`~napari_skinps.calibration.file.apply_calibration` puts the calibration's LEDs in an acquisition.
LEDS_EXTRA_KEY = "calibration_leds"
_LED_COLUMNS = ("x_mm", "y_mm", "z_mm", "dx", "dy", "dz", "mu", "intensity_red", "intensity_green", "intensity_blue")


def leds_to_json(leds) -> dict:
    """The versioned LED section: ``{"version": 1, "columns": [...], "rows": [[x, y, z, dx, dy, dz, mu, Φr, Φg, Φb]]}``."""
    return {"version": LEDS_FORMAT_VERSION, "columns": list(_LED_COLUMNS),
            "rows": [[*row, *led.intensity] for led, row in zip(leds, leds_rows(leds))]}


def leds_from_json(section: dict, what: str = "LED section") -> tuple[LED, ...]:
    """LEDs of a :func:`leds_to_json` section; NearLightError naming ``what`` for a newer version or a bad row."""
    version = section.get("version")
    if not isinstance(version, int) or not 1 <= version <= LEDS_FORMAT_VERSION:
        raise NearLightError(f"{what}: LED section version {version!r} is not supported (this napari-skinps reads "
                             f"1..{LEDS_FORMAT_VERSION}); update napari-skinps")
    rows = section.get("rows") or []
    if not rows or any(len(r) != len(_LED_COLUMNS) for r in rows):
        raise NearLightError(f"{what}: LED rows must each have {len(_LED_COLUMNS)} values {_LED_COLUMNS}")
    return tuple(LED(tuple(r[:3]), tuple(r[3:6]), r[6], tuple(r[7:10])) for r in rows)


def leds_from_acquisition(acq) -> tuple[LED, ...] | None:
    """The LEDs of ``acq``'s applied calibration (``metadata.extra[LEDS_EXTRA_KEY]``), or None when it has none.

    ``reconstruct`` calls it after applying the calibration the acquisition names, so an acquisition whose
    calibration has LED positions is reconstructed with near lights; a dock can call it to preset its option.
    """
    extra = acq.metadata.extra
    if not extra.get(LEDS_EXTRA_KEY) and acq.metadata.calibration and "calibration_applied" not in extra:
        from ..calibration.file import read_calibration  # attached, not applied yet: the file's LEDs

        path = Path(acq.metadata.calibration)
        return read_calibration(path).leds if path.is_file() else None
    section = extra.get(LEDS_EXTRA_KEY)
    return None if not section else leds_from_json(section, "the acquisition's calibration LEDs")


def check_near_light(acq, leds) -> None:
    """Refuse an acquisition the LEDs cannot reconstruct: no pixel size, or not one LED per image."""
    if not acq.pixel_size_mm:
        raise NearLightError("near-light reconstruction needs the pixel size (mm) of the acquisition; set it "
                             "(skinps reconstruct --pixel-size-mm, or the acquisition's pixel_size_mm)")
    if len(leds) != acq.n_lights:
        raise NearLightError(f"{len(leds)} LED(s) for the acquisition's {acq.n_lights} image(s); give one LED "
                             "(one leds.txt row) per image")


def near_light_channel(acq, channel: str, settings):
    """One channel of :func:`~napari_skinps.reconstruction.pipeline.reconstruct` with near lights.

    Returns the ``ChannelResult`` and the convergence record (iterations, last height change) for the report.
    """
    from .integration import IntegrationError
    from .pipeline import ChannelResult

    try:
        r = near_light_ps(acq.normalised_stack(channel), settings.near_light, pixel_size_mm=acq.pixel_size_mm,
                          mask=acq.mask, saturated=acq.saturated(channel), channel=channel,
                          method=settings.ps_method, dark_fraction=settings.dark_fraction,
                          integrator=settings.integrator)
    except (PhotometricStereoError, IntegrationError) as exc:
        raise type(exc)(f"channel {channel}: {exc}") from exc
    t = r.timings_s
    res = ChannelResult(channel, r.normal_map, r.height, "mm",
                        {"photometric_stereo": t["alternation"] + t["photometric_stereo"],
                         "integration": t["integration"], "near_light_alternation": t["alternation"]},
                        integrator=r.integrator)
    return res, {"iterations": r.iterations, "height_change_mm": r.height_change_mm}


from .near_light_solver import NearLightResult, near_light_ps  # noqa: E402  (the solver uses the model above)
