"""Surface texture: ISO 16610 filters, ISO 4287 profile and ISO 25178-2 areal parameters, fractal dimension, profiles, the per-ROI measurement.

Modules
-------
::

    areal        Areal surface texture parameters (ISO 25178-2) of a scale-limited height map, masks respected.
    filters      Gaussian profile/areal filters (ISO 16610-21/-61) and least-squares form removal, cut-offs in mm.
    fractal      Fractal dimension of a height map: cube counting (thesis Fig. 4.8) and the power-spectrum method.
    measurement  Per-ROI measurement of a height map: ISO 25178 areal parameters, fractal dimension and wrinkle ...
    profile      Profile roughness parameters (ISO 4287) evaluated over ISO 4288 sampling lengths, and the ISO ...
    profiles     Height profiles along polylines drawn on a height map, and their ISO 4287 roughness parameters ...
    result       Shared record, error and validators of the roughness modules.
    settings     How a height map is measured: MeasurementSettings, its choices and MeasurementError.
    workflow     The measurement stage end to end, Qt-free: what ``skinps measure`` and the "Wrinkles & roughness"
                 dock both run (source, ROIs, segmentation, filters, exports).
"""
