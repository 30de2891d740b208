"""``skinps pigmentation REC_DIR -o OUT``: melanin and haemoglobin maps from a reconstruction's albedo.

A thin shell over :func:`napari_skinps.pigmentation.workflow.run_pigmentation` (the dock runs the same). Input:
a ``skinps reconstruct`` output folder with red, green and blue (their ``albedo.tif``, masks, ``n_lights.tif``;
the calibration's ColorChecker matrix is applied to the albedo when the calibration is found, or give it with
``--calibration``). Output folder (written into a temporary folder and renamed into place)::

    OUT/melanin.tif  OUT/haemoglobin.tif  OUT/residual.tif   float32, NaN outside the mask, pixel size in the tags
    OUT/pigmentation.json                                    vectors used, per-ROI statistics, settings

Maps are the layered model's volume fractions (default) or optical density along the chromophore's direction
(``--method ica/fixed``), relative unless the albedo is colour-calibrated (``reference`` in pigmentation.json says
which, ``comparable_statistics`` what compares across acquisitions; docs/pigmentation.md "Units"). ROIs are
those of every command (:func:`napari_skinps.roi.parse_roi_spec`): ``NAME=rect:r0,c0,r1,c1`` in mm, row first,
or a JSON file of rectangles and polygons. The statistics table is printed.

Example::

    skinps pigmentation out/ -o out_pigment/ --roi cheek=rect:2,2,10,10
"""

from __future__ import annotations

from pathlib import Path


def add_parser(subparsers) -> None:
    # light imports only: the registry's names; scipy, OpenCV and tifffile are imported by run()
    from ...pigmentation.vectors import VECTOR_METHODS
    from ...pigmentation.workflow import PigmentationSettings
    from ..app import quiet_parent

    d = PigmentationSettings()
    p = subparsers.add_parser("pigmentation", help="melanin and haemoglobin maps from the red/green/blue albedo "
                                                   "of a reconstruction; per-ROI statistics",
                              parents=[quiet_parent()])
    p.add_argument("path", type=Path, metavar="REC_DIR", help="reconstruction output folder (red, green, blue)")
    p.add_argument("-o", "--output", type=Path, required=True, help="output folder (new or empty)")
    p.add_argument("--method", choices=sorted(VECTOR_METHODS), default=d.method,
                   help=f"layered: a two-layer Kubelka-Munk skin model inverted per pixel; ica / fixed: linear "
                        f"unmixing with directions estimated by ICA (Tsumura et al.) or the published spectra "
                        f"(default {d.method})")
    p.add_argument("--roi", action="append", default=None, metavar="SPEC",
                   help="ROI: '[NAME=]rect:r0,c0,r1,c1' (mm, row/col of two corners) or a JSON file (repeatable; "
                        "default: the whole map)")
    p.add_argument("--threshold-sd", type=float, default=d.threshold_sd, metavar="K",
                   help=f"'area above threshold' uses the whole map's mean + K SD (default {d.threshold_sd:g})")
    p.add_argument("--smoothing-px", type=float, default=d.smoothing_px, metavar="SIGMA",
                   help=f"Gaussian low-pass σ (pixels) of the optical density against camera noise, inside the "
                        f"mask; 0: none (default {d.smoothing_px:g})")
    p.add_argument("--no-interreflection-correction", dest="interreflection_correction", action="store_false",
                   default=d.interreflection_correction,
                   help="layered: invert each pixel to the nearest point of the model's surface instead of leaving "
                        "out the density's shift along the albedo that interreflection in wrinkles causes; ica / "
                        "fixed: keep that colour shift in the maps (both corrected by default)")
    p.add_argument("--calibration", type=Path, default=None, metavar="CAL.json",
                   help="calibration whose ColorChecker matrix corrects the albedo (default: the reconstruction's)")
    p.add_argument("--keep-rejected", action="store_true",
                   help="keep pixels where PS rejected a shadowed or saturated observation (left out by default)")
    p.add_argument("--overwrite", action="store_true", help="replace a previous pigmentation output folder")


def run(args) -> int:
    import sys

    from ...errors import InputNotFoundError
    from ...pigmentation.workflow import (PigmentationSettings, check_pigmentation_output, run_pigmentation,
                                          statistics_table, write_pigmentation)

    say = (lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    if not Path(args.path).exists():
        raise InputNotFoundError(f"{args.path}: no such reconstruction folder")
    out = check_pigmentation_output(args.output, overwrite=args.overwrite, inputs=[args.path])
    settings = PigmentationSettings(method=args.method, threshold_sd=args.threshold_sd,
                                    exclude_rejected=not args.keep_rejected, smoothing_px=args.smoothing_px,
                                    interreflection_correction=args.interreflection_correction)
    say(f"pigmentation ({args.method}) of {args.path}")
    result = run_pigmentation(args.path, settings, rois=args.roi, calibration=args.calibration)
    for note in result.notes:
        print(f"skinps: warning: {note}", file=sys.stderr)
    write_pigmentation(result, out, overwrite=args.overwrite, inputs=[args.path])
    say(f"reference: {result.reference}; comparable across acquisitions: "
        + "; ".join(f"{c} {', '.join(v)}" for c, v in result.comparable_statistics.items()))
    for line in statistics_table(result):
        print(line)
    print(f"wrote {out}")
    return 0
