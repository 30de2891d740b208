"""Motion compensation against independent truths: analytic moved surfaces, renders of a moving wrinkled patch
(each frame rendered from its own moved height map, synthetic/motion.py — scipy warps, not the aligner's OpenCV),
the static DiLiGenT ball."""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest

from napari_skinps.cli.app import main
from napari_skinps.io import native as io
from napari_skinps.reconstruction import alignment
from napari_skinps.reconstruction.alignment import AlignmentError, align_acquisition, estimate_motion
from napari_skinps.reconstruction.pipeline import ReconstructionSettings, reconstruct
from napari_skinps.synthetic.motion import MotionModel, motion_track, move_surface, relative_motion, render_moving
from napari_skinps.synthetic.rendering import light_ring
from napari_skinps.synthetic.skin_surface import skin_height_field
from napari_skinps.validation.metrics import angular_error_deg
from napari_skinps.validation.wrinkle_depth import compare_wrinkle_depths

N, MARGIN, PS = 128, 12, 0.04  # 0.04 mm: the relief sampled well enough to be resampled (docs/motion.md)
#: frame poses (dx px, dy px, rotation °) relative to frame 0: up to 6 px and 1°
TRACK = np.array([[0.0, 0.0, 0.0], [4.0, -3.0, 0.6], [-2.5, 4.5, -1.0], [6.0, 0.0, 0.8]])
CHANNELS = ("red", "green", "blue")


def _frame_xy(shape):
    H, W = shape
    r, c = np.mgrid[0:H, 0:W].astype(float)
    return c - (W - 1) / 2, (H - 1) / 2 - r  # x right, y up, about the image centre


def _bump(shape, x0, y0, sigma=6.0):
    x, y = _frame_xy(shape)
    return np.exp(-((x - x0) ** 2 + (y - y0) ** 2) / (2 * sigma**2))


def _moved_point(p, row):
    a = np.deg2rad(row[2])
    return np.array([np.cos(a) * p[0] - np.sin(a) * p[1] + row[0], np.sin(a) * p[0] + np.cos(a) * p[1] + row[1]])


# ----------------------------------------------------------------------------------- the motion model
def test_move_surface_moves_an_analytic_bump_rigidly():
    shape, p = (70, 90), np.array([14.0, 6.0])
    for row in ((3.3, -2.1, 0.0), (0.0, 0.0, 25.0), (-4.2, 5.5, -12.0)):
        moved = move_surface(_bump(shape, *p), row, pixel_size_mm=PS)
        q = _moved_point(p, row)  # x right, y up, counter-clockwise
        assert np.abs(moved - _bump(shape, *q)).max() < 1e-3


def test_relative_motion_composes_poses():
    shape, p = (64, 64), np.array([-8.0, 10.0])
    track = np.array([[2.0, -1.0, 5.0], [-3.0, 4.0, -7.0]])
    rel = relative_motion(track, reference=0)
    assert rel[0] == pytest.approx([0, 0, 0], abs=1e-12)
    # where the bump is in frame 1 = the reference frame's bump moved by the relative motion
    in_ref, in_1 = _moved_point(p, track[0]), _moved_point(p, track[1])
    assert _moved_point(in_ref, rel[1]) == pytest.approx(in_1, abs=1e-9)
    a = move_surface(_bump(shape, *in_ref), rel[1])
    assert np.abs(a - _bump(shape, *in_1)).max() < 1e-3


def test_motion_track_amplitudes_and_seed():
    t = np.linspace(0, 0.6, 400)
    assert np.all(motion_track(t, MotionModel()) == 0)
    breathing = motion_track(t, MotionModel(breathing_px=2.0, breathing_hz=5.0))
    assert np.all(breathing[:, 0] == 0) and np.abs(breathing[:, 1]).max() == pytest.approx(2.0, abs=0.01)
    rot = motion_track(t, MotionModel(rotation_deg=1.0, rotation_hz=5.0))[:, 2]
    assert np.abs(rot).max() == pytest.approx(1.0, abs=0.01)
    drift = motion_track(t, MotionModel(drift_px_per_s=(5.0, -2.0)))
    assert drift[-1, :2] == pytest.approx([3.0, -1.2])
    speed = np.hypot(*motion_track([1.0], MotionModel(drift_px_per_s=4.0, seed=3))[0, :2])
    assert speed == pytest.approx(4.0)
    tremor = motion_track(np.zeros(4000), MotionModel(tremor_px=0.5, seed=1))
    assert tremor[:, :2].std(axis=0) == pytest.approx([0.5, 0.5], rel=0.06)
    a, b = (motion_track(t, MotionModel(tremor_px=1, seed=s)) for s in (1, 2))
    assert np.array_equal(a, motion_track(t, MotionModel(tremor_px=1, seed=1))) and not np.array_equal(a, b)


