"""Reading and writing: the native acquisition format, importers, X3P and meshes, reconstruction output folders, reports and figures.

Modules
-------
::

    figures  PNG report figures of a reconstruction (albedo, normals, height per channel, error vs ground truth).
    native   Reading and writing acquisitions.
    report   Writing a :class:`napari_skinps.roughness.measurement.MeasurementReport` as CSV and JSON ...
    results  Read back a reconstruction output folder (the public layout written by ...
    x3p      Exporting height maps as ISO 25178-72 X3P and meshes as PLY / STL (Qt-free).
"""
