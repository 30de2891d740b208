"""Reading and writing: the native acquisition format and importers, height maps as TIFF, X3P and meshes,
reconstruction output folders, strict JSON, measurement reports and figures.

Modules
-------
::

    native   ``.skinps.tif`` read/write (atomic, never over a raw capture), height maps as float32 TIFF with
             the pixel size, ``atomic_write`` for single files.
    header   the ``.skinps.tif`` header read without pixels and checked against its schema; memory estimates.
    importers  DiLiGenT / UW / image-folder importers (memory checked before pixels); ``describe_acquisition``.
    imagefile  images read and written by bytes (any file name the OS accepts), headers, memory checks.
    privacy  THE export policy: derived files carry subject IDs and file names only, unless opted in.
    output   THE output-folder helper every command uses: checked, written in a temporary folder, moved into
             place at the end (``output_folder``, ``check_output_folder``, ``move_into_place``).
    jsonio   THE strict JSON writer (no NaN tokens; numpy to Python): ``json_text``, ``write_json``.
    results  read a reconstruction output folder back (heights, masks, pixel size, report, metadata).
    report   a measurement report as CSV and JSON (units, settings, ROI geometry, pseudonymous metadata).
    x3p      height maps as ISO 25178-72 X3P, written and read back (checksums verified).
    meshes   height maps as triangle meshes: grid triangulation, PLY and binary STL.
    figures  PNG report figures of a reconstruction, drawn with OpenCV colour maps (no matplotlib).
"""
