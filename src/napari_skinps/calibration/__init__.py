"""Calibration of the rig: ColorChecker colour correction, exposure balance and crosstalk, light directions and intensities, flat field, pixel size, the calibration file.

Modules
-------
::

    colour_checker     ColorChecker 24: reference values, chart geometry, detection and robust patch statistics.
    colour_correction  Colour-correction matrix (CCM) from ColorChecker patches, ΔE2000, and the chart calibration step.
    exposure           Exposure balance on the neutral patches and channel crosstalk (thesis §4.5.2).
    file               One versioned calibration file for a rig, and applying it to acquisitions.
    flatfield          Flat field: the uneven LED illumination and vignetting over the field, per light and channel.
    lights             Light calibration from spheres: directions from a chrome (mirror) sphere, relative intensities ...
    scale              Pixel size on the skin, in mm, from a checkerboard or a ruler.
"""
