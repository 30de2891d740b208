"""Synthetic skin: height fields, light transport, rendering (also with polarisers), the bundled sample.

Modules
-------
::

    chromophores         Two-chromophore (melanin, haemoglobin) Beer–Lambert skin albedo with ground-truth maps.
    chart_photo          A realistic photograph of a ColorChecker 24 (Qt-free): the Calibration dock's sample chart.
    errors               SyntheticError (a ValueError) and SyntheticTypeError raised by the modules below.
    light_transport      Light-transport building blocks of the synthetic renderer (Qt-free, vectorised).
    motion               Rigid in-plane motion of the skin between frames: a motion model, moved surfaces, moving acquisitions.
    near_light           Renders under near point LEDs (1/r² falloff, emission profile) with ground truth.
    rendering            Deterministic synthetic renderer of skin height fields under distant lights (Qt-free, vectorised).
    rendering_polarised  Renders with linear polarisers on the LEDs and an analyser on the camera (parallel and crossed).
    study                A before/after study with known truth: subjects × visits, repositioned, relief scaled; manifest.
    sample               The bundled sample acquisition (Qt-free): a synthetic forehead patch rendered by :mod:`.rendering`.
    skin_surface         Deterministic synthetic skin height fields: microrelief network, forehead-like wrinkles, smooth ...
"""
