"""``skinps measure``: areal parameters, fractal dimension and wrinkles per ROI -> report CSV + JSON.

Input: a height TIFF (``io.native.write_height_tiff``, e.g. ``<output>/<channel>/height.tif``), an X3P file, or a
reconstruction output folder (``--channel`` picks the channel; default the least biased one, blue > green > white >
red, as :func:`napari_skinps.interreflection.recommend.recommended_channel` and the dock choose). The folder's
mask and acquisition metadata (subject ID, site, date) are used. The work is
:func:`napari_skinps.roughness.workflow.run_measurement`, the same as the "Wrinkles & roughness" dock's.

Example::

    skinps measure out/ --channel red --roi rect:5,5,30,30 --cutoff 2.5 --short-cutoff 0.08 --form plane \\
        --segment watershed -o study/S017_forehead.csv
"""

from __future__ import annotations

from pathlib import Path


def add_parser(subparsers):
    # settings only (light): the measurement itself (scikit-image, via the segmentation) is imported by run()
    from ...roughness.settings import FORM_CHOICES, MEMBERSHIP_RULES, SEGMENTATION_CHOICES, MeasurementSettings
    from ...io.imagefile import HEIGHT_UNITS
    from ..app import add_mm_option, add_provenance_option

    defaults = MeasurementSettings()

    p = subparsers.add_parser("measure", help="measure ISO 25178 parameters and wrinkles per ROI; write CSV + JSON")
    p.add_argument("path", type=Path, metavar="HEIGHT_OR_RESULT_DIR",
                   help="height TIFF, X3P file, or reconstruction output folder")
    p.add_argument("-o", "--output", type=Path, required=True,
                   help="report CSV (…/NAME.csv); NAME.json and NAME_wrinkles.csv are written beside it")
    p.add_argument("--channel", default=None, help="channel of a reconstruction folder (default: the least flattened by "
                        "interreflection, blue > green > white > red)")
    p.add_argument("--roi", action="append", default=None, metavar="SPEC",
                   help="ROI: '[NAME=]rect:r0,c0,r1,c1' (mm, row/col of two corners) or a JSON file (repeatable; "
                        "default: the whole map)")
    p.add_argument("--cutoff", type=float, default=defaults.cutoff_mm, metavar="MM",
                   help=f"λc L-filter cut-off in mm (high-pass; default {defaults.cutoff_mm:g} mm, ISO 4288 for "
                        f"skin; 0 = no L-filter)")
    p.add_argument("--short-cutoff", type=float, default=defaults.short_cutoff_mm, metavar="MM",
                   help="λs S-filter cut-off in mm (low-pass)")
    p.add_argument("--form", choices=FORM_CHOICES, default=defaults.form,
                   help=f"form removal (default {defaults.form})")
    p.add_argument("--form-degree", type=int, default=defaults.form_degree,
                   help=f"degree for --form polynomial (default {defaults.form_degree})")
    p.add_argument("--segment", choices=SEGMENTATION_CHOICES, default=defaults.segmentation,
                   help=f"wrinkle segmentation method (default {defaults.segmentation}; none = no wrinkle numbers)")
    p.add_argument("--membership", choices=sorted(MEMBERSHIP_RULES), default=defaults.membership,
                   help="wrinkle belongs to an ROI by its centroid (default) or by >= 50 %% pixel overlap")
    add_mm_option(p, "--pixel-size-mm", help="set / override the pixel size (mm)")
    p.add_argument("--height-unit", choices=HEIGHT_UNITS, default=None,
                   help="unit of the heights in a plain TIFF from another tool, which does not say it (required then)")
    p.add_argument("--x3p", type=Path, default=None, metavar="FILE", help="also write the heights as ISO 25178-72 X3P")
    p.add_argument("--mesh", type=Path, default=None, metavar="FILE.ply|.stl", help="also write a mesh of the heights")
    p.add_argument("--mesh-step", type=int, default=1, help="take every N-th pixel for the mesh (default 1)")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    add_provenance_option(p)


def run(args) -> int:
    import numpy as np

    from ...roughness.settings import MeasurementSettings
    from ...roughness.workflow import MeasurementOutputs, run_measurement

    settings = MeasurementSettings(form=args.form, form_degree=args.form_degree, short_cutoff_mm=args.short_cutoff,
                                   cutoff_mm=args.cutoff or None, segmentation=args.segment, membership=args.membership)
    outputs = MeasurementOutputs(report=args.output, x3p=args.x3p, mesh=args.mesh, mesh_step=args.mesh_step,
                                 overwrite=args.overwrite, include_provenance=args.include_provenance)
    done = run_measurement(args.path, settings, rois=args.roi, channel=args.channel,
                           pixel_size_mm=args.pixel_size_mm, outputs=outputs, height_unit=args.height_unit)
    rep = done.report
    for w in rep.warnings:
        print(f"warning: {w}")
    for r in rep.rois:
        line = f"{r.name}: {r['area']:.3g} mm², Sa {1000 * r.values.get('Sa', np.nan):.4g} µm, " \
               f"Sq {1000 * r.values.get('Sq', np.nan):.4g} µm"
        if "wrinkle_count" in r.values:
            line += f", {int(r['wrinkle_count'])} wrinkle(s), {r['wrinkle_area_fraction']:.3g} % area"
        print(line)
    print("wrote " + ", ".join(str(p) for p in done.written.values()))
    return 0
