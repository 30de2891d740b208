"""``skinps validate``: accuracy of a reconstruction against a reference device's height map (thesis §4.7.1).

    skinps validate RECON_DIR REFERENCE -o DIR [--channel red ...] [--corrected NAME=FILE ...] [--markers FILE]
    skinps validate --study MANIFEST.csv -o DIR

Single mode writes ``validation.csv``, ``validation.md``, ``registration.json`` and ``errors/*.tif``; study mode
writes ``study_subjects.csv``, ``study_summary.csv``, ``study_tables.md`` and ``registrations.json`` (mean and SD
per group × method × channel). The work is :mod:`napari_skinps.validation.workflow`, the same as the Validation
dock's. See docs/validation.md.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ...acquisition import CHANNELS, DERIVED_GREY
from ...errors import UsageError


def add_parser(subparsers) -> None:
    from ...validation.workflow import COARSE_CHOICES, ICP_CHOICES, ValidationSettings
    from ..app import add_mm_option, add_provenance_option, quiet_parent

    from ...io.imagefile import HEIGHT_UNITS

    defaults = ValidationSettings()

    p = subparsers.add_parser("validate", help="compare heights with a reference device (register, RMS, l2-norm)",
                              description=__doc__.split("\n\n")[0], parents=[quiet_parent()])
    p.add_argument("path", type=Path, nargs="?", metavar="RECON_DIR", help="reconstruction output folder")
    p.add_argument("reference", type=Path, nargs="?", metavar="REFERENCE",
                   help="reference height map (.tif from skinps, .x3p, or .npy with --reference-pixel-size-mm)")
    p.add_argument("--study", type=Path, metavar="MANIFEST", help="CSV manifest: subject_id,group,recon_dir,reference")
    p.add_argument("-o", "--output", type=Path, required=True, help="output folder")
    p.add_argument("--channel", action="append", dest="channels", choices=(*CHANNELS, DERIVED_GREY),
                   help="PS channel to compare (repeatable; default: all in the folder)")
    p.add_argument("--method", action="append", dest="methods", metavar="NAME",
                   help="methods to compare: 'ps' (the channel heights) and/or names given with --corrected "
                        "(repeatable; default: all)")
    p.add_argument("--corrected", action="append", default=[], metavar="NAME=FILE",
                   help="a corrected height TIFF on the reconstruction's grid, compared as method NAME")
    p.add_argument("--markers", type=Path, metavar="FILE",
                   help="marker pairs CSV (ref_row_mm,ref_col_mm,our_row_mm,our_col_mm): coarse step by markers")
    add_mm_option(p, "--reference-pixel-size-mm", help="reference pixel size, mm (default: the file's)")
    p.add_argument("--coarse", choices=COARSE_CHOICES, default=defaults.coarse,
                   help="coarse registration without markers: logpolar (fast spectral estimate), sweep (every "
                        "angle), auto (default: logpolar, then sweep if no clear match)")
    p.add_argument("--icp", choices=ICP_CHOICES, default=defaults.icp,
                   help=f"ICP variant (default {defaults.icp}; point_to_point is rigid)")
    p.add_argument("--height-unit", choices=HEIGHT_UNITS, default=None,
                   help="unit of a plain reference TIFF's heights that carries none (a profilometer export)")
    p.add_argument("--rigid", action="store_true", help="ICP without lateral scale (6 degrees of freedom)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    add_provenance_option(p)


def _corrected(items) -> dict:
    out = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise UsageError(f"--corrected {item!r}: expected NAME=FILE")
        out[name] = Path(path)
    return out


#: How this command spells the settings a library error names (validation.errors.message_for).
SETTING_FLAGS = {"reference_pixel_size_mm": "--reference-pixel-size-mm MM", "reference_height_unit": "--height-unit"}
#: ... in study mode, where a manifest column can supply it too.
STUDY_SETTING_FLAGS = {"reference_pixel_size_mm": "--reference-pixel-size-mm MM (or a reference_pixel_size_mm "
                                                  "column in the manifest)"}


def run(args) -> int:
    from ...validation.errors import message_for
    from ...validation.metrics import ValidationError

    try:
        return _run(args)
    except ValidationError as exc:
        if exc.setting is None:
            raise
        flags = STUDY_SETTING_FLAGS if args.study is not None else SETTING_FLAGS
        raise ValidationError(message_for(exc, flags)) from None


def _run(args) -> int:
    from ...validation.reference import ValidationTable
    from ...validation.reference_io import check_output_dir, read_manifest, write_study, write_subject_validation
    from ...validation.workflow import ValidationSettings, run_study, validate_folder
    from ..app import Progress

    settings = ValidationSettings(reference_pixel_size_mm=args.reference_pixel_size_mm, coarse=args.coarse,
                                  icp=args.icp, with_scale=not args.rigid, channels=args.channels,
                                  reference_height_unit=args.height_unit)
    progress = Progress(args.quiet)
    corrected = _corrected(args.corrected)
    inputs = [x for x in (args.path, args.reference, args.study, args.markers) if x is not None]
    inputs += list(corrected.values())
    if args.study is not None:  # the manifest's recon folders and references are inputs too
        if args.path is not None or args.reference is not None:
            raise UsageError("--study takes no RECON_DIR / REFERENCE arguments (they come from the manifest)")
        inputs += [q for e in read_manifest(args.study) for q in (e.recon_dir, e.reference)]
    check_output_dir(args.output, overwrite=args.overwrite, inputs=inputs)  # before minutes of work, not after
    if args.study is not None:
        table, results = run_study(args.study, settings=settings, progress=progress)
        write_study(table, results, args.output, overwrite=args.overwrite, inputs=inputs)
        print(table.to_markdown())
        print(f"wrote {args.output}", file=sys.stderr)
        return 0
    if args.path is None or args.reference is None:
        raise UsageError("give RECON_DIR and REFERENCE, or --study MANIFEST.csv")
    methods = args.methods or ["ps", *corrected]
    unknown = [m for m in methods if m != "ps" and m not in corrected]
    if unknown:
        raise UsageError(f"--method {', '.join(unknown)}: unknown; valid: ps, "
                         f"{', '.join(corrected) or '(none: add --corrected NAME=FILE)'}")
    result = validate_folder(args.path, args.reference, settings=settings, include_ps="ps" in methods,
                             corrected={m: corrected[m] for m in methods if m != "ps"}, markers=args.markers,
                             progress=progress)
    from ...io.privacy import export_path  # the export policy: file names, not the user's absolute paths

    keep = {"include_provenance": args.include_provenance}
    source = {"recon_dir": export_path(args.path, **keep), "reference": export_path(args.reference, **keep)}
    write_subject_validation(result, args.output, overwrite=args.overwrite, source=source, inputs=inputs)
    print(ValidationTable(tuple(result.rows())).to_markdown())
    reg = result.registration
    print(f"registration: rotation {reg.rotation_deg:.3f}°, scale {reg.scale:.4f}, shift "
          f"({reg.shift_mm[0]:.3f}, {reg.shift_mm[1]:.3f}) mm, ICP {reg.iterations} iterations, RMS "
          f"{reg.rms_mm * 1000:.2f} µm; wrote {args.output}", file=sys.stderr)
    return 0
