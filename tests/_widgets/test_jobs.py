"""The dock's Qt-free jobs: what runs in the worker thread and the results text."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from napari_skinps._widgets._jobs import load_job, reconstruct_job
from napari_skinps.reconstruction.pipeline import ReconstructionSettings, summary_text


def test_reconstruct_job_reports_progress_and_returns_layers(sphere_acq):
    seen = []
    settings = ReconstructionSettings(channels=("red",), integrator="dct")
    rec, layer_data, errors = reconstruct_job(sphere_acq, settings, progress=lambda msg, frac: seen.append((msg, frac)))
    fractions = [f for _, f in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert {kw["name"] for _, kw, _ in layer_data} >= {"albedo", "height red", "normals red", "surface"}
    # exact Lambertian sphere, 16-bit: measured 0.0008°; bound ≈ 10× that, floored at 0.05°
    assert errors["red"]["mean_angular_error_deg"] < 0.05
    text = summary_text(rec, errors)  # wording may change: match only robust substrings
    assert "red:" in text and "mean angular error" in text


def test_reconstruct_job_auto_integrator_uses_lsq_on_a_partial_mask(sphere_acq):
    rec, _, errors = reconstruct_job(sphere_acq, ReconstructionSettings(channels=("green",), integrator="auto"))
    assert not sphere_acq.mask.all() and rec["green"].integrator == "lsq"
    assert errors["green"]["mean_angular_error_deg"] < 0.05


def test_load_job_reads_the_file(sphere_file, sphere_acq):
    acq, layer_data = load_job(sphere_file)
    np.testing.assert_array_equal(acq.images, sphere_acq.images)
    assert layer_data[0][1]["name"] == "TEST-01 red"


def test_widget_modules_import_pyvista_lazily():
    code = "import napari_skinps._widgets.reconstruction, sys; " \
           "print(sorted({m.split('.')[0] for m in sys.modules} & {'pyvista', 'pyvistaqt', 'vtk', 'vtkmodules'}))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
