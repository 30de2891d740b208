"""Cameras (issue 5 §2): the interface and registry, OpenCV (error path, a video file, a fake capture), replay
from disk, and the simulated rig alone and driven by the LED controller over a SimulatorServer."""

import os
import time
import warnings

import cv2
import numpy as np
import pytest

from napari_skinps.io import native as io
from napari_skinps.reconstruction import pipeline
from napari_skinps.acquisition import Acquisition
from napari_skinps.hardware.camera import (
    CAMERA_BACKENDS,
    Camera,
    CameraError,
    CameraInfo,
    CameraTimeout,
    OpenCVCamera,
    ReplayCamera,
    ReplayExhausted,
    create_camera,
    open_camera,
    register_backend,
)
from napari_skinps.hardware.camera_sim import SimulatedCamera
from napari_skinps.hardware.led_controller import LedController
from napari_skinps.hardware.sim_server import SimulatorServer
from napari_skinps.hardware.simulator import DeviceSimulator
from napari_skinps.synthetic.rendering import SkinSampleSettings, light_ring, render_height_field, skin_surface_for

TRANSPORT = "pty" if os.name == "posix" else "socket"
FAST = {"timeout_s": 0.2, "retries": 2, "reconnect_timeout_s": 1.0, "open_timeout_s": 1.0}
SMALL = SkinSampleSettings(shape=(128, 128))
#: Lambertian skin with cast shadows only: what PS models, so reconstruction errors come from the camera path.
LAMBERT = SkinSampleSettings(shape=(128, 128), interreflection=False, subsurface=False, specular=False)
RGB = ("red", "green", "blue")


# -- interface and registry ---------------------------------------------------------------------------------
class _Counter(Camera):
    backend = "counter"

    def _open(self):
        return CameraInfo(self.backend, "counter", "0001", (2, 3), 1, "uint16", 12, "counter")

    def _grab(self, colour):
        return np.full((2, 3), self._sequence, np.uint16), time.monotonic(), self._exposure_us, colour, {}


def test_registry_lists_backends_and_rejects_unknown_names():
    assert {"opencv", "replay", "simulated"} <= set(CAMERA_BACKENDS)
    with pytest.raises(ValueError, match=r"one of \[.*'opencv'.*'replay'.*'simulated'.*\]; got 'vimba'"):
        create_camera("vimba")
    with pytest.raises(ValueError, match="already registered"):
        register_backend("opencv", _Counter)
    sim = create_camera("simulated", bit_depth=10)
    assert isinstance(sim, SimulatedCamera) and not sim.is_open and sim.bit_depth == 10


def test_a_registered_backend_works_through_the_interface(monkeypatch):
    monkeypatch.setitem(CAMERA_BACKENDS, "counter", _Counter)
    cam = create_camera("counter", exposure_us=500)
    with pytest.raises(CameraError, match="not open"):
        cam.grab()
    with pytest.raises(CameraError, match="not open"):
        cam.info
    with cam:
        assert cam.is_open and cam.info.saturation_level == 4095 and cam.info.shape == (2, 3)
        first = cam.grab()
        second = cam.grab(exposure_us=750, colour="G")
        assert (first.sequence, first.exposure_us, first.colour) == (0, 500.0, None)
        assert (second.sequence, second.exposure_us, second.colour) == (1, 750.0, "green")
        assert cam.exposure_us == 750.0 and second.timestamp_s >= first.timestamp_s
        assert second.image.tolist() == [[1, 1, 1]] * 2 and not second.image.flags.writeable
        for bad in (0, -5, float("nan"), "fast", True):
            with pytest.raises(ValueError, match="exposure_us"):
                cam.exposure_us = bad
        with pytest.raises(ValueError, match="colour"):
            cam.grab(colour="purple")
    assert not cam.is_open
    cam.close()  # idempotent


# -- OpenCV --------------------------------------------------------------------------------------------------
def test_opencv_missing_device_is_a_clear_error():
    with pytest.raises(CameraError, match=r"OpenCV camera 97\b.*no such camera") as err:
        open_camera("opencv", device=97, api=cv2.CAP_V4L2 if os.name == "posix" else None)
    assert "97" in err.value.device
    with pytest.raises(CameraError, match="nope.avi"):
        OpenCVCamera("/nonexistent/nope.avi").open()


def test_opencv_video_name_that_is_not_utf8_is_refused_not_a_crash(tmp_path):
    path = tmp_path / os.fsdecode(b"\xffv.avi")  # cv2.VideoCapture crashes (signal 11) on this name
    path.write_bytes(b"x")
    with pytest.raises(CameraError, match="not valid UTF-8; rename it"):
        OpenCVCamera(str(path)).open()


