"""``skinps polarisation ACQ -o DIR``: specular/diffuse separation, DOP maps, Umov tables, shape from specular.

A thin shell over :mod:`napari_skinps.polarisation.workflow` (the dock runs the same functions). Output folder
(written into a temporary folder beside DIR and renamed into place, so a failure leaves nothing)::

    DIR/specular.skinps.tif   DIR/diffuse.skinps.tif     separated acquisitions (float32, one image per light)
    DIR/dop_<channel>.tif     (K, H, W) float32 degree of polarisation per light, NaN where invalid
    DIR/umov_table.csv/.md    P mean/SD per light (phase angle), region and channel (thesis Tables 5.1–5.2)
    DIR/report.json           invalid fractions, Umov fits P ≈ a/albedo + b, ROIs, options, versions
    DIR/height_<channel>.tif  DIR/normals_<channel>.npy  with --shape-from-specular

ROIs are those of every command (:func:`napari_skinps.roi.parse_roi_spec`): ``NAME=rect:r0,c0,r1,c1`` in mm,
row first, or a JSON file of rectangles and polygons.
"""

from __future__ import annotations

from pathlib import Path

from ...errors import InputNotFoundError


def add_parser(subparsers) -> None:
    from ...polarisation.specular_shape import LIGHT_MODES, SPECULAR_MODELS
    from ...polarisation.workflow import PolarisationSettings
    from ...reconstruction.integration import INTEGRATORS
    from ..app import add_mm_option, quiet_parent

    d = PolarisationSettings()
    p = subparsers.add_parser("polarisation", help="separate specular/diffuse light, DOP maps, Umov tables, "
                                                   "shape from specular (parallel + crossed analyser images)",
                              parents=[quiet_parent()])
    p.add_argument("path", type=Path, help="acquisition with 'parallel' and 'crossed' images per light")
    p.add_argument("-o", "--output", type=Path, required=True, help="output folder (new or empty)")
    p.add_argument("--channel", action="append", dest="channels", default=None,
                   help="stored channel to analyse (repeatable; default all)")
    p.add_argument("--roi", action="append", default=None, metavar="NAME=rect:r0,c0,r1,c1",
                   help="named region of the Umov table: rect:r0,c0,r1,c1 in mm from the top-left corner, row "
                        "first (as skinps measure), or a JSON file of ROIs (repeatable; default the whole image)")
    p.add_argument("--shape-from-specular", action="store_true", help="recover normals and height from the "
                                                                      "specular images (thesis §5.6)")
    p.add_argument("--model", choices=SPECULAR_MODELS, default=d.model,
                   help=f"specular model for --shape-from-specular (default {d.model})")
    p.add_argument("--specular-table", type=Path, metavar="CSV",
                   help="Torrance–Sparrow lobes by skin type (skinps specular-table builds one from your fits); "
                        "default: the built-in one-row table ('any': the renderer's lobe, not a skin measurement)")
    p.add_argument("--skin-type", default=None,
                   help="row of --specular-table to use (the built-in table has only 'any'); or --fit-specular")
    p.add_argument("--fit-specular", action="store_true",
                   help="fit rho_s and m of the Torrance–Sparrow lobe to these images first (near-flat skin)")
    p.add_argument("--lights", choices=LIGHT_MODES, default=d.lights,
                   help=f"residual over all lights or the brightest specular light only (thesis) (default "
                        f"{d.lights})")
    p.add_argument("--integrator", choices=sorted(INTEGRATORS), default=d.integrator,
                   help=f"normal integration (default {d.integrator})")
    add_mm_option(p, "--pixel-size-mm", help="set / override the pixel size (mm; ROIs in mm need one)")
    p.add_argument("--overwrite", action="store_true", help="replace a previous polarisation output folder")


def settings_from_args(args):
    """:class:`~napari_skinps.polarisation.workflow.PolarisationSettings` of the options; contradictory options
    raise :class:`~napari_skinps.errors.UsageError` (before any work)."""
    from ...errors import UsageError
    from ...polarisation.workflow import PolarisationSettings

    chosen = args.specular_table is not None or args.skin_type is not None
    if chosen and not args.shape_from_specular:
        raise UsageError("--specular-table and --skin-type choose the lobe of --shape-from-specular; add it")
    if chosen and args.fit_specular:
        raise UsageError("--fit-specular fits the lobe to these images; it replaces --specular-table/--skin-type")
    if (chosen or args.fit_specular) and args.model != "torrance_sparrow":
        raise UsageError("--specular-table, --skin-type and --fit-specular give Torrance–Sparrow lobes; use "
                         "--model torrance_sparrow")
    lobe = "fit" if args.fit_specular else "table" if chosen else "default"
    return PolarisationSettings(channels=tuple(args.channels) if args.channels else "all",
                                shape_from_specular=args.shape_from_specular, model=args.model, lobe=lobe,
                                specular_table=args.specular_table, skin_type=args.skin_type, lights=args.lights,
                                integrator=args.integrator)


def run(args) -> int:
    import sys

    from ...io.native import load_acquisition
    from ...polarisation.workflow import (check_polarisation_output, run_polarisation, umov_summary,
                                          write_polarisation)
    from ...roi import parse_roi_spec

    say = (lambda m, f=0.0: None) if args.quiet else (lambda m, f=0.0: print(m, file=sys.stderr, flush=True))
    out = Path(args.output)
    check_polarisation_output(out, overwrite=args.overwrite, source=args.path)
    settings = settings_from_args(args)
    if not out.parent.resolve().is_dir():
        raise InputNotFoundError(f"folder {out.parent} does not exist")
    say(f"reading {args.path}")
    acq = load_acquisition(args.path)
    if args.pixel_size_mm is not None:
        acq = acq.with_pixel_size(args.pixel_size_mm)
    rois = [r for spec in args.roi or () for r in parse_roi_spec(spec, pixel_size_mm=acq.pixel_size_mm)]
    result = run_polarisation(acq, settings, rois=rois, progress=say)
    for warning in result.roi_warnings:
        print(f"skinps: warning: {warning}", file=sys.stderr)
    write_polarisation(result, out, source=args.path, overwrite=args.overwrite)
    for line in umov_summary(result.umov):
        say(line)
    print(f"wrote {out.resolve()}")
    return 0
