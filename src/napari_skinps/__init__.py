"""napari-skinps: 3D skin microrelief by multispectral photometric stereo.

A curated API for scripts and notebooks (``import napari_skinps as sk``); every name is the function the
``skinps`` command and the napari docks call. Names are imported on first use, so ``import napari_skinps`` stays
light (no scipy, OpenCV or Qt until a step needs them).

Acquire and read
    Acquisition, AcquisitionMetadata, GroundTruth    the acquisition record (K, H, W, C) with lights and metadata
    load_acquisition, read_acquisition, write_acquisition   own ``.skinps.tif``, DiLiGenT, UW, image folders
    load_sample, render_skin_sample                  the bundled synthetic forehead patch / a new rendering
Reconstruct
    reconstruct, ReconstructionSettings             per-channel normals, albedo, height (settings in one object)
    evaluate, write_reconstruction, read_reconstruction    errors vs ground truth; the output folder
Correct, measure, validate (each stage's run: what its command and dock call)
    run_correction, CorrectionSettings               wrinkle depth from the red, green, blue reconstructions
    correct_interreflection                          the same on gradients in memory
    run_measurement, MeasurementSettings             wrinkles, ISO roughness and wrinkle metrics per ROI
    segment_wrinkles, measure                        the segmentation and the per-ROI measurement alone
    parse_roi_spec, rectangle                        the one ROI syntax (``NAME=rect:r0,c0,r1,c1`` in mm)
    run_validation, ValidationSettings               RMS height and normal errors vs a reference device
    validate_against_reference                       the same without the settings object
Polarisation
    run_polarisation, PolarisationSettings           separation, DOP, Umov table, shape from specular
    separate_acquisition, shape_from_specular        the separation and shape from specular alone
Errors
    SkinpsError                                      the root of every error the package raises on purpose

The stage subpackages (``io``, ``calibration``, ``reconstruction``, ``interreflection``, ``wrinkles``,
``roughness``, ``validation``, ``polarisation``, ``reflectance``, ``synthetic``, ``hardware``, ``cli``) hold
the rest; docs/ARCHITECTURE.md maps them. The napari plugin is ``_napari`` (reader, writer, sample) and
``_widgets`` (docks).
"""

from __future__ import annotations

import importlib as _importlib

__version__ = "0.1.0"

from .acquisition import Acquisition, AcquisitionError, AcquisitionMetadata, GroundTruth  # noqa: E402
from .errors import SkinpsError  # noqa: E402

# name -> module (relative to this package) that defines it; resolved on first access (PEP 562)
_LAZY = {
    "load_acquisition": "io.native", "read_acquisition": "io.native", "write_acquisition": "io.native",
    "load_sample": "synthetic.sample", "render_skin_sample": "synthetic.rendering",
    "reconstruct": "reconstruction.pipeline", "ReconstructionSettings": "reconstruction.pipeline",
    "evaluate": "reconstruction.pipeline",
    "write_reconstruction": "reconstruction.pipeline", "read_reconstruction": "io.results",
    "correct_interreflection": "interreflection.correction",
    "run_correction": "interreflection.workflow", "CorrectionSettings": "interreflection.workflow",
    "run_measurement": "roughness.workflow", "run_validation": "validation.workflow",
    "ValidationSettings": "validation.workflow",
    "run_polarisation": "polarisation.workflow", "PolarisationSettings": "polarisation.workflow",
    "segment_wrinkles": "wrinkles.segmentation",
    "measure": "roughness.measurement", "MeasurementSettings": "roughness.settings",
    "parse_roi_spec": "roi", "rectangle": "roi",
    "validate_against_reference": "validation.reference",
    "separate_acquisition": "polarisation.separation", "shape_from_specular": "polarisation.specular_shape",
}

__all__ = ["Acquisition", "AcquisitionError", "AcquisitionMetadata", "GroundTruth", "SkinpsError", "__version__",
           *_LAZY]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(_importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__():
    return sorted(set(__all__) | {"acquisition", "errors"})