def test_opencv_reads_a_video_file_and_warns_that_exposure_is_not_settable(tmp_path):
    path = str(tmp_path / "clip.avi")
    writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 10, (32, 24))
    assert writer.isOpened()
    for i in range(3):
        frame = np.zeros((24, 32, 3), np.uint8)
        frame[..., 2] = 60 * (i + 1)  # red in BGR
        writer.write(frame)
    writer.release()
    with pytest.warns(RuntimeWarning, match="CAP_PROP_EXPOSURE"):
        cam = OpenCVCamera(path).open()
    with cam:
        assert (cam.info.shape, cam.info.channels, cam.info.dtype, cam.info.bit_depth) == ((24, 32), 3, "uint8", 8)
        frame = cam.grab()  # the second frame of the file (the first was read by open to learn the shape)
        assert frame.image.shape == (24, 32, 3) and frame.meta == {"exposure_applied": False}
        assert abs(frame.image[..., 0].mean() - 120) < 8 and frame.image[..., 1:].max() < 20  # BGR → RGB
        assert abs(cam.grab(colour="red").image.mean() - 180) < 8
        with pytest.raises(CameraError, match="no frame"):
            cam.grab()


class _FakeCapture:
    def __init__(self, backend="V4L2"):
        self.backend, self.props, self.released = backend, {}, False

    def isOpened(self):
        return True

    def getBackendName(self):
        return self.backend

    def set(self, prop, value):
        self.props[prop] = value
        return True

    def read(self):
        bgr = np.zeros((4, 5, 3), np.uint8)
        bgr[..., 0], bgr[..., 1], bgr[..., 2] = 10, 20, 30
        return True, bgr

    def release(self):
        self.released = True


@pytest.mark.parametrize(("backend", "expected"), [("V4L2", 25.0), ("DSHOW", -9.0)])
def test_opencv_exposure_units_per_backend(backend, expected):
    fake = _FakeCapture(backend)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cam = OpenCVCamera(0, exposure_us=2500, capture_factory=lambda dev, api: fake).open()
    assert fake.props[cv2.CAP_PROP_EXPOSURE] == expected  # 2500 µs = 25 × 100 µs = 2^-8.6 s
    frame = cam.grab(colour="blue")
    assert frame.image.shape == (4, 5) and frame.image.max() == 10 and frame.meta["exposure_applied"]
    assert cam.grab().image[0, 0].tolist() == [30, 20, 10]
    cam.exposure_us = 10_000
    assert fake.props[cv2.CAP_PROP_EXPOSURE] == (100.0 if backend == "V4L2" else -7.0)
    cam.close()
    assert fake.released


# -- replay --------------------------------------------------------------------------------------------------
def test_replay_returns_the_stored_frames_exactly_then_errors():
    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 4096, (6, 7), dtype=np.uint16) for _ in range(3)]
    with open_camera("replay", source=frames, colours=["red", "green", "blue"]) as cam:
        assert (cam.info.shape, cam.info.dtype, cam.n_frames) == ((6, 7), "uint16", 3)
        got = [cam.grab(colour=c) for c in RGB]
        for f, a, c in zip(got, frames, RGB):
            np.testing.assert_array_equal(f.image, a)
            assert f.colour == c and f.image.dtype == np.uint16
        with pytest.raises(ReplayExhausted, match="all 3 frames"):
            cam.grab()
        cam.rewind()
        with pytest.raises(CameraError, match="frame 0 was taken in red, not blue"):
            cam.grab(colour="blue")
    with open_camera("replay", source=frames, bit_depth=12) as cam:
        assert cam.info.bit_depth == 12 and cam.info.saturation_level == 4095
    with open_camera("replay", source=frames, loop=True) as cam:
        assert [cam.grab().meta["source_index"] for _ in range(5)] == [0, 1, 2, 0, 1]


def test_replay_of_an_image_folder_in_natural_order(tmp_path):
    frames = [np.full((5, 4), 1000 * i + 7, np.uint16) for i in range(11)]
    for i, a in enumerate(frames):
        cv2.imwrite(str(tmp_path / f"img_{i}.png"), a)  # img_10 sorts after img_9
    cv2.imwrite(str(tmp_path / "mask.png"), np.full((5, 4), 255, np.uint8))
    with ReplayCamera(tmp_path) as cam:
        assert cam.n_frames == 11 and cam.info.dtype == "uint16"
        for a in frames:
            np.testing.assert_array_equal(cam.grab().image, a)
        with pytest.raises(ReplayExhausted):
            cam.grab()
    (tmp_path / "empty").mkdir()
    with pytest.raises(CameraError, match="no frames"):
        open_camera("replay", source=tmp_path / "empty")
    with pytest.raises(CameraError, match="not an image folder"):
        open_camera("replay", source=tmp_path / "missing")


