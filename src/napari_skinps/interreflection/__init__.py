"""Wrinkle-depth correction of interreflection and subsurface scattering from the red, green and blue reconstructions (thesis Ch. 4).

Modules
-------
::

    correction          Interreflection correction from the differences between the red, green and blue reconstructions ...
    gradient_spread     Gradient-spread interreflection correction in gradient space (thesis §4.7.3, Fig. 4.13, Appendix ...
    weight_calibration  Calibrate the segmentation method's channel weight against a reference height (Qt-free).
"""
