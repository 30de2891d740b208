"""``skinps correct RECON_DIR [--method auto|segmentation|gradient_spread|...] -o DIR``: interreflection correction.

Reads a reconstruction output folder (red, green and blue channels), runs
:func:`napari_skinps.interreflection.workflow.run_correction` (as the Interreflection dock does) and writes with
:func:`~napari_skinps.interreflection.workflow.write_correction`, into a new folder ``DIR`` (atomically; an existing
non-empty folder is refused, or with ``--overwrite`` replaced if it is a previous ``skinps correct`` output):

``height_corrected.tif``  corrected height, float32 mm (pixel size in the resolution tags)
``difference.tif``        corrected − red height, float32 mm (negative = deepened; 0 where the method did not act)
``wrinkle_mask.png``      where the method acted (255), 8-bit
``t.tif``                 gradient spread only: the chosen path parameter per pixel (0 = red, 1 = green)
``correction.json``       input, method (with ``auto``: what was chosen, why, and the evidence), parameters,
                          the alignment to red outside the wrinkles, diagnostics (residuals, slope ratios,
                          timings), version
``weight_calibration.csv`` with ``--calibrate``: the RMS wrinkle error per tried weight

The segmentation weight w (``T = (1 − w)·g_red + w·(g_green + g_blue)/2``, ½ in the thesis) can be calibrated
against a reference height of the same skin (``--calibrate REFERENCE``: registered as ``skinps validate`` does)
and reused for other subjects (``--weight-from DIR``, the calibrated output folder: the weight with the mask
growth and segmentation it was chosen for). A reference with our shape and pixel size is taken as already on our
grid; any other is registered onto the red height first.
"""

from __future__ import annotations

import json
import sys

from ...errors import InputNotFoundError, UsageError


def add_parser(subparsers):
    from ...interreflection.correction import CORRECTION_METHODS
    from ...interreflection.workflow import CorrectionSettings
    from ...reconstruction.pipeline import INTEGRATOR_CHOICES
    from ..app import add_mm_option, quiet_parent

    p = subparsers.add_parser("correct", help="interreflection correction of a red/green/blue reconstruction",
                              description=__doc__.split("\n\n")[0], parents=[quiet_parent()])
    p.add_argument("recon_dir", metavar="RECON_DIR", help="reconstruction output folder (skinps reconstruct)")
    p.add_argument("--method", default=CorrectionSettings.method, choices=sorted(CORRECTION_METHODS),
                   help="auto (default: the method the channels' disagreement supports, or the least biased "
                   "channel; correction.json says which and why), segmentation (thesis §4.6.3), gradient_spread "
                   "(§4.7.3), albedo_extrapolation (interreflection: scaled normals extrapolated to zero albedo), "
                   "diffusion_deconvolution (subsurface: the three channels deconvolved jointly by a blur "
                   "family tied to their albedos)")
    p.add_argument("--integrator", default=CorrectionSettings.integrator, choices=INTEGRATOR_CHOICES,
                   help="auto (lsq on a partial mask, else dct) or an integrator of the registry")
    p.add_argument("--labels", metavar="IMAGE", help="wrinkle labels/mask image (non-zero = wrinkle) for the "
                   "segmentation method; default: automatic segmentation of the red height")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="a method parameter, e.g. path=quadratic, cg_maxiter=4 (integrability term on), "
                   "mask_growth=0 (segmentation as written) (repeatable)")
    p.add_argument("--calibrate", metavar="REFERENCE", help="segmentation: choose the weight w that best matches "
                   "this reference height (.tif from skinps, .x3p, .npy with --reference-pixel-size-mm); "
                   "registered onto the red height unless it has our shape and pixel size")
    add_mm_option(p, "--reference-pixel-size-mm", old=("--reference-pixel-size",), help="reference pixel size, mm")
    p.add_argument("--register", action="store_true", help="register the --calibrate reference even when it has "
                   "our shape and pixel size (e.g. an export of the same size that may be shifted or rotated)")
    p.add_argument("--markers", metavar="FILE", help="marker pairs CSV for the reference's coarse registration")
    p.add_argument("--weight-from", metavar="DIR", help="segmentation: use the weight (and the mask growth and "
                   "segmentation it was chosen with) recorded in an earlier output, e.g. a --calibrate run")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder (new or empty)")
    p.add_argument("--overwrite", action="store_true", help="replace a previous `skinps correct` output folder")
    return p