def test_replay_of_an_acquisition_light_by_light_channel_by_channel(tmp_path):
    acq = render_height_field(skin_surface_for(SkinSampleSettings(shape=(16, 20))).height_mm, pixel_size_mm=0.065,
                              light_dirs=light_ring(4, 40), channels=RGB, exposure={"red": 0.3, "green": 0.4,
                                                                                    "blue": 0.5})
    path = io.write_acquisition(acq, tmp_path / "cap")
    with open_camera("replay", source=path) as cam:
        assert cam.n_frames == 12 and cam.info.shape == (16, 20)
        for k in range(4):
            for c, colour in enumerate(RGB):
                frame = cam.grab(colour=colour)
                np.testing.assert_array_equal(frame.image, acq.images[k, ..., c])
                assert frame.colour == colour
                assert frame.exposure_us == pytest.approx(acq.exposure_times_s[colour] * 1e6)
        with pytest.raises(ReplayExhausted):
            cam.grab()


# -- simulated rig -------------------------------------------------------------------------------------------
def test_simulated_noise_free_image_equals_the_renderer():
    surf = skin_surface_for(SMALL)
    exposure_us, full_us = 3000, 10_000
    ref = render_height_field(surf.height_mm, pixel_size_mm=SMALL.pixel_size_mm, light_dirs=light_ring(4, 40),
                              channels=RGB, noise=False, bit_depth=8, exposure=exposure_us / full_us)
    with SimulatedCamera(SMALL, noise=False, bit_depth=8, full_scale_exposure_us=full_us) as cam:
        assert (cam.info.backend, cam.info.shape, cam.info.dtype, cam.info.bit_depth) == \
            ("simulated", (128, 128), "uint8", 8)
        for k, colour in [(0, "red"), (2, "green"), (3, "blue")]:
            cam.lit = {(k, colour)}
            frame = cam.grab(exposure_us, colour=colour)
            np.testing.assert_array_equal(frame.image, ref.images[k, ..., RGB.index(colour)])
            assert frame.meta["leds"] == ((k, colour),) and frame.exposure_us == exposure_us
        np.testing.assert_array_equal(cam.ground_truth.normals, ref.ground_truth.normals)
        cam.lit = set()
        assert cam.grab().image.max() == 0  # dark frame without noise


def test_simulated_exposure_is_linear_and_saturates_at_the_bit_depth():
    with SimulatedCamera(SMALL, bit_depth=12, full_scale_exposure_us=10_000, seed=3) as cam:
        cam.lit = {(1, "green")}
        short, long_ = cam.grab(1500).image, cam.grab(3000).image
        assert long_.max() < 4095
        ratio = long_.mean() / short.mean()
        assert ratio == pytest.approx(2.0, abs=0.005), ratio  # shot noise on the mean of 16 k pixels: ~1e-4
        assert np.std(long_.astype(float) - 2 * short) > 5  # the frames do carry noise
        cam.lit = set()
        dark = cam.grab(3000).image
        assert dark.mean() < 1.0  # read noise of 10 e- is 2 counts of 4.9 e-/count, clipped at zero
    for bits, dtype in [(8, np.uint8), (10, np.uint16), (12, np.uint16), (16, np.uint16)]:
        with SimulatedCamera(SMALL, bit_depth=bits) as cam:
            cam.lit = {(0, "red")}
            image = cam.grab(2_000_000).image
            top = 2 ** bits - 1
            assert image.dtype == dtype and image.max() == top and cam.info.saturation_level == top
            assert (image == top).mean() > 0.9  # all but the cast shadows


def test_simulated_grab_is_deterministic():
    # how long a grab takes: benchmarks/bench_simulator.py, not a test
    with SimulatedCamera(SMALL, seed=5) as cam:
        cam.lit = {(0, "red")}
        for _ in range(30):
            cam.grab(3000)
        first = cam.grab(3000).image
    with SimulatedCamera(SMALL, seed=5) as again:
        again.lit = {(0, "red")}
        for _ in range(30):
            again.grab(3000)
        np.testing.assert_array_equal(again.grab(3000).image, first)


