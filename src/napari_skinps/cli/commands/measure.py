"""``skinps measure``: areal parameters, fractal dimension and wrinkles per ROI -> report CSV + JSON.

Input: a height TIFF (``io.write_height_tiff``, e.g. ``<output>/<channel>/height.tif``), an X3P file, or a
reconstruction output folder (``--channel`` picks the channel; default red, else the first one). The folder's
mask and acquisition metadata (subject ID, site, date) are used.

Example::

    skinps measure out/ --channel red --roi rect:5,5,30,30 --cutoff 2.5 --short-cutoff 0.08 --form plane \\
        --segment watershed -o study/S017_forehead.csv
"""

from __future__ import annotations

from pathlib import Path

SEGMENT_CHOICES = ("watershed", "sato", "frangi", "meijering", "none")  # kept equal to the registry by a test
FORM_CHOICES = ("none", "plane", "polynomial")


def add_parser(subparsers):
    p = subparsers.add_parser("measure", help="measure ISO 25178 parameters and wrinkles per ROI; write CSV + JSON")
    p.add_argument("path", type=Path, metavar="HEIGHT_OR_RESULT_DIR",
                   help="height TIFF, X3P file, or reconstruction output folder")
    p.add_argument("-o", "--output", type=Path, required=True,
                   help="report CSV (…/NAME.csv); NAME.json and NAME_wrinkles.csv are written beside it")
    p.add_argument("--channel", default=None, help="channel of a reconstruction folder (default: red or the first)")
    p.add_argument("--roi", action="append", default=None, metavar="SPEC",
                   help="ROI: 'rect:r0,c0,r1,c1' (mm, row/col of two corners) or a JSON file (repeatable; "
                        "default: the whole map)")
    p.add_argument("--cutoff", type=float, default=None, metavar="MM", help="λc L-filter cut-off in mm (high-pass)")
    p.add_argument("--short-cutoff", type=float, default=None, metavar="MM",
                   help="λs S-filter cut-off in mm (low-pass)")
    p.add_argument("--form", choices=FORM_CHOICES, default="plane", help="form removal (default plane)")
    p.add_argument("--form-degree", type=int, default=2, help="degree for --form polynomial (default 2)")
    p.add_argument("--segment", choices=SEGMENT_CHOICES, default="watershed",
                   help="wrinkle segmentation method (default watershed; none = no wrinkle numbers)")
    p.add_argument("--membership", choices=("centroid", "overlap"), default="centroid",
                   help="wrinkle belongs to an ROI by its centroid (default) or by >= 50 %% pixel overlap")
    p.add_argument("--pixel-size-mm", type=float, default=None, help="set / override the pixel size (mm)")
    p.add_argument("--x3p", type=Path, default=None, metavar="FILE", help="also write the heights as ISO 25178-72 X3P")
    p.add_argument("--mesh", type=Path, default=None, metavar="FILE.ply|.stl", help="also write a mesh of the heights")
    p.add_argument("--mesh-step", type=int, default=1, help="take every N-th pixel for the mesh (default 1)")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")


def _load(path: Path, channel: str | None):
    """``(height, pixel_size_mm, unit, mask, metadata dict, description)`` of any supported input; ``unit`` is
    "mm", or "px" for maps reconstructed without a pixel size (heights in pixel units)."""
    if path.is_dir():
        from ...io import results

        rec = results.read_reconstruction(path)
        ch = channel or ("red" if "red" in rec.channels else rec.channels[0])
        if ch not in rec.heights:
            raise ValueError(f"{path}: no channel {ch!r}; it has {', '.join(rec.channels)}")
        unit = "mm" if rec.pixel_size_mm else "px"
        return (rec.heights[ch], rec.pixel_size_mm, unit, rec.masks[ch], rec.metadata.to_dict(),
                f"{path.name} [{ch}]")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file or folder")
    if channel is not None:
        raise ValueError(f"--channel applies to reconstruction folders, not to the file {path}")
    if path.suffix.lower() == ".x3p":
        from ...io.x3p import read_x3p

        h, px, md = read_x3p(path)
        return h, px, "mm", None, md, path.name
    if path.suffix.lower() in (".tif", ".tiff"):
        from ...io.native import read_height_tiff

        h, px, unit = read_height_tiff(path)
        if unit not in ("mm", "px"):
            raise ValueError(f"{path}: heights are in {unit!r}; expected mm (or px without a pixel size)")
        return h, px, unit, None, {}, path.name
    raise ValueError(f"{path}: unsupported input (expected a height .tif, an .x3p file or a reconstruction folder)")


