"""The simulated rig's camera: the synthetic skin of :mod:`napari_skinps.synthetic.rendering` under the lit LED die.

Public objects
--------------
SimulatedCamera   ``"simulated"`` camera backend; attaches to a :class:`~.simulator.DeviceSimulator` (or the
                  :class:`~.sim_server.SimulatorServer` serving it) so that the LED commands sent through
                  :class:`~.led_controller.LedController` decide what it sees

DEFAULT_SIM_CROSSTALK  the RGB sensor's channel × LED-colour mixing (a Bayer sensor under the rig's 625 / 523 /
                  462 nm dies)

Image formation (monochrome sensor, one frame)::

    L        = Σ_(i, c) lit  s_i · d_ic · R[i, c]      noise-free radiance of die colour c of LED i (render cache),
                                                       d_ic its drive in this exposure (``MULTI``; 1 otherwise)
    f        = L · t / t_full                           fraction of full scale; t exposure, t_full full-scale time
    e        = Poisson(f · FW) + N(0, σ_read)           electrons (normal approximation above 1000 e⁻)
    counts   = clip(rint(e / FW · (2^b − 1)), 0, 2^b − 1)

``R`` is rendered once per surface (all lights × red, green, blue, white, every effect of the settings, no noise,
float) by :func:`~napari_skinps.synthetic.rendering.render_height_field` and cached, so a grab is a few vectorised array
operations (≈ 1 ms at 128 × 128). With noise off, the image under LED ``k`` in colour ``c`` equals the
renderer's ``bit_depth`` image of light ``k``, channel ``c`` at ``exposure = t / t_full`` exactly.

An RGB sensor (``sensor="rgb"``) has three filtered channels, each of which sees several die colours: channel
``c`` records ``L_c = Σ_(i, j) lit s_i · d_ij · X[c, j] · R[i, j]`` with the crosstalk matrix ``X`` (a
:class:`~napari_skinps.calibration.exposure.Crosstalk`, diagonal 1, so one die alone gives the monochrome image
in its own channel); noise is drawn per channel. ``grab(colour=c)`` returns plane c.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import replace as _dc_replace

import numpy as np

from ..acquisition import CHANNELS, POLARISER_STATES, GroundTruth
from ..calibration.exposure import Crosstalk
from ..synthetic.rendering import RENDERER, NoiseParams, SkinSampleSettings, light_ring
from .camera_base import (DEFAULT_EXPOSURE_US, Camera, CameraError, CameraInfo, CameraSettingError, CameraTimeout,
                          _dtype_for)
from .sim_scene import SimScene
from .simulator import DeviceSimulator, TriggerRecord
from .timing import FrameTiming, frame_model

__all__ = ["DEFAULT_SIM_CROSSTALK", "DEFAULT_SIM_SETTINGS", "SimulatedCamera"]

#: A small skin patch (128 × 128 px, 65 µm pixels) so that rendering the cache takes ~0.2 s.
DEFAULT_SIM_SETTINGS = SkinSampleSettings(shape=(128, 128))
_RGB = CHANNELS[:3]
#: Camera channel (rows R, G, B) × LED colour (columns) response relative to the colour's own channel: a Bayer
#: sensor's dyes under narrow-band dies at 625 / 523 / 462 nm (green light leaks most, into blue and red; cf. the
#: spectral sensitivities of machine-vision colour sensors); condition number ≈ 1.6.
DEFAULT_SIM_CROSSTALK = Crosstalk(np.array([[1.00, 0.10, 0.03], [0.08, 1.00, 0.25], [0.02, 0.30, 1.00]]), _RGB,
                                  float(np.linalg.cond([[1.00, 0.10, 0.03], [0.08, 1.00, 0.25], [0.02, 0.30, 1.00]])))


class SimulatedCamera(Camera):
    """A monochrome camera looking at synthetic skin lit by the simulated LED controller.

    Parameters
    ----------
    settings : SkinSampleSettings, optional
        Surface, pixel size, albedo, light ring and rendering effects (its ``noise``, ``bit_depth`` and
        ``exposure`` fields are not used: the camera has its own). Default :data:`DEFAULT_SIM_SETTINGS`.
    device : DeviceSimulator or SimulatorServer, optional
        Controller whose lit dies and triggers the camera follows (attached while the camera is open, through
        ``on_trigger``, chaining any callback already there). Without one, set :attr:`lit` yourself. When the
        device has a motorised analyser (``DeviceSimulator(analyser=True)``) each frame shows the analyser state
        the device had at its trigger (``POL`` commands); otherwise the camera's own :meth:`set_polariser`.
    trigger_mode : {"hardware", "free"}, optional
        ``"hardware"`` (default with a device): each ``TRIGGER`` the device executes makes one frame; ``grab``
        returns them in order, with the trigger's exposure time and start time, and waits up to ``timeout_s``
        for one (else :class:`CameraTimeout`). ``"free"`` (the only mode without a device): ``grab`` exposes
        now with :attr:`exposure_us` under the dies lit now.
    bit_depth : int, optional
        1 … 16 bits (uint8 up to 8, else uint16); default the settings' ``bit_depth`` or 12 if it is None.
    full_scale_exposure_us : float
        Exposure at which radiance 1 (a white Lambertian surface facing the light) reaches full scale.
    noise : bool or NoiseParams
        Shot and read noise (``True``: the settings' NoiseParams, or the default one).
    light_dirs : (K, 3) array_like, optional
        Direction of each LED index (default ``light_ring(n_lights, slant_deg, azimuth0_deg)`` of the settings,
        i.e. ``light_ring(4, 40°)``).
    light_intensities : (K,) array_like, optional
        Relative intensity of each LED (default 1).
    seed : int
        Noise seed; the noise sequence restarts at each :meth:`open`.
    timeout_s : float
        How long a hardware-triggered ``grab`` waits for a trigger.
    sensor : {"mono", "rgb"}
        Monochrome (default; each frame one die colour) or RGB with channel crosstalk (``crosstalk``): what a
        multiplexed capture needs.
    crosstalk : Crosstalk, optional
        The RGB sensor's channel × LED-colour mixing (default :data:`DEFAULT_SIM_CROSSTALK`).
    leds : sequence of LED, optional
        Near point LEDs (mm, :class:`~napari_skinps.reconstruction.near_light.LED`), one per LED index, instead of
        far lights (:mod:`.sim_scene`); ``light_dirs`` then defaults to the directions from the patch centre.
    motion : MotionModel, optional
        The skin moves (:class:`~napari_skinps.synthetic.motion.MotionModel`): each frame is rendered in the
        pose at its time on the camera's clock, which runs the rig's frame-time model (:mod:`.timing`,
        ``timing``) from :meth:`reset_clock` (at :meth:`open`; :meth:`Rig.capture <.rig.Rig.capture>` calls it).
        ``margin_px``: border rendered around the image for it.
    """

    backend = "simulated"

    def __init__(self, settings: SkinSampleSettings | None = None, *, device=None, trigger_mode: str | None = None,
                 bit_depth: int | None = None, full_scale_exposure_us: float = 10_000.0,
                 noise: bool | NoiseParams = True, light_dirs=None, light_intensities=None, seed: int = 0,
                 timeout_s: float = 1.0, exposure_us: float = DEFAULT_EXPOSURE_US, sensor: str = "mono",
                 crosstalk: Crosstalk | None = None, leds=None, motion=None, margin_px: int = 16,
                 timing: FrameTiming | None = None):
        super().__init__(exposure_us=exposure_us)
        self.settings = DEFAULT_SIM_SETTINGS if settings is None else settings
        s = self.settings
        self.device: DeviceSimulator | None = getattr(device, "device", device)
        if self.device is not None and not hasattr(self.device, "on_trigger"):
            raise CameraSettingError(f"device must be a DeviceSimulator or a SimulatorServer; "
                                     f"got {type(device).__name__}")
        mode = trigger_mode or ("hardware" if self.device is not None else "free")
        if mode not in ("hardware", "free") or (mode == "hardware" and self.device is None):
            raise CameraSettingError(f"trigger_mode must be 'hardware' (needs a device) or 'free'; "
                                     f"got {trigger_mode!r} with device={device!r}")
        self.trigger_mode = mode
        bits = bit_depth if bit_depth is not None else (s.bit_depth if s.bit_depth is not None else 12)
        if isinstance(bits, bool) or not isinstance(bits, (int, np.integer)) or not 1 <= bits <= 16:
            raise CameraSettingError(f"bit_depth must be an integer in 1 … 16; got {bits!r}")
        self.bit_depth = int(bits)
        if not np.isfinite(full_scale_exposure_us) or full_scale_exposure_us <= 0:
            raise CameraSettingError(f"full_scale_exposure_us must be > 0; got {full_scale_exposure_us!r}")
        self.full_scale_exposure_us = float(full_scale_exposure_us)
        if noise is True:
            noise = s.noise if isinstance(s.noise, NoiseParams) else NoiseParams()
        if noise is not False and not isinstance(noise, NoiseParams):
            raise CameraSettingError(f"noise must be a bool or NoiseParams; got {type(noise).__name__}")
        self.noise: NoiseParams | None = noise or None
        if light_dirs is None and leds is not None:
            light_dirs = [led.position_mm for led in leds]
        dirs = light_ring(s.n_lights, s.slant_deg, s.azimuth0_deg) if light_dirs is None else light_dirs
        dirs = np.atleast_2d(np.asarray(dirs, dtype=np.float64))
        if dirs.ndim != 2 or dirs.shape[1] != 3 or np.any(np.linalg.norm(dirs, axis=1) < 1e-12):
            raise CameraSettingError(f"light_dirs must be (K, 3) non-zero vectors; got shape {dirs.shape}")
        self.light_dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
        k = len(self.light_dirs)
        li = np.ones(k) if light_intensities is None else np.asarray(light_intensities, dtype=np.float64)
        if li.shape != (k,) or not np.all(np.isfinite(li)) or np.any(li < 0):
            raise CameraSettingError(f"light_intensities must be ({k},) finite values >= 0; got {light_intensities!r}")
        self.light_intensities = li.astype(np.float32)
        self.seed, self.timeout_s = int(seed), float(timeout_s)
        if sensor not in ("mono", "rgb"):
            raise CameraSettingError(f"sensor must be 'mono' or 'rgb'; got {sensor!r}")
        self.sensor = sensor
        #: The RGB sensor's mixing (None for a monochrome one); what a multiplexed capture records to unmix with.
        self.crosstalk = None if sensor == "mono" else (crosstalk or DEFAULT_SIM_CROSSTALK)
        if self.crosstalk is not None and (self.crosstalk.channels != _RGB or self.crosstalk.matrix.shape != (3, 3)):
            raise CameraSettingError(f"crosstalk must be a 3 × 3 Crosstalk for {_RGB}; got {self.crosstalk!r}")
        self.crosstalk_source = "simulated camera"
        self.scene = SimScene(self.settings, self.light_dirs, None if leds is None else tuple(leds), motion,
                              int(margin_px))
        self.timing = timing or FrameTiming()
        self.reset_clock()  # the rig's modelled time since then (the motion's clock)
        #: Pose of the moving skin in the last exposure (None when it keeps still).
        self.last_pose: np.ndarray | None = None
        #: Dies lit when there is no device (``{(index, colour)}``), e.g. ``cam.lit = {(0, "red")}``.
        self.lit: set[tuple[int, str]] = set()
        self.overruns = 0
        self._pending: collections.deque[TriggerRecord] = collections.deque(maxlen=256)
        self._cond = threading.Condition()
        self._previous_callback = None
        self._radiance: np.ndarray | None = None
        self._rendered = "none"  # polariser state of _radiance
        self._truth: GroundTruth | None = None
        self._polariser = "none"
        self._rng = np.random.default_rng(self.seed)

    # -- the scene -----------------------------------------------------------------------------------------
    def _ensure_rendered(self, polariser: str | None = None) -> None:
        state = self.polariser if polariser is None else polariser
        if self._radiance is None or state != self._rendered:  # renders are cached per state: switching is cheap
            self._radiance, self._truth = self.scene.static(state)
            self._rendered = state

    @property
    def _motorised(self) -> bool:
        return self.device is not None and getattr(self.device, "analyser", False)

    @property
    def polariser(self) -> str:
        """Analyser state in front of the lens: ``"none"`` (no polarisers), ``"parallel"`` or ``"crossed"``; the
        device's when it has a motorised analyser."""
        return self.device.analyser_state if self._motorised else self._polariser

    def set_polariser(self, state: str) -> None:
        """Turn the (simulated) analyser by hand; later frames show what that state passes. With a motorised
        analyser on the device this turns the device's analyser (``"none"``: the polarisers taken off)."""
        if state not in POLARISER_STATES:
            raise CameraSettingError(f"polariser state must be one of {', '.join(POLARISER_STATES)}; got {state!r}")
        if self._motorised:
            self.device.turn_analyser_by_hand(state)
        self._polariser = state

    def radiance(self, index: int, colour: str) -> np.ndarray:
        """(H, W) float32 noise-free radiance under die ``colour`` of LED ``index`` (intensity 1)."""
        self._ensure_rendered()
        return self._radiance[self._index(index), CHANNELS.index(colour)]

    @property
    def ground_truth(self) -> GroundTruth:
        """Normals and height (mm) of the rendered surface."""
        self._ensure_rendered()
        return self._truth

    @property
    def pixel_size_mm(self) -> float:
        return float(self.settings.pixel_size_mm)

    def _index(self, index: int) -> int:
        if not 0 <= int(index) < len(self.light_dirs):
            raise CameraError(f"{self._device_name()}: LED {index} is lit but the rig model has LEDs "
                              f"0 … {len(self.light_dirs) - 1} (light_dirs)", device=self._device_name())
        return int(index)

    # -- device attachment ---------------------------------------------------------------------------------
    def reset_clock(self) -> None:
        """Start the modelled clock (the motion's time) at 0: the next trigger is the capture's first frame."""
        self._clock_s = 0.0
        self._frame_times: list[float] = []  # modelled times of the frames exposed since (the motion's tremor index)

    def _tick(self, exposure_us: float, dies=None) -> float:
        """Advance the modelled clock by one frame; returns the middle of its exposure (s)."""
        lead, frame_s = frame_model(exposure_us, dies, self.timing)
        t_mid = self._clock_s + lead + exposure_us * 0.5e-6
        self._clock_s += frame_s
        return t_mid

    def _on_trigger(self, record: TriggerRecord) -> None:
        t_mid = self._tick(record.exposure_us, dict(record.drive) or None)
        with self._cond:
            if len(self._pending) == self._pending.maxlen:
                self.overruns += 1
            self._pending.append((record, t_mid))
            self._cond.notify_all()
        if self._previous_callback is not None:
            self._previous_callback(record)

    def flush(self) -> int:
        """Drop triggers not yet grabbed; returns how many."""
        with self._cond:
            n = len(self._pending)
            self._pending.clear()
            return n

    @property
    def pending(self) -> int:
        """Triggers executed by the device and not yet grabbed."""
        return len(self._pending)

    # -- Camera --------------------------------------------------------------------------------------------
    def _device_name(self) -> str:
        return "simulated camera" + (" on the simulated LED controller" if self.device is not None else "")

    def _open(self) -> CameraInfo:
        self._ensure_rendered()
        self._rng = np.random.default_rng(self.seed)
        self.reset_clock()
        if self.device is not None and self.device.on_trigger != self._on_trigger:
            self._previous_callback = self.device.on_trigger
            self.device.on_trigger = self._on_trigger
        s = self.settings
        return CameraInfo(self.backend, f"simulated skin rig ({RENDERER}{', RGB' * (self.sensor == 'rgb')})",
                          f"SIM-{s.seed}-{self.seed}", tuple(int(n) for n in self._radiance.shape[2:]),
                          1 if self.sensor == "mono" else 3, str(_dtype_for(self.bit_depth)),
                          self.bit_depth, self._device_name())

    def _close(self) -> None:
        if self.device is not None and self.device.on_trigger == self._on_trigger:
            self.device.on_trigger = self._previous_callback
        self._previous_callback = None
        self.flush()

    def _next_exposure(self) -> tuple[frozenset, float, float, int | None, str, dict, float]:
        """(lit dies, exposure µs, start time, trigger count, polariser state, drive of each die, modelled time s)
        of the next frame."""
        if self.trigger_mode == "hardware":
            with self._cond:
                if not self._cond.wait_for(lambda: self._pending, timeout=self.timeout_s):
                    raise CameraTimeout(f"{self._device_name()}: no trigger within {self.timeout_s:g} s (send "
                                        "TRIGGER to the controller before grabbing, or use trigger_mode='free')",
                                        device=self._device_name())
                rec, t_mid = self._pending.popleft()
            state = rec.polariser if self._motorised else self._polariser  # as it was at the trigger
            return rec.leds, float(rec.exposure_us), rec.t_start_s, rec.count, state, \
                {d: rec.drive_of(d) for d in rec.leds}, t_mid
        leds = self.device.lit if self.device is not None else frozenset(self.lit)
        return (frozenset(leds), self._exposure_us, time.monotonic(), None, self.polariser, {},
                self._tick(self._exposure_us))

    def _grab(self, colour):
        leds, exposure_us, t0, count, polariser, drive, t_model = self._next_exposure()
        name = self._device_name()
        colours = {c for _, c in leds}
        if colour is not None and leds and colours != {colour}:
            raise CameraError(f"{name}: a {colour} frame was asked for but the lit dies are "
                              f"{sorted(leds)}", device=name)
        t_render = time.perf_counter()
        image = self.expose(leds, exposure_us, polariser=polariser, drive=drive, t_s=t_model)
        pose = self.last_pose
        if self.sensor == "rgb" and colour == "white":  # the preview's white: the mean of the three planes
            image = np.rint(image.mean(axis=-1)).astype(image.dtype)
        elif self.sensor == "rgb":
            image = self._select(image, colour, name)
        render_s = time.perf_counter() - t_render  # image formation (the sensor's work), not sequencing
        return (image, t0, exposure_us, colour or (colours.pop() if len(colours) == 1 else None),
                {"leds": tuple(sorted(leds)), "trigger": count, "pending": len(self._pending),
                 "render_s": render_s, "polariser": polariser, "t_model_s": t_model,
                 **({} if pose is None else {"pose_dx_dy_rot": [float(v) for v in pose]})})

    def expose(self, leds, exposure_us: float, *, polariser: str | None = None, drive=None, t_s: float = 0.0):
        """The counts of one exposure of ``exposure_us`` under ``leds`` (``{(index, colour)}``), with noise,
        through the analyser state ``polariser`` (default: :attr:`polariser`); ``drive``: ``{die: 0 … 1}`` for
        dies not at full drive (``MULTI``). (H, W) for a monochrome sensor, (H, W, 3) for an RGB one. A moving
        scene renders the surface in its pose at ``t_s`` (modelled s since :meth:`reset_clock`), kept as
        :attr:`last_pose` ``(dx_px, dy_px, rotation_deg)``."""
        self._ensure_rendered(polariser)
        self.last_pose = None
        if self.scene.motion is not None:
            self._frame_times.append(float(t_s))
            self.last_pose = self.scene.pose(self._frame_times)
            source = self.scene.moving([i for i, _ in leds], self.last_pose, self._rendered)
            radiance = self.radiance_of(leds, drive, source)
        else:
            radiance = self.radiance_of(leds, drive)
        shape = radiance.shape
        frac = radiance * np.float32(exposure_us / self.full_scale_exposure_us)
        if self.noise is not None:
            fw = np.float32(self.noise.full_well_e)
            electrons = np.maximum(frac * fw, 0)
            noisy = electrons + np.sqrt(electrons) * self._rng.standard_normal(shape, dtype=np.float32)
            small = electrons < 1000
            if small.any():
                noisy[small] = self._rng.poisson(electrons[small].astype(np.float64))
            noisy += self._rng.standard_normal(shape, dtype=np.float32) * np.float32(self.noise.read_noise_e)
            frac = noisy / fw
        top = 2 ** self.bit_depth - 1
        return np.clip(np.rint(frac * top), 0, top).astype(_dtype_for(self.bit_depth))

    def radiance_of(self, leds, drive=None, source=None) -> np.ndarray:
        """Noise-free radiance the sensor integrates per unit exposure under ``leds`` at ``drive`` (see the
        module docstring): (H, W) monochrome, (H, W, 3) RGB (float32); ``source``: (K, 4, H, W) radiance per
        LED × die colour (default the still scene's)."""
        drive = drive or {}
        src = self._radiance if source is None else source
        dies = sorted(leds)
        weight = {d: self.light_intensities[self._index(d[0])] * drive.get(d, 1.0) for d in dies}
        if self.sensor == "mono" and len(dies) == 1 and weight[dies[0]] == 1:
            return src[dies[0][0], CHANNELS.index(dies[0][1])]
        shape = src.shape[2:]
        if self.sensor == "mono":
            radiance = np.zeros(shape, np.float32)
            for die in dies:
                radiance += np.float32(weight[die]) * src[die[0], CHANNELS.index(die[1])]
            return radiance
        X = self.crosstalk.matrix
        radiance = np.zeros((*shape, 3), np.float32)
        for index, colour in dies:  # white is broadband: every channel sees it fully
            mix = np.ones(3) if colour == "white" else X[:, _RGB.index(colour)]
            radiance += src[index, CHANNELS.index(colour)][..., None] \
                * (weight[(index, colour)] * mix).astype(np.float32)
        return radiance

    def with_settings(self, **changes) -> SimulatedCamera:
        """A closed copy of this camera with ``settings`` fields replaced (e.g. ``specular=False``)."""
        return SimulatedCamera(_dc_replace(self.settings, **changes), device=self.device,
                               trigger_mode=self.trigger_mode, bit_depth=self.bit_depth,
                               full_scale_exposure_us=self.full_scale_exposure_us,
                               noise=self.noise if self.noise is not None else False, light_dirs=self.light_dirs,
                               light_intensities=self.light_intensities, seed=self.seed, timeout_s=self.timeout_s,
                               exposure_us=self._exposure_us, sensor=self.sensor, crosstalk=self.crosstalk,
                               leds=self.scene.leds, motion=self.scene.motion, margin_px=self.scene.margin_px,
                               timing=self.timing)
