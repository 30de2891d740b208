"""Shared fixtures and the automatic markers of the test suite (keep small).

Markers (registered in ``pyproject.toml``, ``--strict-markers``) are set here, not in the test files:

- ``gui``: everything under ``tests/_widgets`` and any test using ``make_napari_viewer`` or ``qtbot``;
- ``hardware``: everything under ``tests/hardware`` (simulated controller, camera, host-built firmware);
- ``real_data``: every test that uses the ``shared_data`` fixture (directly or through another fixture);
- ``slow``: every ``gui`` test and the node ids matching :data:`SLOW` (measured with ``--durations``), left out
  of the fast subset ``pytest -m "not slow"``.
"""

from __future__ import annotations

import fnmatch
import os
import warnings
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
#: ``../shared/data`` beside the repository root: the real benchmark data every developer and CI run has.
SHARED_DATA = TESTS.parent.parent / "shared" / "data"

#: Node-id patterns (fnmatch: ``*`` for all parameters; ``[`` opens a set) of the tests that take long, each
#: ≳ 1.5 s on this 2-core machine (``--durations``): about 90 s of the non-GUI suite. Every GUI test is slow too
#: (a napari viewer per test, 2–30 s each, ~8 min in all), so ``pytest -m "not slow"`` needs no display.
SLOW: tuple[str, ...] = (
    "tests/test_pigmentation.py::*",
    "tests/test_pigmentation_*.py::*",
    "tests/test_cli.py::test_demo_main_job",
    "tests/hardware/test_multiplexed.py::test_firmware_*", "tests/test_multiplex.py::test_multiplexed_beats_*",
    "tests/test_motion_bench.py::*",
    "tests/test_near_light.py::test_near_light_beats_directional_on_the_render*",
    "tests/test_led_calibration.py::*",
    "tests/test_polarised_bench.py::test_without_interreflection_least_squares_on_the_crossed_images_is_nearly_exact",
    "tests/test_polarised_bench.py::test_crossed_images_are_the_best_choice_on_the_patches",
    "tests/test_polarised_bench.py::test_shallow_groove_crossed_wins_at_low_albedo_total_at_high",
    "tests/test_polarised_bench.py::test_default_within_the_target_of_the_best_path_on_the_patches",
    "tests/test_polarised_bench.py::test_steep_groove_defeats_every_path_and_shadow_rejection_helps_most",
    "tests/test_sample.py::test_bundled_sample_matches_the_renderer",
    "tests/test_napari_manifest.py::test_npe2_validate_with_imports",
    "tests/test_surfalize_oracle.py::*",
    "tests/test_measurement.py::test_default_cutoff_is_the_iso_4288_choice_for_skin",
    "tests/test_api.py::test_readme_library_example_runs_on_the_real_ball",
    "tests/test_segmentation.py::test_renderer_wrinkle_masks_recovered*",
    "tests/test_real_data.py::test_diligent_ball_through_the_pipeline*",
    "tests/test_validate_cli.py::test_validate_errors_leave_no_output",
    "tests/test_validate_cli.py::test_overwrite_replaces_a_previous_validation",
    "tests/test_validate_cli.py::test_validate_study",
    "tests/test_calibrate_cli.py::test_each_step_updates_one_file",
    "tests/test_calibrate_cli.py::test_errors_are_one_line_and_write_nothing",
    "tests/test_specular_shape.py::test_fit_scale_handles_camera_units",
    "tests/test_interreflection_calibration.py::test_cli_calibrate_then_reuse_the_weight",
    "tests/test_interreflection_bench.py::*",
    "tests/test_nayar.py::*",
    "tests/test_interreflection_methods.py::test_albedo_extrapolation_recovers_the_v_groove_slope_exactly",
    "tests/test_io.py::test_diligent_importer_keeps_16_bits",
    "tests/test_polarisation_cli.py::test_specular_table_from_fitted_outputs_then_used_by_skin_type",
    "tests/hardware/test_led_controller.py::test_a_resent_pol_turns_the_analyser_once*",
    "tests/hardware/test_capture.py::test_persistent_fault_keeps_exactly_the_frames_taken*",
    "tests/test_colour_checker.py::test_detector_finds_the_chart*",
    "tests/test_colour_checker.py::test_detector_finds_charts_under_moderate_perspective*",
    "tests/test_interreflection_wrinkle_depth.py::test_comparison_of_a_too_shallow_result",
    "tests/test_capture_cli.py::test_polarised_simulated_capture_separates_the_true_specular_light*",
    *(f"tests/test_physics_bench.py::test_{t}*" for t in ("interreflection", "lambertian", "a_glossy", "subsurface", "loader")),
    "tests/test_fuzz.py::*",
    "tests/test_study_run.py::*",
    "tests/test_study_compare.py::*",
    "tests/test_study_registration.py::*",
    "tests/test_study_resume.py::*",
    "tests/test_registration_texture.py::test_a_shallower_form_does_not_stretch_the_texture_fit",
    "tests/test_study_browse.py::*",
    "tests/test_reliability.py::test_sigterm_while_writing_leaves_no_part_folder",
    "tests/test_reliability.py::test_sigterm_during_a_capture_keeps_the_frames_as_incomplete",
    "tests/test_reliability.py::test_reconstruct_a_folder_of_non_utf8_names_into_a_non_utf8_output",
    "tests/hardware/test_capture.py::test_a_reset_that_keeps_coming_back_fails_into_the_incomplete_file",
    "tests/test_alignment_real.py::*",
    *(f"tests/test_alignment.py::test_{t}*" for t in ("estimated", "aligned", "rotated", "too_large", "settings", "cli",
                                                        "sequential", "static_diligent")),
)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Folder of the shared real data; skips locally if it is missing, but fails in CI (``CI=true``)."""
    if not SHARED_DATA.is_dir():
        msg = (f"real-data test: shared data folder {SHARED_DATA} is missing; it must sit at ../shared/data beside "
               "the repository root (see ../shared/README.md); deselect these tests with -m 'not real_data'")
        if os.environ.get("CI") == "true":
            pytest.fail(msg)
        pytest.skip(msg)
    return SHARED_DATA


@pytest.fixture(scope="session")
def small_study(tmp_path_factory) -> tuple[Path, Path]:
    """``(manifest, study folder)``: a finished study of 3 subjects × 2 visits at 64 px (2 worker threads; S001 and
    S003 treated, S002 placebo) whose S003 V0 acquisition was overwritten mid-file before the run (it failed
    alone, its pair was not compared). Shared: copy the folders before changing anything in them."""
    import csv

    import numpy as np

    from napari_skinps.study.run import run_study
    from napari_skinps.study.settings import settings_from_dict
    from napari_skinps.synthetic.study import make_synthetic_study

    root = tmp_path_factory.mktemp("small_study")
    manifest = make_synthetic_study(root / "data", n_subjects=3, n_visits=2, size=64, seed=3)
    row = next(r for r in csv.DictReader(manifest.open()) if (r["subject_id"], r["visit"]) == ("S003", "V0"))
    corrupt = manifest.parent / row["acquisition"]
    data = bytearray(corrupt.read_bytes())
    data[len(data) // 2:len(data) // 2 + 4096] = np.random.default_rng(0).integers(0, 256, 4096, np.uint8).tobytes()
    corrupt.write_bytes(bytes(data))
    settings = settings_from_dict({"measurement": {"cutoff_mm": 2.0}})  # a 6.4 mm field: λc 2 mm
    run_study(manifest, root / "study", settings, workers=2, processes=False)
    return manifest, root / "study"


@pytest.fixture
def study_copy(small_study, tmp_path) -> tuple[Path, Path]:
    """A private copy of ``small_study``'s data and study folder: ``(manifest, study folder)``."""
    import shutil

    manifest, out = small_study
    shutil.copytree(manifest.parent, tmp_path / "data")
    shutil.copytree(out, tmp_path / "study")
    return tmp_path / "data" / manifest.name, tmp_path / "study"


@pytest.hookimpl(tryfirst=True)  # before -m deselects by these markers
def pytest_collection_modifyitems(config, items):
    matched = set()
    for item in items:
        path = Path(item.path).resolve()
        parts = path.relative_to(TESTS).parts if path.is_relative_to(TESTS) else ("",)
        fixtures = set(getattr(item, "fixturenames", ()))
        gui = parts[0] == "_widgets" or bool(fixtures & {"make_napari_viewer", "qtbot"})
        if gui:
            item.add_marker(pytest.mark.gui)
        if parts[0] == "hardware":
            item.add_marker(pytest.mark.hardware)
        if "shared_data" in fixtures:
            item.add_marker(pytest.mark.real_data)
        hits = {pattern for pattern in SLOW if fnmatch.fnmatchcase(item.nodeid, pattern)}
        matched |= hits
        if gui or hits:
            item.add_marker(pytest.mark.slow)
    files = {item.nodeid.partition("::")[0] for item in items}
    for pattern in SLOW:  # a renamed test would silently join the fast subset
        if pattern.partition("::")[0] in files and pattern not in matched:
            warnings.warn(pytest.PytestWarning(f"conftest.SLOW pattern {pattern!r} matches no collected test"))
