"""Wrinkle segmentation (thesis high-pass + watershed, valley filters), skeletons and per-wrinkle metrics.

Modules
-------
::

    errors        SegmentationError, the stage's error (a SkinpsError and ValueError).
    membership    Which wrinkles belong to an ROI, and the per-ROI wrinkle numbers (count, density, area fraction, ...
    metrics       Per-wrinkle measurements of a labelled height map (length, width, depth, cross-section, volume, ...
    segmentation  Automatic wrinkle segmentation of a height map (thesis §4.6.3), parameters in mm.
    skeleton      Per-label skeletons and their lengths (shared by wrinkle segmentation and measurement).
    valleys       Valley depth below a bridged Gaussian reference surface (the wrinkle detector's and meter's ...
"""
