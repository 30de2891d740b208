"""Motion compensation and spectral multiplexing on the independent Mitsuba bench (issue 19).

``tests/data/physics/motion/cross-3.npz`` (``benchmarks/physics/motion.py``; docs/motion-evidence.md): a wrinkled,
micro-textured skin patch path-traced by Mitsuba 3 with the MESH moved rigidly per exposure (no image warp), raw
8-bit camera counts after a stated camera model (crosstalk, shot and read noise), exact truth at frame 0's pose.
The acquisitions are built as the rig records them: sequential = 12 exposures (LED × colour, capture order in
``extra["capture"]["taken"]``), multiplexed = 4 RGB frames with ``extra["multiplex"]`` (dies and crosstalk).
Numpy only: CI never renders. Targets are the issue's; one is missed and marked (xfail, strict) with the number.

Regenerate the table of docs/motion-evidence.md: ``python tests/test_motion_bench.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from napari_skinps.acquisition import Acquisition, AcquisitionMetadata, GroundTruth
from napari_skinps.calibration.exposure import Crosstalk
from napari_skinps.reconstruction.alignment import align_acquisition
from napari_skinps.reconstruction.pipeline import ReconstructionSettings, reconstruct
from napari_skinps.validation.bench import load_bench_scene
from napari_skinps.validation.metrics import angular_error_deg

PATH = Path(__file__).resolve().parent / "data" / "physics" / "motion" / "cross-3.npz"
RGB = ("red", "green", "blue")
#: (set, multiplexed, aligned) of every reconstruction scored
CASES = {"static": ("images", False, False), "seq_moving": ("seq_model", False, False),
         "seq_aligned": ("seq_model", False, True), "seq_worst": ("seq_worst", False, False),
         "seq_worst_aligned": ("seq_worst", False, True), "mux_static": ("mux_static", True, False),
         "mux_moving": ("mux_model", True, False), "mux_aligned": ("mux_model", True, True),
         "mux_worst_aligned": ("mux_worst", True, True)}


def acquisition(scene, name: str, multiplexed: bool) -> Acquisition:
    """The set ``name`` of ``scene`` as the rig records it (raw counts, saturation level, capture record)."""
    meta = scene.meta
    images = scene.images if name == "images" else scene.components[name]
    if multiplexed:
        X = np.asarray(meta["crosstalk"], dtype=np.float64)
        record = {"frames": meta["multiplex_frames"], "exposure_us": meta["frame_exposure_us"],
                  "drive_permille": meta["drive_permille"], "crosstalk_source": "the bench's camera model",
                  "crosstalk": Crosstalk(X, RGB, float(np.linalg.cond(X))).to_dict()}
        extra = {"multiplex": record}
    else:
        extra = {"capture": {"taken": meta["sequential_taken"]}}
    return Acquisition(np.ascontiguousarray(images, dtype=np.float32), RGB, scene.lights,
                       pixel_size_mm=scene.pixel_size_mm, saturation_level=float(2 ** meta["camera"]["bits"] - 1),
                       metadata=AcquisitionMetadata(source=f"motion bench {scene.name} {name}", extra=extra),
                       ground_truth=GroundTruth(normals=scene.normals, height_mm=scene.height_mm, mask=scene.mask))


def reconstructions(scene) -> dict:
    return {case: reconstruct(acquisition(scene, name, mux), ReconstructionSettings(align=aligned))
            for case, (name, mux, aligned) in CASES.items()}


def common_mask(scene, recs) -> np.ndarray:
    """The scene's mask ∧ every reconstruction's (aligned ones lose the border some frame does not see)."""
    return scene.mask & np.logical_and.reduce([rec[c].mask for rec in recs.values() for c in RGB])


def score(scene, rec, mask) -> dict:
    """Mean angular error (°, mean over R, G, B) on ``mask``, mean wrinkle-depth error (µm) and the alignment
    report of one reconstruction."""
    ang = np.mean([np.mean(angular_error_deg(rec[c].normals, scene.normals, mask)[mask]) for c in RGB])
    depth = np.mean([scene.score(np.where(mask, rec[c].height, np.nan)).depth_error_mm for c in RGB])
    return {"angle": float(ang), "depth_um": 1000 * float(depth), "alignment": rec.parameters["alignment"]}


def score_all(scene) -> dict:
    """Every case of :data:`CASES` scored on the pixels every reconstruction has."""
    recs = reconstructions(scene)
    common = common_mask(scene, recs)
    return {case: score(scene, rec, common) for case, rec in recs.items()}


@pytest.fixture(scope="module")
def scene():
    return load_bench_scene(PATH)


@pytest.fixture(scope="module")
def scores(scene):
    return score_all(scene)


def test_bench_file_holds_the_sets_the_truth_and_the_records(scene):
    assert PATH.stat().st_size <= 3e6
    H = W = 192
    assert scene.images.shape == (4, H, W, 3) and scene.lights.shape == (4, 3)
    for name in ("seq_model", "seq_worst", "mux_static", "mux_model", "mux_worst"):
        assert scene.components[name].shape == (4, H, W, 3)
    with np.load(PATH) as z:
        assert z["images"].dtype == np.uint8
        poses = {k: z[f"poses_{k}"] for k in ("seq_model", "seq_worst", "mux_model", "mux_worst")}
    assert poses["seq_model"].shape == (12, 3) and poses["mux_model"].shape == (4, 3)
    # the range: up to 6 px / 1° between frames; frame 0 is the truth's pose
    for p in poses.values():
        assert np.all(p[0] == 0) and np.hypot(p[:, 0], p[:, 1]).max() <= 6.0 + 1e-5
        assert np.abs(p[:, 2]).max() <= 1.0 + 1e-6
    assert np.hypot(*poses["seq_worst"][1:, :2].T).min() > 5.9 and np.abs(poses["seq_worst"][1:, 2]).min() == 1
    # the multiplexed capture is shorter: the same motion moves its frames far less
    assert np.abs(poses["mux_model"]).max() < 0.5 * np.abs(poses["seq_model"]).max()
    meta = scene.meta
    assert meta["variant"].startswith("llvm") and meta["spp"] >= 128 and meta["split"] == "test"
    assert len(meta["sequential_taken"]) == 12 and len(meta["multiplex_frames"]) == 4
    # exact truth: unit normals consistent with the truth height's slopes (the mesh is the height field)
    n = scene.normals.astype(np.float64)
    assert np.allclose(np.linalg.norm(n, axis=-1), 1, atol=2e-3)
    gy, gx = np.gradient(scene.height_mm.astype(np.float64), scene.pixel_size_mm)
    m = scene.mask
    assert np.corrcoef(-n[..., 0][m] / n[..., 2][m], gx[m])[0, 1] > 0.8
    assert np.corrcoef(-n[..., 1][m] / n[..., 2][m], -gy[m])[0, 1] > 0.8  # row 0 at the top: y up = −rows


def test_rendered_motion_hurts_an_unaligned_reconstruction(scores):
    assert scores["seq_moving"]["angle"] > scores["static"]["angle"] + 5.0  # measured 12.8° vs 1.35°
    assert scores["seq_moving"]["depth_um"] > 2 * scores["static"]["depth_um"]  # 44.6 vs 15.3 µm


@pytest.mark.parametrize("case, poses, frames, tol_px", [("seq_aligned", "seq_model", 12, 0.15),
                                                         ("seq_worst_aligned", "seq_worst", 12, 0.15),
                                                         ("mux_aligned", "mux_model", 4, 0.25),
                                                         ("mux_worst_aligned", "mux_worst", 4, 0.25)])
def test_estimated_motion_matches_the_rendered_poses(scene, scores, case, poses, frames, tol_px):
    """The aligner's per-frame motion against the poses the mesh was rendered in. Measured: sequential ≤ 0.08 /
    0.10 px (model / worst case), ≤ 0.04°; multiplexed (three lights per frame, peaks 0.21–0.27) ≤ 0.17 px."""
    report = scores[case]["alignment"]["frames"]
    assert len(report) == frames and all(f["measured"] for f in report)
    est = np.array([[f["dx_px"], f["dy_px"], f["rotation_deg"]] for f in report])
    with np.load(PATH) as z:
        true = z[f"poses_{poses}"].astype(np.float64)
    assert np.abs(est[:, :2] - true[:, :2]).max() < tol_px
    assert np.abs(est[:, 2] - true[:, 2]).max() < 0.05


@pytest.mark.xfail(strict=True, reason="issue 19 target missed on the Mitsuba bench (docs/motion-evidence.md): "
                   "aligned 1.86° (model motion, worst case) vs 1.35° static sequential, multiplexed 2.06° / 2.03° "
                   "vs 1.53°: +0.50° or more > 0.2°; warped by the TRUE motion still +0.47° (1.82–1.89°): the "
                   "warp's resampling of the 2-px microrelief lines is the floor, not the estimate; Lanczos, a "
                   "Fourier-shear warp and a common low-pass on every frame do not lower it "
                   "(benchmarks/bench_align_floor.py), nor does a forward-model multi-frame PS enough (1.77°, "
                   "benchmarks/bench_align_forward.py)")
@pytest.mark.parametrize("case, static", [("seq_aligned", "static"), ("seq_worst_aligned", "static"),
                                          ("mux_aligned", "mux_static"), ("mux_worst_aligned", "mux_static")])
def test_aligned_angular_error_within_0_2_degrees_of_static(scores, case, static):
    assert scores[case]["angle"] <= scores[static]["angle"] + 0.2


def test_aligned_wrinkle_depth_error_within_10_percent_of_static(scores):
    """Measured: 15.3 / 15.6 µm aligned (model / worst case) vs 15.3 static; multiplexed 15.7 / 15.7 vs 15.4."""
    assert scores["seq_aligned"]["depth_um"] <= 1.1 * scores["static"]["depth_um"]
    assert scores["seq_worst_aligned"]["depth_um"] <= 1.1 * scores["static"]["depth_um"]
    assert scores["mux_aligned"]["depth_um"] <= 1.1 * scores["mux_static"]["depth_um"]
    assert scores["mux_worst_aligned"]["depth_um"] <= 1.1 * scores["mux_static"]["depth_um"]


def test_multiplexed_within_1_5x_of_sequential_without_motion(scores):
    """Crosstalk unmixing and the crosstalk's shot noise cost little: measured 1.53° vs 1.35° (1.13×), 15.4 vs
    15.3 µm."""
    assert scores["mux_static"]["angle"] <= 1.5 * scores["static"]["angle"]
    assert scores["mux_static"]["depth_um"] <= 1.5 * scores["static"]["depth_um"]


def test_multiplexed_beats_sequential_under_the_same_motion(scores):
    """The same trajectory sampled at each layout's frame times (0.15 s vs 0.49 s): measured 6.33° vs 12.82°,
    18.7 vs 44.6 µm, both unaligned (aligned, sequential is better: 1.86° vs 2.06°; docs/motion-evidence.md)."""
    assert scores["mux_moving"]["angle"] < scores["seq_moving"]["angle"]
    assert scores["mux_moving"]["depth_um"] < scores["seq_moving"]["depth_um"]


def test_alignment_of_the_bench_frames_keeps_the_lights_and_mask(scene):
    """Rotated lights stay unit vectors at the rig's slant; the mask loses only the border no frame sees."""
    aligned, result = align_acquisition(acquisition(scene, "seq_worst", False))
    assert np.allclose(np.linalg.norm(aligned.light_dirs, axis=1), 1)
    assert np.allclose(aligned.light_dirs[:, 2], scene.lights[:, 2], atol=1e-6)
    # 6 px and 1° at the corners of 192²: at most ~10 px of border lost
    assert 0.75 < result.valid.mean() < 1.0