def test_simulated_camera_follows_the_device_and_restores_its_callback():
    seen = []
    device = DeviceSimulator(time_scale=0, on_trigger=seen.append)
    with pytest.raises(ValueError, match="trigger_mode"):
        SimulatedCamera(SMALL, trigger_mode="hardware")
    with SimulatedCamera(SMALL, device=device, timeout_s=0.05) as cam:
        with pytest.raises(CameraTimeout, match="no trigger"):
            cam.grab()
        device.handle_line(b"")  # nothing executed
        assert cam.pending == 0
    assert device.on_trigger == seen.append  # detached on close
    with SimulatedCamera(SMALL, device=device, trigger_mode="free", noise=False) as cam:
        device.leds = {(3, "blue")}
        frame = cam.grab(4000, colour="blue")
        np.testing.assert_array_equal(frame.image, cam.expose({(3, "blue")}, 4000))
        with pytest.raises(CameraError, match="red frame was asked for"):
            cam.grab(colour="red")


def _capture(server, cam, exposures_us):
    """4 lights × R, G, B: set LED, set exposure, trigger, grab (what the capture sequence will do)."""
    frames = []
    with LedController.open(server.url, **FAST) as ctl:
        for index in range(4):
            for colour in RGB:
                ctl.set_led(index, colour, True)
                ctl.set_exposure(colour, exposures_us[colour])
                result = ctl.trigger()
                frames.append(cam.grab(colour=colour))
                assert frames[-1].meta["trigger"] == result.count
                ctl.set_led(index, colour, False)
    return frames


def _acquisition(cam, frames, exposures_us):
    images = np.stack([f.image for f in frames]).reshape(4, 3, *cam.info.shape).transpose(0, 2, 3, 1)
    return Acquisition(images=images, channels=RGB, light_dirs=light_ring(4, 40),
                       exposure_times_s={c: exposures_us[c] * 1e-6 for c in RGB},
                       pixel_size_mm=cam.pixel_size_mm, ground_truth=cam.ground_truth,
                       saturation_level=cam.info.saturation_level)


#: About half of full scale per colour with full_scale_exposure_us=4000 (skin albedo 0.55, 0.38, 0.30).
EXPOSURES_US = {"red": 6000, "green": 8000, "blue": 10_000}


@pytest.mark.parametrize(("settings", "bound", "added"),
                         [(LAMBERT, {"red": 1.0, "green": 1.0, "blue": 1.0}, 0.7),
                          (SMALL, {"red": 4.0, "green": 3.2, "blue": 2.5}, 0.2)],   # 3.72/2.92/2.21° (issue 13)
                         ids=["lambert+shadows", "all-effects"])
def test_controller_driven_capture_reconstructs(settings, bound, added):
    """12 frames over a SimulatorServer → Acquisition → reconstruct(dct) → mean angular error per channel.

    Measured (12-bit, noise on): Lambertian with cast shadows 0.52 / 0.55 / 0.55° (R/G/B); every effect of the
    renderer (interreflection, subsurface, specular) 3.36 / 2.46 / 1.86°, as the noise-free renderer's own images
    give (3.30 / 2.37 / 1.74°): the red excess is the subsurface spread PS does not model, not the camera.
    ``added`` bounds what the camera path (noise, 12-bit quantisation) adds to the noise-free render's error
    (which is ~0° for the Lambertian scene).
    """
    device = DeviceSimulator(time_scale=0)
    with SimulatorServer(device, transport=TRANSPORT) as server:
        with SimulatedCamera(settings, device=server, bit_depth=12, full_scale_exposure_us=4000) as cam:
            frames = _capture(server, cam, EXPOSURES_US)
            assert cam.pending == 0
            acq = _acquisition(cam, frames, EXPOSURES_US)
    assert server.errors == []
    assert [f.meta["leds"] for f in frames] == [((i, c),) for i in range(4) for c in RGB]
    assert [f.exposure_us for f in frames] == [EXPOSURES_US[c] for _ in range(4) for c in RGB]
    assert acq.images.max() < 4095  # below saturation
    errors = pipeline.evaluate(pipeline.reconstruct(acq, integrator="dct"))
    measured = {c: errors[c]["mean_angular_error_deg"] for c in RGB}
    print("mean angular error, deg:", {c: round(v, 3) for c, v in measured.items()})
    assert all(measured[c] < bound[c] for c in RGB), measured
    # the renderer's own noise-free float images of the same scene: what the camera path adds
    ref = render_height_field(acq.ground_truth.height_mm, pixel_size_mm=settings.pixel_size_mm,
                              light_dirs=light_ring(4, 40), channels=RGB, shadows=settings.shadows,
                              interreflection=settings.interreflection, subsurface=settings.subsurface,
                              specular=settings.specular, noise=False, bit_depth=None)
    ref_errors = pipeline.evaluate(pipeline.reconstruct(ref, integrator="dct"))
    for c in RGB:
        assert measured[c] - ref_errors[c]["mean_angular_error_deg"] < added, (c, measured, ref_errors)
