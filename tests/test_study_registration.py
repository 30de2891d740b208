"""Issue 17's registration defect: S039 of the benchmark's study (50 subjects × 2 visits at 500², default seed),
whose follow-up V1 failed to register onto V0 ("ICP did not converge in 100 iterations"; with a lateral scale
allowed the ICP settled at 1.118 = 1/√0.8).

The cause was the ICP, not the coarse step (coarse NCC 0.90 at −1.33°, truth −1.20°, 0.08 mm off): the surface's
form (0.35 mm RMS) is 20 % shallower at the follow-up, and an ICP on the full heights explains that change by
moving laterally. Only S039 is rendered (``make_synthetic_study(subjects=...)`` draws every subject's placement, so
S039's is the whole study's) and run through the study chain; the truths are the construction's (ground_truth.json).
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest


@pytest.fixture(scope="module")
def s039(tmp_path_factory):
    from napari_skinps.study.run import run_study
    from napari_skinps.synthetic.study import make_synthetic_study

    root = tmp_path_factory.mktemp("s039")
    manifest = make_synthetic_study(root / "input", n_subjects=50, size=500, subjects={"S039"})
    result = run_study(manifest, root / "study", workers=1, processes=False)
    truth = json.loads((manifest.parent / "ground_truth.json").read_text())
    return root / "study", result, truth


def test_s039_follow_up_registers_at_the_true_placement(s039):
    study, result, truth = s039
    assert result.count("done") == 2
    failures = list(csv.DictReader((study / "failures.csv").open(encoding="utf-8")))
    assert failures == []
    reg = json.loads((study / "pairs/S039/forehead/V1/registration.json").read_text())["registration"]
    t = truth["acquisitions"]["captures/S039/forehead/V1.skinps.tif"]
    ps, size = truth["settings"]["pixel_size_mm"], truth["settings"]["size"]
    # the registration maps baseline points into the follow-up's frame: the inverse of the construction's
    a = np.radians(-t["rotation_deg"])
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    c = np.array([(size - 1) / 2 * ps, -(size - 1) / 2 * ps])
    corners = np.array([[0, 0], [(size - 1) * ps, 0], [0, -(size - 1) * ps], [(size - 1) * ps, -(size - 1) * ps]])
    M = np.array(reg["matrix"])
    est, true = corners @ M[:2, :2].T + M[:2, 3], corners @ R.T + c - R @ (c + np.array(t["shift_mm"]))
    assert abs(reg["rotation_deg"] + t["rotation_deg"]) < 0.05  # measured 0.001°
    assert np.linalg.norm(est - true, axis=1).max() / ps < 0.2  # every corner of the field; measured 0.03 px
    assert abs(reg["tilt_deg"]) < 0.05
    changes = {r["parameter"]: float(r["change_percent"])
               for r in csv.DictReader((study / "changes.csv").open(encoding="utf-8"))
               if r["parameter"] in ("Sa", "wrinkle_total_volume") and r["roi"] == "map"}
    assert changes["Sa"] == pytest.approx(-20.0, abs=3.0)  # measured −19.6 %
    assert changes["wrinkle_total_volume"] == pytest.approx(-20.0, abs=3.0)  # measured −18.3 %


def test_s039_texture_icp_finds_no_lateral_stretch(s039):
    """The ICP left free to rescale laterally: the full heights' fit stretched by 1.118; the texture's does not."""
    from napari_skinps.study.compare import _load
    from napari_skinps.validation.registration import register

    study, _, _ = s039
    base, _ = _load(study / "acquisitions/S039/forehead/V0", None)
    follow, _ = _load(study / "acquisitions/S039/forehead/V1", None)
    reg = register(follow.height, base.height, pixel_size_mm=0.1, reference_pixel_size_mm=0.1,
                   max_rotation_deg=10, icp_highpass_mm=0.5, with_scale=True)
    assert reg.converged, reg.message
    assert reg.scale == pytest.approx(1.0, abs=0.002)  # measured 0.99998
