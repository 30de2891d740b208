"""``skinps polarisation ACQ -o DIR``: specular/diffuse separation, DOP maps, Umov tables, shape from specular.

Output folder (written into a temporary folder beside DIR and renamed into place, so a failure leaves nothing)::

    DIR/specular.skinps.tif   DIR/diffuse.skinps.tif     separated acquisitions (float32, one image per light)
    DIR/dop_<channel>.tif     (K, H, W) float32 degree of polarisation per light, NaN where invalid
    DIR/umov_table.csv/.md    P mean/SD per light (phase angle), region and channel (thesis Tables 5.1–5.2)
    DIR/report.json           invalid fractions, Umov fits P ≈ a/albedo + b, options, versions
    DIR/height_<channel>.tif  DIR/normals_<channel>.npy  with --shape-from-specular
"""

from __future__ import annotations

import argparse
from pathlib import Path

SPECULAR_MODEL_CHOICES = ("torrance_sparrow", "ward", "ward_anisotropic", "phong", "blinn_phong")
#: Below this R² the per-pixel fit P ≈ a/albedo + b is reported as weak.
UMOV_WEAK_R2 = 0.2


def _roi(text: str) -> tuple[str, tuple[float, float, float, float]]:
    """``NAME=rect:r0,c0,r1,c1`` (mm, row first, as ``skinps measure --roi``) or ``NAME=X0,Y0,X1,Y1`` (mm, x
    first) → ``(name, (x0, y0, x1, y1))``."""
    form = "expected NAME=rect:r0,c0,r1,c1 (mm, row first, as skinps measure) or NAME=X0,Y0,X1,Y1 (mm, x first)"
    try:
        name, coords = text.split("=", 1)
        rowfirst = coords.lower().startswith("rect:")
        box = tuple(float(v) for v in (coords[5:] if rowfirst else coords).split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--roi {text!r}: {form}") from None
    if len(box) == 4 and rowfirst:
        box = (box[1], box[0], box[3], box[2])
    if len(box) != 4 or not name or box[2] <= box[0] or box[3] <= box[1]:
        raise argparse.ArgumentTypeError(f"--roi {text!r}: {form}, the second corner below and right of the first")
    return name, box


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("polarisation", help="separate specular/diffuse light, DOP maps, Umov tables, "
                                                   "shape from specular (parallel + crossed analyser images)")
    p.add_argument("path", type=Path, help="acquisition with 'parallel' and 'crossed' images per light")
    p.add_argument("-o", "--output", type=Path, required=True, help="output folder (new or empty)")
    p.add_argument("--channel", action="append", dest="channels", default=None,
                   help="stored channel to analyse (repeatable; default all)")
    p.add_argument("--roi", action="append", type=_roi, default=None, metavar="NAME=rect:r0,c0,r1,c1",
                   help="named rectangle for the Umov table, mm from the top-left corner: rect:r0,c0,r1,c1 (row "
                        "first, as skinps measure) or X0,Y0,X1,Y1 (x first) (repeatable; default the whole image)")
    p.add_argument("--shape-from-specular", action="store_true", help="recover normals and height from the "
                                                                      "specular images (thesis §5.6)")
    p.add_argument("--model", choices=SPECULAR_MODEL_CHOICES, default="torrance_sparrow",
                   help="specular model for --shape-from-specular (default torrance_sparrow)")
    p.add_argument("--specular-table", type=Path, metavar="CSV",
                   help="Torrance–Sparrow lobes by skin type (skinps specular-table builds one from your fits); "
                        "default: the built-in one-row table ('any': the renderer's lobe, not a skin measurement)")
    p.add_argument("--skin-type", default=None,
                   help="row of --specular-table to use (the built-in table has only 'any'); or --fit-specular")
    p.add_argument("--fit-specular", action="store_true",
                   help="fit rho_s and m of the Torrance–Sparrow lobe to these images first (near-flat skin)")
    p.add_argument("--lights", choices=("all", "max"), default="all",
                   help="residual over all lights (default) or the brightest specular light only (thesis)")
    p.add_argument("--integrator", choices=("dct", "fft", "lsq"), default="dct", help="normal integration")
    p.add_argument("--overwrite", action="store_true", help="replace a previous polarisation output folder")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")


def _masks(rois, shape, pixel_size_mm):
    import numpy as np

    if not rois:
        return None
    if not pixel_size_mm:
        raise ValueError("--roi is in mm but the acquisition has no pixel size; set it first (skinps convert)")
    H, W = shape
    out = {}
    for name, (x0, y0, x1, y1) in rois:
        c0, r0 = int(round(x0 / pixel_size_mm)), int(round(y0 / pixel_size_mm))
        c1, r1 = int(round(x1 / pixel_size_mm)), int(round(y1 / pixel_size_mm))
        if c0 < 0 or r0 < 0 or c1 > W or r1 > H or c1 <= c0 or r1 <= r0:
            raise ValueError(f"--roi {name}: rectangle {(x0, y0, x1, y1)} mm is outside the "
                             f"{W * pixel_size_mm:.2f} × {H * pixel_size_mm:.2f} mm image")
        m = np.zeros(shape, bool)
        m[r0:r1, c0:c1] = True
        out[name] = m
    return out


def _not_a_polarisation_output(folder: Path) -> str | None:
    import json

    try:
        ours = json.loads((folder / "report.json").read_text()).get("command") == "skinps polarisation"
    except (OSError, ValueError):
        ours = False
    return None if ours else "no 'skinps polarisation' report.json in it"


def _check_output(out: Path, overwrite: bool, inputs) -> None:
    from ...io.output import check_output_folder

    check_output_folder(out, overwrite=overwrite, inputs=inputs, not_ours=_not_a_polarisation_output,
                        what="'skinps polarisation'")


def run(args) -> int:
    import dataclasses
    import json
    import shutil
    import sys
    import tempfile

    import numpy as np
    import tifffile

    from ... import __version__
    from ...io.native import load_acquisition, write_acquisition, write_height_tiff
    from ...polarisation.separation import separate_acquisition
    from ...io.output import move_into_place
    from ...polarisation.umov import dop_table, umov_fit, write_dop_table

    say = (lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    out = Path(args.output)
    _check_output(out, args.overwrite, [args.path])
    _check_specular_options(args)
    if not out.parent.resolve().is_dir():
        raise FileNotFoundError(f"folder {out.parent} does not exist")
    say(f"reading {args.path}")
    acq = load_acquisition(args.path)
    channels = "all" if not args.channels else list(dict.fromkeys(args.channels))
    rois = _masks(args.roi, acq.shape, acq.pixel_size_mm)
    say("separating specular and diffuse light (thesis eq. 5.1)")
    sep = separate_acquisition(acq, channels=channels)
    report = {"command": "skinps polarisation", "software": {"napari-skinps": __version__},
              "source": str(args.path), "channels": list(sep.channels), "pairs": [list(p) for p in sep.pairs],
              "invalid_fractions": sep.fractions}
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".part", dir=out.parent.resolve()))
    try:
        write_acquisition(sep.specular_acquisition(), tmp / "specular.skinps.tif")
        write_acquisition(sep.diffuse_acquisition(), tmp / "diffuse.skinps.tif")
        for c, ch in enumerate(sep.channels):
            tifffile.imwrite(tmp / f"dop_{ch}.tif", sep.dop[..., c], photometric="minisblack",
                             metadata={"quantity": "degree of polarisation", "channel": ch})
        rows = dop_table(sep, rois=rois)
        write_dop_table(rows, tmp, title=f"Umov table: {Path(args.path).name}")
        say("fitting P = a/albedo + b per channel")
        mask = None if rois is None else np.any(list(rois.values()), axis=0)
        report["umov_fit"] = {ch: dataclasses.asdict(f) for ch, f in umov_fit(sep, mask=mask).items()}
        if args.shape_from_specular:
            report["shape_from_specular"] = _shape(sep, acq, args, tmp, say, write_height_tiff)
        (tmp / "report.json").write_text(json.dumps(report, indent=2, default=float), encoding="utf-8")
        move_into_place(tmp, out)  # a previous output is kept until the new one is in place
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    for ch, f in report["umov_fit"].items():
        say(f"{ch}: mean P {f['mean_dop']:.3f}, P ≈ {f['a']:.4g}/albedo + {f['b']:.4f} (R² {f['r2']:.3f})"
            + ("  — weak: the albedo varies too little over these pixels to show the Umov relation; compare "
               "regions or subjects (the table)" if not f["r2"] >= UMOV_WEAK_R2 else ""))
    print(f"wrote {out.resolve()}")
    return 0


