"""napari contributions (npe2): reader, writer, sample data and the layer-data tuples they share.

Modules
-------
::

    layers       Acquisitions and reconstructions as napari layer-data tuples (imports neither napari nor Qt).
    relief       the relief layer: a height with its form removed (ISO 25178-3 F + L operators), in µm.
    surface      the Surface layer of a height map (napari's 3D view of the relief).
    reader       napari reader: ``.skinps.tif`` files, DiLiGenT ``pmsData`` folders and UW psmImages list files.
    sample_data  napari sample data: the bundled synthetic forehead patch (see ...
    writer       napari writers: acquisitions as ``.skinps.tif``, height maps as float32 TIFF with the pixel size.
"""
