"""Real benchmark data through the project's own importers, pipeline and CLI (not hand-built arrays).

DiLiGenT "ball" (96 lights, true normals): :func:`napari_skinps.io.native.load_diligent` → :func:`pipeline.reconstruct`
→ :func:`pipeline.evaluate`. UW psmImages gray sphere (12 lights, no true normals): :func:`io.load_uw_psm`,
compared with the sphere fitted to its mask, directly and through ``skinps reconstruct``.
The estimator alone on hand-loaded DiLiGenT arrays (textbook baseline): ``test_photometric_stereo.py``.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from napari_skinps import cli
from napari_skinps.io import native as io
from napari_skinps.reconstruction import pipeline
from napari_skinps.reconstruction.photometric_stereo import photometric_stereo
from napari_skinps.validation.metrics import angular_error_deg

CHANNELS = ["red", "green", "blue", "grey"]


def fitted_sphere_normals(mask: np.ndarray) -> np.ndarray:
    """(H, W, 3) unit normals of the sphere fitted to a silhouette ``mask``: centre = the mask's centroid,
    radius from its area; frame x right, y up, z toward the camera; (0, 0, 1)-ward at the rim and outside."""
    r, c = np.nonzero(mask)
    cy, cx, radius = r.mean(), c.mean(), np.sqrt(mask.sum() / np.pi)
    rr, cc = np.indices(mask.shape, dtype=np.float64)
    x, y = (cc - cx) / radius, -(rr - cy) / radius
    n = np.stack([x, y, np.sqrt(np.clip(1 - x * x - y * y, 0, None))], -1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


# ------------------------------------------------------------------------------------- DiLiGenT "ball"
@pytest.fixture(scope="module")
def diligent_ball(shared_data):
    acq = io.load_diligent(shared_data / "diligent_ball")
    assert acq.n_lights == 96 and acq.images.dtype == np.uint16 and acq.channels == ("red", "green", "blue")
    assert acq.ground_truth is not None and acq.ground_truth.normals is not None and acq.mask is not None
    return acq


@pytest.fixture(scope="module", params=[False, True], ids=["lsq", "robust"])
def ball_errors(request, diligent_ball):
    """(robust, reconstruction, evaluate() of it) for the 4 channels, integrated by masked least squares."""
    rec = pipeline.reconstruct(diligent_ball, channels=CHANNELS, integrator="lsq", robust=request.param)
    return request.param, rec, pipeline.evaluate(rec)


# Measured through the pipeline (saturation mask, dark_fraction 0.05 by default), R / G / B / grey:
# lsq 2.82 / 3.00 / 3.59 / 2.85°, robust 1.80 / 1.92 / 1.74 / 1.84°. The published least-squares baseline is
# 4.07 / 4.15 / 4.88 / 4.10° (grey); shadow and saturation rejection can only improve on it, so lsq is bounded
# by 4.25° whatever the pipeline's default shadow threshold. The exact baseline: test_photometric_stereo.py.
@pytest.mark.parametrize("channel", CHANNELS)
def test_diligent_ball_through_the_pipeline(ball_errors, diligent_ball, channel):
    robust, rec, errors = ball_errors
    assert rec.parameters["ps_method"] == ("robust" if robust else "lsq")
    assert rec[channel].mask[diligent_ball.mask].all()
    assert rec[channel].integrator == "lsq" and np.isfinite(rec[channel].height[rec[channel].mask]).all()
    err = errors[channel]["mean_angular_error_deg"]
    assert err <= (2.0 if robust else 4.25), f"{channel}: mean angular error {err:.3f}°"


# --------------------------------------------------------------------------------------- UW gray sphere
# Against the sphere fitted to the imported mask (which includes the anti-aliased silhouette, where errors reach
# 30°), over that whole mask, BT.709 grey. Measured: lsq 5.77° (median 4.72°), robust 4.95° (median 3.23°);
# 99.84 % of the mask valid.
UW_LIMITS = {"lsq": 6.3, "robust": 5.5}


@pytest.fixture(scope="module")
def uw_gray(shared_data):
    acq = io.load_uw_psm(shared_data / "uw_psmimages" / "gray.txt")
    assert acq.n_lights == 12 and acq.images.dtype == np.uint8 and acq.mask is not None
    return acq, fitted_sphere_normals(acq.mask)


def _uw_error(normals, valid, acq, gt) -> float:
    return float(np.nanmean(angular_error_deg(normals, gt, acq.mask & valid)))


@pytest.fixture(scope="module")
def uw_results(uw_gray):
    acq, gt = uw_gray
    out = {}
    for method in UW_LIMITS:
        nm = photometric_stereo(acq.normalised_stack("grey"), acq.light_dirs, mask=acq.mask, method=method,
                                saturated=acq.saturated("grey"), channel="grey")
        out[method] = nm, _uw_error(nm.normals, nm.mask, acq, gt)
    return out


@pytest.mark.parametrize("method", list(UW_LIMITS))
def test_uw_gray_sphere(uw_gray, uw_results, method):
    acq, _ = uw_gray
    nm, err = uw_results[method]
    assert nm.mask[acq.mask].mean() > 0.998 and not nm.mask[~acq.mask].any()
    assert err < UW_LIMITS[method], f"{method}: mean angular error {err:.3f}°"


def test_uw_gray_robust_beats_lsq(uw_results):
    assert uw_results["robust"][1] < uw_results["lsq"][1] - 0.5  # measured 4.95° vs 5.77°


def test_cli_reconstructs_uw_gray(shared_data, uw_gray, tmp_path, capsys):
    acq, gt = uw_gray
    code = cli.main(["reconstruct", str(shared_data / "uw_psmimages" / "gray.txt"), "-o", str(tmp_path / "g"),
                     "--channel", "grey", "--robust", "--no-figures", "-q"])
    assert code == 0, capsys.readouterr().err
    out = tmp_path / "g" / "grey"
    normals = np.load(out / "normals.npy")
    assert normals.shape == acq.mask.shape + (3,) and normals.dtype == np.float32
    valid = cv2.imread(str(out / "mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    assert valid[acq.mask].mean() > 0.998
    err = _uw_error(normals, valid, acq, gt)
    assert err < UW_LIMITS["robust"], f"CLI robust grey: mean angular error {err:.3f}°"
