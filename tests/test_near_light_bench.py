"""Near-light reconstruction on independent renders: Mitsuba 3 path-traced images of the curved wrinkled 20 mm
patch under 4 isotropic point emitters at 40 and 80 mm (benchmarks/physics/near_light.py; committed in
tests/data/physics/near/, truth from the mesh), reconstructed through the library path of ``--near-light``.

Measured (160², 0.125 mm, 256 spp, direct light; R/G/B alike, the channels share the render's samples):
near light 0.31° / 0.30° mean angular error at 40 / 80 mm against 19.6° / 10.8° directional; form error
(σ = 2 mm smoothed height error, RMS) 3.81 / 3.96 µm (4.3 / 4.5 % of the 88 µm relief) against the true height.
That is the floor of the TRUE normals (integrated: 3.94 µm, 4.5 %), not of the integrator: the finite-difference
gradients of the true height integrate to 0.04 µm (dct = lsq; fft 0.72 µm). The mesh has sub-pixel relief
(slope spread 0.14 between the 8 triangles of a pixel) and a pixel's normal is the mean of its triangles' unit
normals, i.e. weighted by projected area, which shrinks the slope by ≈ C·∇z / (1 + |∇z|²) (C the within-pixel
covariance of the slope) against the mean slope (docs/near-light.md); C is not observable from one normal per
pixel. Against the height integrated from the true normals: 0.31–0.37 µm (0.4 %).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from napari_skinps.reconstruction.gradients import normals_to_gradients
from napari_skinps.reconstruction.integration import integrate
from napari_skinps.reconstruction.near_light import LED
from napari_skinps.reconstruction.pipeline import RELIEF_SIGMA_MM, evaluate, reconstruct
from napari_skinps.validation.bench import load_bench_scene

NEAR = Path(__file__).resolve().parent / "data" / "physics" / "near"


def _form_error_rms(height, truth, pixel_size_mm):
    """RMS of the Gaussian-smoothed (σ = RELIEF_SIGMA_MM) height error, piston removed (as test_near_light)."""
    err = np.asarray(height, np.float64) - truth
    err -= err.mean()
    return float(np.sqrt(np.mean(ndimage.gaussian_filter(err, RELIEF_SIGMA_MM / pixel_size_mm, mode="nearest") ** 2)))


@pytest.mark.parametrize("distance_mm, directional_min_deg", [(40, 15.0), (80, 8.0)])
def test_near_light_on_mitsuba_renders(distance_mm, directional_min_deg):
    scene = load_bench_scene(NEAR / f"near-{distance_mm}mm.npz")
    assert scene.meta["led_emitter"].startswith("mitsuba point") and scene.meta["distance_mm"] == distance_mm
    acq = scene.acquisition()
    leds = [LED(tuple(p)) for p in scene.meta["leds_mm"]]  # isotropic (µ = 0), equal intensities
    rec = reconstruct(acq, near_light=leds)
    near, directional = evaluate(rec), evaluate(reconstruct(acq))
    ps, truth = scene.pixel_size_mm, scene.height_mm.astype(np.float64)
    method = rec["red"].integrator
    # the integrator is not the floor: the gradients consistent with the true pixel-centre heights (central
    # differences, y up) integrate back to them within 0.1 µm on this 1.9 mm peak-to-valley patch
    consistent = integrate(np.gradient(truth, ps, axis=1), -np.gradient(truth, ps, axis=0), method=method,
                           pixel_size_mm=ps)
    assert _form_error_rms(consistent, truth, ps) < 1e-4
    p, q = normals_to_gradients(scene.normals)
    from_true_normals = integrate(p, q, method=method, pixel_size_mm=ps)
    floor = _form_error_rms(from_true_normals, truth, ps)
    for ch in ("red", "green", "blue"):
        relief = near[ch]["relief_rms_truth"]
        assert near[ch]["mean_angular_error_deg"] <= 0.5, (ch, near[ch])  # the target
        assert directional[ch]["mean_angular_error_deg"] > directional_min_deg
        # the issue's 2 % form target holds for what near-light PS adds to the true normals' own floor
        assert _form_error_rms(rec[ch].height, from_true_normals, ps) <= 0.02 * relief
        # against the TRUE height: 4.3-4.5 % measured (not the 2 % target), the floor of the true normals (4.5 %:
        # sub-pixel relief, see the module docstring), which the reconstruction does not exceed by more than 0.2 %
        assert _form_error_rms(rec[ch].height, truth, ps) <= min(0.05 * relief, floor + 0.002 * relief)
        assert 0.03 * relief < floor < 0.05 * relief  # the floor stays what it was measured to be
