"""What the simulated rig's camera sees: the synthetic skin, its lights (a far ring or near point LEDs), its motion.

Public objects
--------------
SimScene        the scene of a :class:`~.camera_sim.SimulatedCamera`: noise-free radiance of every LED × die
                colour (cached), or of the lit LEDs on the surface moved to its pose at a frame time
render_radiance the static (K, 4, H, W) radiance cache of a scene (shared between cameras, LRU)

Lights: directional (``light_dirs``, rendered by :func:`~napari_skinps.synthetic.rendering.render_height_field` with
shadows, interreflection, subsurface and specular as the settings say) or near point LEDs at positions in mm
(``leds``, :class:`~napari_skinps.reconstruction.near_light.LED`; rendered by
:func:`~napari_skinps.synthetic.near_light.render_near_light`: 1/r² falloff and emission profile, Lambertian, no
shadows; its white die is the mean of red, green and blue). Motion (``motion``,
:class:`~napari_skinps.synthetic.motion.MotionModel`): the surface is rendered ``margin_px`` larger on each side,
moved rigidly to its pose at the frame's time (:func:`~napari_skinps.synthetic.motion.motion_track`, relative to
the pose at time 0, the capture's start: the ground truth) and cropped, one render per frame of the lit LEDs only.
"""

from __future__ import annotations

import collections
import dataclasses
import threading

import numpy as np

from ..acquisition import CHANNELS, POLARISER_STATES, GroundTruth
from ..synthetic.rendering import SkinSampleSettings, normals_from_height, render_height_field, skin_surface_for
from .camera_base import CameraSettingError

__all__ = ["SimScene", "render_radiance"]

_CACHE: collections.OrderedDict[str, tuple[np.ndarray, GroundTruth]] = collections.OrderedDict()
_CACHE_SIZE = 4
_CACHE_LOCK = threading.Lock()
_RGB = CHANNELS[:3]


def _near_images(height_mm, settings: SkinSampleSettings, leds) -> np.ndarray:
    """(K, H, W, 4) radiance under near LEDs: red, green, blue from the near-light renderer, white their mean."""
    from ..synthetic.near_light import render_near_light

    rgb = render_near_light(height_mm, pixel_size_mm=settings.pixel_size_mm, leds=leds, albedo=settings.albedo,
                            channels=_RGB).images
    return np.concatenate([rgb, rgb.mean(axis=-1, keepdims=True)], axis=-1)


def _render(height_mm, settings: SkinSampleSettings, light_dirs, leds, polariser: str):
    """(K, H, W, 4) radiance (red, green, blue, white) of ``height_mm`` under every light."""
    if leds is not None:
        if polariser != "none":
            raise CameraSettingError("the simulated rig's near LEDs have no polarisers: capture unpolarised")
        return _near_images(height_mm, settings, leds)
    common = dict(pixel_size_mm=settings.pixel_size_mm, light_dirs=light_dirs, albedo=settings.albedo,
                  channels=CHANNELS, shadows=settings.shadows, interreflection=settings.interreflection,
                  subsurface=settings.subsurface, specular=settings.specular, noise=False, bit_depth=None)
    if polariser == "none":
        return render_height_field(height_mm, seed=settings.seed, **common).images
    from ..synthetic.rendering_polarised import render_polarised

    pol = render_polarised(height_mm, seed=settings.seed, **common).acquisition
    k = len(light_dirs)
    return pol.images[:k] if polariser == "parallel" else pol.images[k:]


def render_radiance(settings: SkinSampleSettings, light_dirs: np.ndarray, polariser: str = "none",
                    leds=None) -> tuple[np.ndarray, GroundTruth]:
    """(K, 4, H, W) float32 noise-free radiance for every light × (red, green, blue, white), and the truth.

    ``polariser`` ``"parallel"`` / ``"crossed"``: what the analyser passes with polarisers on the LEDs
    (:func:`napari_skinps.synthetic.rendering_polarised.render_polarised`: the single surface reflection keeps the
    polarisation, Fresnel-weighted; subsurface and interreflected light is depolarised, half passes);
    ``"none"``: no polarisers (the plain renderer). ``leds``: near point LEDs instead of ``light_dirs``.
    """
    if polariser not in POLARISER_STATES:
        raise CameraSettingError(f"polariser must be one of {', '.join(POLARISER_STATES)}; got {polariser!r}")
    key = repr((settings, light_dirs.round(12).tolist(), polariser, leds))
    with _CACHE_LOCK:
        if key in _CACHE:
            _CACHE.move_to_end(key)
            return _CACHE[key]
    h = skin_surface_for(settings).height_mm
    if leds is not None:
        h = h - h.mean()  # the near-light frame's working plane is the patch's mean height
    images = _render(h, settings, light_dirs, leds, polariser)
    truth = GroundTruth(normals=normals_from_height(h, settings.pixel_size_mm), height_mm=np.float32(h))
    radiance = np.ascontiguousarray(np.moveaxis(images, 3, 1), dtype=np.float32)  # (K, C, H, W)
    radiance.flags.writeable = False
    entry = (radiance, truth)
    with _CACHE_LOCK:
        _CACHE[key] = entry
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    return entry