def _parse_params(items: list[str]) -> dict:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise UsageError(f"--param {item!r}: expected NAME=VALUE")
        try:
            out[name] = json.loads(value)
        except json.JSONDecodeError:
            out[name] = value
        if isinstance(out[name], list):
            out[name] = tuple(out[name])
    return out


def _read_labels(path: str, shape):
    from pathlib import Path

    import cv2
    import tifffile

    p = Path(path)
    if not p.is_file():
        raise InputNotFoundError(f"--labels {path}: no such file")
    arr = tifffile.imread(p) if p.suffix.lower() in (".tif", ".tiff") else cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if arr is None or arr.ndim != 2 or arr.shape != tuple(shape):
        got = None if arr is None else arr.shape
        raise UsageError(f"--labels {path}: expected a single-channel {shape[1]}×{shape[0]} image, got {got}")
    return arr


def _check_calibration_options(args, params: dict) -> None:
    """Refuse inconsistent weight options before any work."""
    if (args.calibrate or args.weight_from) and args.method != "segmentation":
        raise UsageError("--calibrate and --weight-from set the segmentation method's weight; use "
                         "--method segmentation")
    if args.calibrate and args.weight_from:
        raise UsageError("give either --calibrate REFERENCE or --weight-from DIR, not both")
    if "weight" in params and (args.calibrate or args.weight_from):
        raise UsageError("--param weight=… conflicts with --calibrate / --weight-from")
    if (args.reference_pixel_size_mm is not None or args.markers or args.register) and not args.calibrate:
        raise UsageError("--reference-pixel-size-mm, --markers and --register describe the --calibrate reference; "
                         "add --calibrate")


def _reference(args):
    """The ``--calibrate`` reference (None without it)."""
    from pathlib import Path

    from ...interreflection.workflow import WeightReference
    from ...validation.reference_io import read_markers, read_reference

    if not args.calibrate:
        return None
    ref, rps = read_reference(args.calibrate, pixel_size_mm=args.reference_pixel_size_mm)
    return WeightReference(height_mm=ref, pixel_size_mm=rps, markers=read_markers(args.markers) if args.markers
                           else None, register=True if args.register else None,
                           source=str(Path(args.calibrate).resolve()))


def run(args) -> int:
    from pathlib import Path

    from ...interreflection.workflow import (CorrectionSettings, assumption_warning, check_correction_output,
                                        run_correction, write_correction)
    from ...io.results import read_reconstruction

    def say(message: str) -> None:
        if not args.quiet:
            print(message, file=sys.stderr)

    params = _parse_params(args.param)
    _check_calibration_options(args, params)
    settings = CorrectionSettings(method=args.method, integrator=args.integrator, params=params or None,
                                  weight_from=args.weight_from)
    src, out = Path(args.recon_dir), Path(args.output)
    inputs = [p for p in (args.labels, args.calibrate, args.markers, args.weight_from) if p]
    check_correction_output(out, overwrite=args.overwrite, inputs=inputs, source=src)  # fail before the work
    rec = read_reconstruction(src)
    labels = _read_labels(args.labels, rec.shape) if args.labels else None
    corr = run_correction(rec, settings, labels=labels, reference=_reference(args), labels_source=args.labels)
    out = write_correction(corr, out, overwrite=args.overwrite, inputs=inputs)
    for note in corr.notes:
        say(f"note: {note}")
    reg, cal = corr.registration, corr.calibration
    if reg is not None:
        say(f"reference registered: rotation {reg.rotation_deg:.3f}°, scale {reg.scale:.4f}, ICP RMS "
            f"{reg.rms_mm * 1000:.2f} µm")
    warning = assumption_warning(corr)
    if warning:
        print(f"warning: {warning}", file=sys.stderr)
    if cal is not None:
        say(f"calibrated weight w = {cal.weight:.2f}: RMS wrinkle error {1e3 * cal.rms_at(cal.weight):.2f} µm "
            f"(w = 0.5: {1e3 * cal.rms_at(0.5):.2f} µm, red: {1e3 * cal.rms_at(0.0):.2f} µm) on {cal.n_pixels} px")
    record = corr.record
    if "auto" in record:
        say(f"auto chose {record['auto']['chosen']}: {record['auto']['reason']}")
    if not args.quiet:
        print(f"{args.method}: corrected height written to {out} ({record['wrinkle_pixels']} wrinkle px, depth change "
              f"{1e3 * record['difference_mm']['min']:.1f} µm … {1e3 * record['difference_mm']['max']:.1f} µm)")
    return 0