# ----------------------------------------------------------------------------------- a moving wrinkled patch
@pytest.fixture(scope="module")
def patch():
    surf = skin_height_field((N + 2 * MARGIN,) * 2, pixel_size_mm=PS, seed=2, n_wrinkles=2)
    kw = dict(pixel_size_mm=PS, light_dirs=light_ring(4, 40), margin_px=MARGIN, channels=CHANNELS)
    static = render_moving(surf.height_mm, np.zeros((4, 3)), **kw)
    moving = render_moving(surf.height_mm, TRACK, **kw)
    labels = surf.wrinkle_labels[MARGIN:-MARGIN, MARGIN:-MARGIN]
    assert labels.max() >= 1
    return static, moving, labels


def _errors(acq, mask, labels):
    """Per channel: mean angular error on ``mask`` and the mean absolute wrinkle-depth error (mm)."""
    rec = reconstruct(acq)
    gt = acq.ground_truth
    out = {}
    for ch in CHANNELS:
        ang = float(np.nanmean(angular_error_deg(rec[ch].normals, gt.normals, mask & rec[ch].mask)))
        depth = compare_wrinkle_depths(rec[ch].height, gt.height_mm, labels, pixel_size_mm=PS)
        out[ch] = (ang, depth.mean_abs_error_mm)
    return out


def test_estimated_motion_matches_the_rendered_motion(patch):
    _, moving, _ = patch
    motions = estimate_motion(alignment.registration_frames(moving))
    truth = relative_motion(TRACK)
    for m, t in zip(motions, truth):
        assert m.measured and m.quality > 0.2
        assert [m.dx_px, m.dy_px] == pytest.approx(t[:2], abs=0.15), m
        assert m.rotation_deg == pytest.approx(t[2], abs=0.05), m


def test_aligned_reconstruction_is_as_good_as_the_static_one(patch):
    static, moving, labels = patch
    aligned, result = align_acquisition(moving)
    mask = result.valid  # the pixels every aligned frame sees, for all three
    assert mask.mean() > 0.75
    still, fixed, raw = (_errors(a, mask, labels) for a in (static, aligned, moving))
    for ch in CHANNELS:
        assert fixed[ch][0] <= still[ch][0] + 0.2, (ch, still[ch], fixed[ch])
        assert fixed[ch][1] <= 1.1 * still[ch][1], (ch, still[ch], fixed[ch])
        assert raw[ch][0] > still[ch][0] + 2.0 and raw[ch][1] > 1.2 * still[ch][1]  # without alignment: worse


def test_rotated_lights_follow_the_rotated_surface(patch):
    _, moving, _ = patch
    aligned, result = align_acquisition(moving)
    for k, m in enumerate(result.motions):  # R(−θ) l: the azimuth turns back by θ, the slant stays
        az = np.degrees(np.arctan2(aligned.light_dirs[k, 1], aligned.light_dirs[k, 0]))
        az0 = np.degrees(np.arctan2(moving.light_dirs[k, 1], moving.light_dirs[k, 0]))
        assert (az - az0 + 180) % 360 - 180 == pytest.approx(-TRACK[k, 2], abs=0.05)
        assert aligned.light_dirs[k, 2] == pytest.approx(moving.light_dirs[k, 2])


def test_too_large_motion_is_refused_naming_the_frame(patch):
    static, _, _ = patch
    surf = skin_height_field((N + 2 * 24,) * 2, pixel_size_mm=PS, seed=2, n_wrinkles=2)
    kw = dict(pixel_size_mm=PS, light_dirs=light_ring(4, 40), margin_px=24, channels=("green",), noise=False)
    far = render_moving(surf.height_mm, [[0, 0, 0], [1, 0, 0], [17.0, 8.0, 0], [0, 1, 0]], **kw)
    with pytest.raises(AlignmentError, match=r"frame 2 moved too much.*\(\+1[67]\.\d, \+[78]\.\d\) px.*12\.8 px"):
        align_acquisition(far)
    turned = render_moving(surf.height_mm, [[0, 0, 0], [0, 0, 5.0], [0, 0, 0], [0, 0, 0]], **kw)
    with pytest.raises(AlignmentError, match=r"frame 1 moved too much.*rotation \+(4\.9\d|5\.0\d)°.*and 3°"):
        align_acquisition(turned)


def test_settings_default_and_report(patch):
    _, moving, _ = patch
    assert ReconstructionSettings().align is False
    assert reconstruct(moving, channels="green").parameters["alignment"] is None
    rec = reconstruct(moving, channels="green", align=True)
    frames = rec.parameters["alignment"]["frames"]
    assert [f["frame"] for f in frames] == [0, 1, 2, 3]
    assert [f["dx_px"] for f in frames] == pytest.approx(TRACK[:, 0], abs=0.15)