@dataclasses.dataclass(eq=False)
class SimScene:
    """The simulated camera's scene (module docstring).

    Parameters
    ----------
    settings : SkinSampleSettings
    light_dirs : (K, 3) ndarray
        Unit directions toward the LEDs (directional lights; with ``leds`` the directions from the patch centre).
    leds : tuple of LED, optional
        Near point LEDs (mm), one per LED index.
    motion : MotionModel, optional
        Motion of the skin during the capture; None: it keeps still.
    margin_px : int
        Border rendered around the image when the skin moves (larger than the motion during a capture).
    """

    settings: SkinSampleSettings
    light_dirs: np.ndarray
    leds: tuple | None = None
    motion: object | None = None
    margin_px: int = 16

    def __post_init__(self):
        if self.leds is not None and len(self.leds) != len(self.light_dirs):
            raise CameraSettingError(f"leds must give one LED per light ({len(self.light_dirs)}); got "
                                     f"{len(self.leds)}")
        # any border works (the surface is rendered that much larger and cropped): no bound from the image size,
        # which refused --sim-motion on a small simulated image
        if self.motion is not None and not int(self.margin_px) >= 1:
            raise CameraSettingError(f"margin_px (the border rendered around a moving skin) must be >= 1 px; got "
                                     f"{self.margin_px!r}")
        self._big = None  # the margin-wide surface (moving scenes)

    def static(self, polariser: str = "none") -> tuple[np.ndarray, GroundTruth]:
        """(K, 4, H, W) radiance cache and truth of the still scene (:func:`render_radiance`); a moving scene's
        in its rest pose (time 0), which is also its ground truth."""
        if self.motion is None:
            return render_radiance(self.settings, self.light_dirs, polariser, self.leds)
        return self.moving(range(len(self.light_dirs)), np.zeros(3), polariser), self._surface()[1]

    def _surface(self) -> tuple[np.ndarray, GroundTruth]:
        if self._big is None:
            m, s = int(self.margin_px), self.settings
            big = skin_surface_for(dataclasses.replace(s, shape=(s.shape[0] + 2 * m, s.shape[1] + 2 * m))).height_mm
            crop = (slice(m, big.shape[0] - m), slice(m, big.shape[1] - m))
            big = (big - big[crop].mean()).astype(np.float32)
            self._big = big, GroundTruth(normals=normals_from_height(big, s.pixel_size_mm)[crop],
                                         height_mm=big[crop])
        return self._big

    def pose(self, times_s) -> np.ndarray:
        """Pose ``(dx_px, dy_px, rotation_deg)`` of the skin at the last of ``times_s`` (the frame times since the
        capture's start, in order: the tremor is drawn per frame), relative to its pose at time 0."""
        from ..synthetic.motion import motion_track, relative_motion

        return relative_motion(motion_track([0.0, *times_s], self.motion), 0)[-1]

    def moving(self, indices, pose, polariser: str = "none") -> np.ndarray:
        """(K, 4, H, W) radiance of LEDs ``indices`` (the others 0) on the surface moved to ``pose``."""
        from ..synthetic.motion import move_surface

        big, _ = self._surface()
        m, s = int(self.margin_px), self.settings
        moved = move_surface(big, pose, pixel_size_mm=s.pixel_size_mm)
        idx = sorted(set(int(i) for i in indices))
        out = np.zeros((len(self.light_dirs), len(CHANNELS), *s.shape), np.float32)
        if idx:
            leds = None if self.leds is None else tuple(self.leds[i] for i in idx)
            images = _render(moved, s, self.light_dirs[idx], leds, polariser)[:, m:-m, m:-m]
            out[idx] = np.moveaxis(images, 3, 1)
        return out
