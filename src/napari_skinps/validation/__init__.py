"""Accuracy: errors against ground truth, registration of a reference height map, validation against a reference device.

Modules
-------
::

    bench                The independent physics bench: Mitsuba 3 renders with exact truth (tests/data/physics), read
                         with numpy only (load_bench_scene, bench_scenes, BenchScene.acquisition()).
    errors               RegistrationError, the registration's error (a SkinpsError and ValueError); the
                         metrics' ValidationError is in metrics; message_for words an error's setting as a
                         front end spells it (CLI flag, dock field).
    metrics              Accuracy measures against ground truth: angular error of normals, residual of heights.
    reference            Accuracy against a reference device (thesis §4.6.1, §4.7.1; Tables 4.1, 4.2, 4.5–4.7).
    reference_io         Files of the reference validation: reference heights, marker files, study manifests, output folders.
    registration         Register our height map to a reference device's height map (thesis §4.7.1: markers, ...
    registration_coarse  Coarse registration and point-cloud helpers for :mod:`napari_skinps.validation.registration` ...
    registration_texture The ICP on the texture (form removed over the common surface), tilt and piston fitted after.
    wrinkle_depth        Wrinkle depth against a known wrinkle mask: the measure the interreflection corrections are judged by.
    workflow             The reference-validation stage end to end, Qt-free: what ``skinps validate`` and the
                         Validation dock both run (settings, the reference scale rule, one folder, a study).
"""
