"""The napari docks of napari-skinps (Qt): thin shells over the stages' Qt-free orchestration functions.

Docks (one per file; napari.yaml names them)
--------------------------------------------
::

    reconstruction   "Reconstruction": acquisition, channels, integrator → per-channel layers and errors
    capture          "Capture": LED controller (or the simulator) and camera → a raw acquisition
    calibration      "Calibration": ColorChecker CCM, exposures, crosstalk, lights, flat field, pixel size, file
    measurement      "Wrinkles & roughness": wrinkle labels, ROI measurement, report and exports
    profiles         "Height profiles": height along drawn lines and their ISO 4287 values
    interreflection  "Interreflection correction": segmentation / gradient-spread methods, before/after
    validation       "Validation": register a reference height map, overlay, RMS and l2 table
    polarisation     "Polarisation": separation, DOP, Umov table, shape from specular
    pigmentation     "Pigmentation": melanin and haemoglobin maps over the relief, ROI statistics
    study            "Study": a study folder's acquisitions and status, their layers, before/after, re-run one

Shared parts
------------
::

    _worker            WorkerDockMixin: one thread worker at a time, busy/done/failed, errors in the dock
    _layer_update      add_or_update_layers: replace same-named layers instead of duplicating them
    _scroll            ScrollArea, scrolled_layout: a dock's content scrolls, its minimum height stays small
    _coords            pixel coordinates across layers, a layer's pixel size from its scale
    _plot_base         a matplotlib figure in a dock that follows napari's theme
    _measurement_parts the Wrinkles & roughness dock's detection-parameter fields, error wording, result tables
    _jobs              the Reconstruction dock's worker bodies (Qt-free)
    _capture_jobs      the Capture dock's worker bodies (Qt-free)
    _calibration_jobs  the Calibration dock's worker bodies (Qt-free)
    _interreflection_jobs  the Interreflection correction dock's worker bodies (Qt-free)
    _study_parts       the Study dock's layers (row, before/after) and re-run job (Qt-free)
    _calibration_inputs, _calibration_lights, _calibration_rig, _calibration_scale   rows of the Calibration dock
    _calibration_leds  the Calibration dock's LED tab (chrome sphere at two positions, flat target)
    viewer3d           the PyVista 3D window; Surface3D: the Surface layer in napari's 3D mode only
    launch             open napari on an acquisition with the Reconstruction dock (``skinps view``)
"""
