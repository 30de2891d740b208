"""Fixtures of the napari plugin tests: a small analytic Lambertian sphere, written as .skinps.tif."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/analytic.py
sys.path.insert(0, str(Path(__file__).resolve().parent))  # widget_helpers.py

from analytic import ring_lights, sphere, sphere_acquisition  # noqa: E402

from napari_skinps.io.native import write_acquisition  # noqa: E402

from widget_helpers import PIXEL_SIZE_MM, SHAPE  # noqa: E402


@pytest.fixture
def sphere_acq():
    """64 × 80 px hemisphere, 0.1 mm pixels, 4 lights at 30° slant, red/green/blue uint16, with ground truth."""
    return sphere_acquisition(SHAPE, n_lights=4, pixel_size_mm=PIXEL_SIZE_MM)


@pytest.fixture
def sphere_truth():
    """(normals, height_mm, mask) of the same sphere."""
    return sphere(SHAPE, pixel_size_mm=PIXEL_SIZE_MM)


@pytest.fixture
def sphere_file(tmp_path, sphere_acq) -> Path:
    return write_acquisition(sphere_acq, tmp_path / "sphere.skinps.tif")


@pytest.fixture
def two_light_acq(sphere_acq):
    """An acquisition photometric stereo cannot solve (2 lights)."""
    return sphere_acq.replace(images=sphere_acq.images[:2], light_dirs=ring_lights(4, 30.0)[:2])


