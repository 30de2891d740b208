"""Photometric stereo: normals and albedo per colour channel, gradients, integration to height, the reconstruction pipeline.

Modules
-------
::

    alignment           Motion compensation: register every frame to a reference frame before photometric stereo.
    gradients           Conversions between unit surface normals and surface gradients.
    integration         Normal integration: height maps from surface gradients (p, q).
    motion_estimation   Motion estimation between differently lit frames: phase-doubled tile correlations, Euclidean ...
    multiplex           Spectral multiplexing: unmix multiplexed RGB frames and regroup them into per-light images.
    near_light          Near point-light (LED) PS: the LED model, leds.txt, per-pixel light fields (Quéau et al. 2018).
    near_light_solver   The near-light PS solver: per-pixel lights from the height ↔ PS ↔ integration.
    photometric_stereo  Lambertian photometric stereo: surface normals and albedo from K images under known lights.
    silhouette_motion   The motion of a frame from the object's outline: textureless objects on a dark background.
    pipeline            The reconstruction pipeline shared by the CLI and the napari dock: acquisition → per-channel ...
    writing             Writing a reconstruction: the public output layout, at once or channel by channel.
"""
