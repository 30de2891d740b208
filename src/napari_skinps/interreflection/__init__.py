"""Wrinkle-depth correction of interreflection and subsurface scattering from the red, green and blue reconstructions (thesis Ch. 4).

Modules
-------
::

    correction          Interreflection correction from the differences between the red, green and blue reconstructions ...
    errors              InterreflectionError, the stage's error (a SkinpsError and ValueError).
    gradient_spread     Gradient-spread interreflection correction in gradient space (thesis §4.7.3, Fig. 4.13, Appendix ...
    recommend           recommended_channel: the least biased channel to show and measure by default, and why.
    segmentation_method The segmentation-based interreflection correction (thesis §4.6.3): replace the ...
    weight_calibration  Calibrate the segmentation method's channel weight against a reference height (Qt-free).
    workflow            One correction as ``skinps correct`` and the Interreflection dock run it (Qt-free) ...
"""
