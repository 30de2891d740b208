"""Polarisation (thesis Ch. 5): specular/diffuse separation, degree of polarisation and the Umov effect, shape from specular reflection, skin specular lobes.

Modules
-------
::

    evidence        The polarised reconstruction paths scored on the independent physics bench (issue 13).
    _lookup         The solver behind :func:`napari_skinps.polarisation.specular_shape.shape_from_specular` (private).
    paths           Which images a polarised acquisition is reconstructed from (default: the crossed ones).
    lobe_tables     Tables of Torrance–Sparrow skin specular lobes by skin type (Qt-free): rows with their source, ...
    separation      Diffuse/specular separation and degree of polarisation from parallel and crossed analyser images.
    skin_specular   Torrance–Sparrow specular parameters of skin: one documented default, and a fit from images.
    specular_shape  Shape from specular reflection with a slant/tilt search space (thesis §5.4–5.7), vectorised.
    umov            The Umov effect: degree of polarisation per channel, light (phase angle) and region; P against ...
    workflow        The stage as one Qt-free run (settings → result → output folder), shared by the CLI and the dock.
"""
