"""Near-light reconstruction on independent renders: Mitsuba 3 path-traced images of the curved wrinkled 20 mm
patch under 4 isotropic point emitters at 40 and 80 mm (benchmarks/physics/near_light.py; committed in
tests/data/physics/near/, truth from the mesh), reconstructed through the library path of ``--near-light``.

Measured (160², 0.125 mm, 256 spp, direct light; R/G/B alike, the channels share the render's samples):
near light 0.31° / 0.30° mean angular error at 40 / 80 mm against 19.6° / 10.8° directional; form error
(σ = 2 mm smoothed height error, RMS) 3.8 / 4.0 µm against the true height, which is the floor of integrating the
TRUE normals (3.9 µm, 4.5 % of the 88 µm relief: a pixel's normal is the mean of its triangles' normals, not the
gradient of the pixel-centre heights); against the height integrated from the true normals 0.32–0.37 µm (0.4 %).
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
    p, q = normals_to_gradients(scene.normals)
    ps = scene.pixel_size_mm
    from_true_normals = integrate(p, q, method=rec["red"].integrator, pixel_size_mm=ps)
    floor = _form_error_rms(from_true_normals, scene.height_mm, ps)
    for ch in ("red", "green", "blue"):
        relief = near[ch]["relief_rms_truth"]
        assert near[ch]["mean_angular_error_deg"] <= 0.5, (ch, near[ch])  # the target
        assert directional[ch]["mean_angular_error_deg"] > directional_min_deg
        # the form: what near-light PS adds to integrating the true normals is ≤ 2 % of the relief; the true
        # normals' own floor (4.5 %) is the mesh's sub-pixel relief, any PS has it (see the module docstring)
        assert _form_error_rms(rec[ch].height, from_true_normals, ps) <= 0.02 * relief
        assert _form_error_rms(rec[ch].height, scene.height_mm, ps) <= floor + 0.02 * relief
        assert floor < 0.06 * relief  # the floor stays what it was measured to be