def _check_specular_options(args) -> None:
    """Refuse inconsistent lobe options before any work (the table and skin type are read here once)."""
    from ...polarisation.skin_specular import read_specular_table, skin_specular_params

    chosen = args.specular_table is not None or args.skin_type is not None
    if chosen and not args.shape_from_specular:
        raise ValueError("--specular-table and --skin-type choose the lobe of --shape-from-specular; add it")
    if chosen and args.fit_specular:
        raise ValueError("--fit-specular fits the lobe to these images; it replaces --specular-table/--skin-type")
    if chosen and args.model != "torrance_sparrow":
        raise ValueError("--specular-table and --skin-type give Torrance–Sparrow lobes; use --model torrance_sparrow")
    if args.shape_from_specular and args.model == "torrance_sparrow" and not args.fit_specular:
        skin_specular_params(args.skin_type, table=read_specular_table(args.specular_table)
                             if args.specular_table else None)


def _shape(sep, acq, args, tmp: Path, say, write_height_tiff) -> dict:
    import numpy as np

    from ...reflectance import reflectance_model
    from ...polarisation.skin_specular import read_specular_table, specular_lobe
    from ...polarisation.specular_shape import shape_from_specular, specular_height

    table = read_specular_table(args.specular_table) if args.specular_table else None
    info = {"model": args.model, "lights": args.lights, "integrator": args.integrator, "channels": {},
            "specular_table": str(args.specular_table) if args.specular_table else None, "skin_type": args.skin_type}
    for c, ch in enumerate(sep.channels):
        S, D = sep.specular[..., c], sep.diffuse[..., c]
        fit_scale = True
        if args.model == "torrance_sparrow":
            try:
                params, fit = specular_lobe(S, sep.light_dirs, diffuse=D, mask=acq.mask, fit=args.fit_specular,
                                            skin_type=args.skin_type, table=table)
            except ValueError as exc:  # a failed fit is not used; nothing is written
                raise ValueError(f"{args.path}, {ch} channel: {exc}") from None
            if fit is not None:
                fit_scale = False
                say(f"{ch}: fitted lobe rho_s {params.rho_s:.4g}, m {params.m:.3f} (R² {fit.r2:.2f})")
                info["channels"].setdefault(ch, {})["fit"] = {"rho_s": params.rho_s, "m": params.m,
                                                              "eta": params.eta, "relative_rmse": fit.relative_rmse,
                                                              "r2": fit.r2, "success": fit.success}
        else:
            if args.fit_specular:
                raise ValueError("--fit-specular fits the Torrance–Sparrow lobe; use --model torrance_sparrow")
            params = reflectance_model(args.model).params_type()
        say(f"{ch}: shape from specular ({args.model})")
        res = shape_from_specular(S, D, sep.light_dirs, model=args.model, params=params, mask=acq.mask,
                                  lights=args.lights, fit_scale=fit_scale)
        height = specular_height(res, pixel_size_mm=acq.pixel_size_mm, method=args.integrator)
        write_height_tiff(tmp / f"height_{ch}.tif", height, pixel_size_mm=acq.pixel_size_mm,
                          extra={"method": f"shape from specular ({args.model})", "channel": ch})
        np.save(tmp / f"normals_{ch}.npy", res.normals)
        info["channels"].setdefault(ch, {}).update(
            {"model_scale": res.scale, "specular_evidence_fraction": float(res.evidence[res.mask].mean()),
             "median_residual": float(np.nanmedian(res.residual))})
    return info