if __name__ == "__main__":  # the tables of docs/motion-evidence.md
    from unittest import mock

    from napari_skinps.reconstruction import alignment
    from napari_skinps.reconstruction.motion_estimation import FrameMotion

    s = load_bench_scene(PATH)
    recs = reconstructions(s)
    common = common_mask(s, recs)
    print(f"| case | mean angular error ° | wrinkle-depth error µm |  ({common.sum()} px)\n|---|---|---|")
    for case, rec in recs.items():
        v = score(s, rec, common)
        print(f"| {case} | {v['angle']:.2f} | {v['depth_um']:.1f} |")
    with np.load(PATH) as z:  # the warp with the TRUE motion: the floor of any warp-based alignment
        poses = {k: z[f"poses_{k}"].astype(float) for k in ("seq_model", "seq_worst", "mux_model", "mux_worst")}
    for name, mux in (("seq_model", False), ("seq_worst", False), ("mux_model", True), ("mux_worst", True)):
        true = tuple(FrameMotion(i, *map(float, r), 1.0, 0.0, 0) for i, r in enumerate(poses[name]))
        with mock.patch.object(alignment, "estimate_motion", lambda *a, _t=true, **k: _t):
            rec = reconstruct(acquisition(s, name, mux), ReconstructionSettings(align=True))
        v = score(s, rec, common & np.logical_and.reduce([rec[c].mask for c in RGB]))
        print(f"| {name} warped by the true motion | {v['angle']:.2f} | {v['depth_um']:.1f} |")