def run(args) -> int:
    import contextlib
    import os
    import tempfile

    import numpy as np

    from ...io.native import atomic_write
    from ...roughness.measurement import MeasurementSettings, measure
    from ...io.report import output_paths, write_report
    from ...roi import parse_roi_spec

    height, px, unit, mask, meta, desc = _load(args.path, args.channel)
    if args.pixel_size_mm is not None:
        if unit == "px":  # heights integrated in pixel units: the pixel size scales them to mm as well
            height = height * args.pixel_size_mm
        px = args.pixel_size_mm
    if px is None:
        raise ValueError(f"{args.path}: the height map has no pixel size; pass --pixel-size-mm")
    # check every output before computing, so a run that would fail at the end does not waste minutes
    report_paths = output_paths(args.output)
    extra = {"x3p": args.x3p, "mesh": args.mesh}
    targets = [*report_paths.values(), *(p for p in extra.values() if p is not None)]
    if args.mesh is not None and args.mesh.suffix.lower() not in (".ply", ".stl"):
        raise ValueError(f"--mesh {args.mesh}: the file must end in .ply or .stl")
    if args.mesh_step < 1:
        raise ValueError(f"--mesh-step {args.mesh_step}: must be a positive integer (every N-th pixel)")
    resolved = [p.resolve() for p in targets]
    if len(set(resolved)) != len(resolved):
        raise ValueError(f"outputs {', '.join(map(str, targets))}: two of them are the same file")
    if args.path.resolve() in resolved:
        raise ValueError(f"{args.path}: an output would replace the input; choose another output name")
    missing = sorted({str(p.parent) for p in targets if not p.parent.is_dir()})
    if missing:
        raise FileNotFoundError(f"output folder(s) {', '.join(missing)} do not exist")
    if not args.overwrite:
        existing = [str(p) for p in targets if p.exists()]
        if existing:
            raise FileExistsError(f"{', '.join(existing)} exist(s); pass --overwrite to replace")
    rois = None
    if args.roi:
        rois = [r for spec in args.roi for r in parse_roi_spec(spec, pixel_size_mm=px)]
    settings = MeasurementSettings(form=args.form, form_degree=args.form_degree, short_cutoff_mm=args.short_cutoff,
                                   cutoff_mm=args.cutoff, segmentation=args.segment, membership=args.membership)
    rep = measure(height, pixel_size_mm=px, rois=rois, settings=settings, mask=mask, metadata=meta)
    mesh = None
    if args.mesh is not None:  # built before anything is written: a failure here leaves no output
        from ...io.x3p import height_to_mesh

        mesh = height_to_mesh(height, pixel_size_mm=px, mask=mask, step=args.mesh_step)

    # every output is first written to a temporary beside its target (io.atomic_write); all of them are moved
    # into place only when every one was written, so a failing writer (full disk, bad data) leaves none behind
    finals = dict(report_paths)
    if rep.labels is None:  # write_report writes no wrinkle table then
        del finals["wrinkles"]
    finals.update({k: p for k, p in extra.items() if p is not None})
    with contextlib.ExitStack() as stack:
        tmps = {k: stack.enter_context(atomic_write(p, overwrite=args.overwrite)) for k, p in finals.items()}
        # write_report names its files after the CSV: write them into a staging folder, then into the temporaries
        stage = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix=".skinps-measure.",
                                                                     dir=args.output.parent)))
        for k, staged in write_report(rep, stage / args.output.name, source=desc).items():
            os.replace(staged, tmps[k])
        if args.x3p is not None:
            from ...io.x3p import write_x3p
            from ...io.report import METADATA_FIELDS

            md = {k: meta[k] for k in METADATA_FIELDS if meta.get(k)}
            write_x3p(tmps["x3p"], height, pixel_size_mm=px, mask=mask, metadata=md, overwrite=True)
        if mesh is not None:
            from ...io.x3p import write_ply, write_stl

            writer = write_ply if args.mesh.suffix.lower() == ".ply" else write_stl
            writer(tmps["mesh"], *mesh, overwrite=True)
    for w in rep.warnings:
        print(f"warning: {w}")
    for r in rep.rois:
        line = f"{r.name}: {r['area']:.3g} mm², Sa {1000 * r.values.get('Sa', np.nan):.4g} µm, " \
               f"Sq {1000 * r.values.get('Sq', np.nan):.4g} µm"
        if "wrinkle_count" in r.values:
            line += f", {int(r['wrinkle_count'])} wrinkle(s), {r['wrinkle_area_fraction']:.3g} % area"
        print(line)
    print("wrote " + ", ".join(str(p) for p in finals.values()))
    return 0
