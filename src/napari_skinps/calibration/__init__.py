"""Calibration of the rig: ColorChecker colour correction, exposure balance and crosstalk, light directions and intensities, flat field, pixel size, the calibration file.

Modules
-------
::

    workflow           The steps as ``skinps calibrate`` and the "Calibration" dock run them: settings in, updated calibration out.
    workflow_stacks    The steps on light stacks (chrome / matte sphere, white target), and the StackSource input.
    colour_checker     ColorChecker 24: reference values, chart geometry, detection and robust patch statistics.
    colour_correction  Colour-correction matrix (CCM) from ColorChecker patches, ΔE2000, and the chart calibration step.
    exposure           Exposure balance on the neutral patches and channel crosstalk (thesis §4.5.2).
    sphere             A sphere's silhouette fitted by a circle, and its surface normals.
    lights             Light directions from a chrome (mirror) sphere: the specular highlights.
    leds               Near-LED positions from a chrome sphere at known positions; direction, µ, intensity from a plane.
    workflow_leds      The LED step (LEDSettings, run_leds) for ``skinps calibrate leds`` and the dock.
    intensities        Relative light intensities from a matte (Lambertian) sphere under known lights.
    flatfield          Flat field: the uneven LED illumination and vignetting over the field, per light and channel.
    scale              Pixel size on the skin, in mm, from a checkerboard or a ruler.
    file               One versioned calibration file for a rig, and applying it to acquisitions.
    errors             CalibrationError, the stage's error (a SkinpsError and ValueError).
"""