def test_cli_align_end_to_end(patch, tmp_path, capsys):
    static, moving, _ = patch
    path = io.write_acquisition(moving, tmp_path / "moving")
    out_static, out_raw, out_aligned = tmp_path / "static", tmp_path / "raw", tmp_path / "aligned"
    io.write_acquisition(static, tmp_path / "still")
    assert main(["reconstruct", str(tmp_path / "still.skinps.tif"), "-o", str(out_static), "-q", "--no-figures",
                 "--channel", "green"]) == 0
    assert main(["reconstruct", str(path), "-o", str(out_raw), "-q", "--no-figures", "--channel", "green"]) == 0
    assert main(["reconstruct", str(path), "-o", str(out_aligned), "-q", "--no-figures", "--channel", "green",
                 "--align"]) == 0
    assert re.search(r"aligned 3 frames to frame 0: largest shift (5\.9\d|6\.0\d) px", capsys.readouterr().out)
    reports = [json.loads((d / "report.json").read_text()) for d in (out_static, out_raw, out_aligned)]
    motion = reports[2]["parameters"]["alignment"]
    assert reports[0]["parameters"]["alignment"] is None and motion["reference_frame"] == 0
    est = np.array([[f["dx_px"], f["dy_px"], f["rotation_deg"]] for f in motion["frames"]])
    assert est[:, :2] == pytest.approx(TRACK[:, :2], abs=0.15) and est[:, 2] == pytest.approx(TRACK[:, 2], abs=0.05)
    err = [r["errors_vs_ground_truth"]["green"]["mean_angular_error_deg"] for r in reports]
    assert err[2] < err[0] + 0.2 < err[1]


def test_sequential_colours_are_aligned_exposure_by_exposure():
    """The rig lights one LED colour at a time (4 lights × R, G, B = 12 exposures, ``extra["capture"]["taken"]``):
    each channel of each image has its own pose, and each is registered and warped on its own."""
    n, margin = 96, 12
    rng = np.random.default_rng(5)
    track = np.vstack([[0, 0, 0], np.column_stack([rng.uniform(-4, 4, (11, 2)), rng.uniform(-0.6, 0.6, 11)])])
    surf = skin_height_field((n + 2 * margin,) * 2, pixel_size_mm=PS, seed=4, n_wrinkles=1)
    kw = dict(pixel_size_mm=PS, light_dirs=np.repeat(light_ring(4, 40), 3, axis=0), margin_px=margin,
              channels=CHANNELS)
    frames = render_moving(surf.height_mm, track, **kw)  # exposure 3k + c: light k, colour c
    images = np.stack([np.stack([frames.images[3 * k + c, ..., c] for c in range(3)], axis=-1) for k in range(4)])
    md = dataclasses.replace(frames.metadata, extra={**frames.metadata.extra,
                                                     "capture": {"taken": [[k, c] for k in range(4) for c in CHANNELS]}})
    acq = frames.replace(images=images, light_dirs=light_ring(4, 40), metadata=md)
    still = render_moving(surf.height_mm, np.zeros((4, 3)), **{**kw, "light_dirs": light_ring(4, 40)})
    aligned, result = align_acquisition(acq)
    frames_report = result.report()["frames"]
    assert [(f["image"], f["channel"]) for f in frames_report] == [(k, c) for k in range(4) for c in CHANNELS]
    est = np.array([[f["dx_px"], f["dy_px"], f["rotation_deg"]] for f in frames_report])
    assert est[:, :2] == pytest.approx(track[:, :2], abs=0.2) and est[:, 2] == pytest.approx(track[:, 2], abs=0.1)
    mask = result.valid
    err = {}
    for name, a in (("still", still), ("aligned", aligned), ("raw", acq)):
        rec = reconstruct(a)
        err[name] = np.mean([np.nanmean(angular_error_deg(rec[c].normals, still.ground_truth.normals,
                                                          mask & rec[c].mask)) for c in CHANNELS])
    assert err["aligned"] <= err["still"] + 0.3 < err["raw"] - 2.0, err


# ----------------------------------------------------------------------------------- real data
def test_static_diligent_ball_invents_no_motion(shared_data):
    acq = io.load_diligent(shared_data / "diligent_ball")
    aligned, result = align_acquisition(acq)
    shifts = np.array([np.hypot(m.dx_px, m.dy_px) for m in result.motions])
    # the outline's error on real frames reaches 1.4 px (docs/motion.md): below MIN_OUTLINE_SHIFT_PX a frame is
    # left in place; measured: 1.6 px at most, 0.05°, and 94 of 96 frames left in place
    assert shifts.max() < 2.0 and max(abs(m.rotation_deg) for m in result.motions) < 0.2
    # the smooth ball has no texture the tiles can lock on: its frames are reported as not measured, left in place
    unmeasured = [m.frame for m in result.motions if not m.measured]
    assert "left in place" in alignment.alignment_summary(result.report()) or not unmeasured
    before, after = (reconstruct(a, channels="grey", integrator="lsq") for a in (acq, aligned))
    truth, mask = acq.ground_truth.normals, acq.mask & after["grey"].mask
    e0, e1 = (float(np.nanmean(angular_error_deg(r["grey"].normals, truth, mask))) for r in (before, after))
    assert e1 <= e0 + 0.1
