"""``skinps calibrate STEP ... -c cal.json``: compute one calibration step and store it in a calibration file.

Steps (each runnable alone; each reads ``cal.json`` if it exists, replaces its own part and writes it back
atomically, recording what it was computed from):

chart IMAGE        ColorChecker → CCM (ΔE2000 table before/after); ``--corners`` when detection fails
exposure IMAGE     chart under each LED colour → exposure times that balance R, G, B on the neutral row
crosstalk R G B    white target under the red, green, blue LED alone → 3 × 3 mixing matrix
lights CHROME      chrome-sphere acquisition (with mask) → light directions; ``--matte`` → intensities
flatfield WHITE    flat white target acquisition (same lights) → gain maps
scale IMAGE        checkerboard (``--checkerboard 9x6 --square-mm 2``) or ruler (``--ruler R,C R,C --distance-mm``)
show               print the calibration
apply ACQ -o OUT   write a calibrated copy of an acquisition (.skinps.tif)
attach ACQ -o OUT  write a copy that refers to the calibration, so ``skinps reconstruct`` applies it
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "compute calibration steps (chart/CCM, exposures, crosstalk, lights, flat field, scale) into a file"


def _point(text: str) -> tuple[float, float]:
    try:
        r, c = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"point {text!r} must be ROW,COL in pixels, e.g. 120.5,88") from None
    return r, c


def _pattern(text: str) -> tuple[int, int]:
    try:
        a, b = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"pattern {text!r} must be COLSxROWS inner corners, e.g. 9x6") from None
    return a, b


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("calibrate", help=HELP, description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    steps = p.add_subparsers(dest="step", required=True, metavar="STEP")

    def step(name, help_):
        s = steps.add_parser(name, help=help_)
        s.add_argument("-c", "--calibration", type=Path, required=True, help="calibration file (.json)")
        s.add_argument("--device", default=None, help="rig identifier stored in the file")
        return s

    def chart_options(s):
        s.add_argument("image", type=Path, help="linear RGB image of the ColorChecker 24 (TIFF/PNG)")
        s.add_argument("--corners", type=_point, nargs=4, metavar="ROW,COL",
                       help="patch grid corners: top-left, top-right, bottom-right, bottom-left (default: detect)")
        s.add_argument("--margin", type=float, default=0.2, help="fraction of each patch cell left out (0.2)")
        s.add_argument("--black-level", type=float, default=0.0, help="subtracted from the image first")

    s = step("chart", "ColorChecker → colour-correction matrix and ΔE2000")
    chart_options(s)
    s.add_argument("--method", default="Cheung 2004", help="'Cheung 2004' (default), 'Finlayson 2015', 'Vandermonde'")
    s.add_argument("--terms", type=int, default=None, help="Cheung 2004 terms (default 3: the 3 × 3 matrix)")
    s.add_argument("--degree", type=int, default=None, help="Finlayson 2015 / Vandermonde degree")
    s.add_argument("--white-preservation", action="store_true", help="map the neutral exactly to neutral")
    s.add_argument("--exclude-saturated", action="store_true", help="leave saturated patches out of the fit")

    s = step("exposure", "chart under each LED colour → balanced exposure times")
    chart_options(s)
    s.add_argument("--exposure-ms", type=float, nargs=3, required=True, metavar=("R", "G", "B"),
                   help="exposure times the image was taken with, ms")
    s.add_argument("--reference-channel", default=None, help="channel kept at its exposure (default: strongest)")

    s = step("crosstalk", "white target under each LED colour alone → mixing matrix")
    s.add_argument("images", type=Path, nargs=3, metavar=("RED", "GREEN", "BLUE"),
                   help="RGB images of the white target under the red, green, blue LED alone")
    s.add_argument("--black-level", type=float, default=0.0)

    s = step("lights", "chrome sphere → light directions (matte sphere → intensities)")
    s.add_argument("chrome", type=Path, help="acquisition of the chrome sphere (with a mask)")
    s.add_argument("--matte", type=Path, help="acquisition of a matte sphere under the same lights (with a mask)")

    s = step("flatfield", "flat white target under each light → gain maps")
    s.add_argument("white", type=Path, help="acquisition of the flat white target (same lights and channels)")
    s.add_argument("--method", choices=("polynomial", "gaussian"), default="polynomial")
    s.add_argument("--degree", type=int, default=4, help="polynomial degree (4)")
    s.add_argument("--sigma-mm", type=float, default=None, help="gaussian σ, mm (needs the pixel size)")

    s = step("scale", "checkerboard or ruler → pixel size (mm)")
    s.add_argument("image", type=Path)
    s.add_argument("--checkerboard", type=_pattern, metavar="COLSxROWS", help="inner corners, e.g. 9x6")
    s.add_argument("--square-mm", type=float, help="checkerboard square side, mm")
    s.add_argument("--ruler", type=_point, nargs=2, metavar="ROW,COL", help="two points on a ruler")
    s.add_argument("--distance-mm", type=float, help="distance between the ruler points, mm")

    step("show", "print the calibration")

    for name, help_ in (("apply", "write a calibrated copy of an acquisition"),
                        ("attach", "write a copy of an acquisition that refers to the calibration")):
        s = step(name, help_)
        s.add_argument("acquisition", type=Path)
        s.add_argument("-o", "--output", type=Path, required=True, help="output .skinps.tif")
        s.add_argument("--overwrite", action="store_true")
        if name == "apply":
            s.add_argument("--colour-correction", action="store_true",
                           help="also apply the CCM (colour rendering; off for photometric stereo)")


# ---------------------------------------------------------------------------------------------- steps
def _read_rgb(path: Path, black_level: float = 0.0):
    import numpy as np

    from ...io.native import read_image  # TIFF via tifffile, PNG/JPEG at full bit depth

    img = read_image(path)
    if img.ndim != 3 or img.shape[2] < 3:
        raise ValueError(f"{path}: need an RGB image, got shape {img.shape}")
    return np.clip(img[..., :3].astype(np.float32) - np.float32(black_level), 0, None), img.dtype


def _saturation(dtype, black_level: float):
    import numpy as np

    return float(np.iinfo(dtype).max) - black_level if np.dtype(dtype).kind in "ui" else None


def _chart(args, cal):
    from ...calibration.colour_correction import calibrate_chart

    img, dtype = _read_rgb(args.image, args.black_level)
    options = {k: v for k, v in (("terms", args.terms), ("degree", args.degree)) if v is not None}
    res = calibrate_chart(img, corners=args.corners, margin=args.margin,
                          saturation_level=_saturation(dtype, args.black_level), method=args.method,
                          white_preservation=args.white_preservation, exclude_saturated=args.exclude_saturated,
                          **options)
    print(f"{'patch':24s} ΔE2000 before  after")
    for name, before, after in res.delta_e_table():
        print(f"{name:24s} {before:12.2f} {after:6.2f}")
    source = {"from": str(args.image), "corners_rc": res.corners.round(2).tolist(), "detected": res.detected,
              "margin": args.margin, "black_level": args.black_level}
    return cal.updated("chart", source, colour_correction=res.colour_correction)


def _exposure(args, cal):
    from ...calibration.exposure import balance_exposures
    from ...calibration.colour_checker import NEUTRAL_PATCHES, detect_chart, patch_statistics

    img, dtype = _read_rgb(args.image, args.black_level)
    corners = args.corners if args.corners is not None else detect_chart(img / max(float(img.max()), 1e-12))
    sat_level = _saturation(dtype, args.black_level)
    stats = patch_statistics(img, corners, margin=args.margin, saturation_level=sat_level)
    n = list(NEUTRAL_PATCHES)
    bal = balance_exposures(stats.values[n], exposure_times_s=[t / 1e3 for t in args.exposure_ms],
                            reference_channel=args.reference_channel, saturation_level=sat_level,
                            saturated=stats.saturated[n])
    print("exposures: " + ", ".join(f"{c} {1e3 * t:.4g} ms" for c, t in bal.exposure_times_s.items())
          + f" (neutral residual {100 * bal.residual:.2f} %)")
    if bal.predicted_peak is not None and bal.predicted_peak > 0.98:
        print(f"warning: with these exposures the chart's white reaches {100 * bal.predicted_peak:.0f} % of "
              "saturation; lower all of them by the same factor")
    return cal.updated("exposure", {"from": str(args.image), "exposure_ms": list(args.exposure_ms)}, exposure=bal)


def _crosstalk(args, cal):
    import numpy as np

    from ...calibration.exposure import crosstalk_matrix

    imgs = [_read_rgb(p, args.black_level)[0] for p in args.images]
    if len({im.shape for im in imgs}) != 1:
        raise ValueError(f"crosstalk images differ in size: {[im.shape for im in imgs]}")
    xt = crosstalk_matrix(np.stack(imgs))
    print(f"crosstalk matrix (channel × LED), condition number {xt.condition:.2f}:\n{np.round(xt.matrix, 4)}")
    return cal.updated("crosstalk", {"from": [str(p) for p in args.images]}, crosstalk=xt)


def _lights(args, cal):
    import numpy as np

    from ...calibration.lights import light_intensities_from_matte_sphere, lights_from_chrome_sphere
    from ...io.native import load_acquisition

    chrome = load_acquisition(args.chrome)
    if chrome.mask is None:
        raise ValueError(f"{args.chrome}: the chrome-sphere acquisition needs a mask of the sphere")
    ch = "grey" if "grey" in chrome.available_channels else chrome.channels[0]
    lc = lights_from_chrome_sphere(chrome.normalised_stack(ch), chrome.mask)
    print(f"{len(lc.light_dirs)} light directions; sphere radius {lc.radius_px:.1f} px")
    parts = {"light_dirs": lc.light_dirs, "light_intensities": None}
    source = {"from": str(args.chrome)}
    if args.matte:
        matte = load_acquisition(args.matte)
        if matte.mask is None:
            raise ValueError(f"{args.matte}: the matte-sphere acquisition needs a mask of the sphere")
        li = np.stack([light_intensities_from_matte_sphere(matte.normalised_stack(c), lc.light_dirs, matte.mask,
                                                           saturated=matte.saturated(c)).intensities
                       for c in matte.channels], axis=1)
        parts.update(light_intensities=li, channels=matte.channels)
        source["matte"] = str(args.matte)
        print("intensities: " + " ".join(f"{v:.3f}" for v in li.mean(axis=1)))
    return cal.updated("lights", source, **parts)


def _flatfield(args, cal):
    from ...calibration.flatfield import flat_field
    from ...io.native import load_acquisition

    white = load_acquisition(args.white)
    if args.method == "gaussian":
        if args.sigma_mm is None or not (white.pixel_size_mm or cal.pixel_size_mm):
            raise ValueError("--method gaussian needs --sigma-mm and a pixel size (acquisition or scale step)")
        options = {"sigma_mm": args.sigma_mm, "pixel_size_mm": white.pixel_size_mm or cal.pixel_size_mm}
    else:
        options = {"degree": args.degree}
    ff = flat_field(white.images, mask=white.mask, method=args.method, **options)
    print(f"flat field {ff.gain.shape}: gain range {ff.gain.min():.3f}–{ff.gain.max():.3f}, residual "
          f"{100 * ff.residual.mean():.2f} %")
    return cal.updated("flat_field", {"from": str(args.white), "method": args.method, **options}, flat_field=ff,
                       channels=cal.channels or white.channels)


def _scale(args, cal):
    from ...calibration.scale import pixel_size_from_checkerboard, pixel_size_from_ruler

    if (args.checkerboard is None) == (args.ruler is None):
        raise ValueError("scale: give either --checkerboard COLSxROWS --square-mm S or --ruler R,C R,C --distance-mm D")
    if args.checkerboard is not None:
        if args.square_mm is None:
            raise ValueError("scale: --checkerboard needs --square-mm")
        from ...io.native import read_image

        ps = pixel_size_from_checkerboard(read_image(args.image), args.checkerboard, args.square_mm)
    else:
        if args.distance_mm is None:
            raise ValueError("scale: --ruler needs --distance-mm")
        ps = pixel_size_from_ruler(args.ruler[0], args.ruler[1], args.distance_mm)
    print(f"pixel size {ps.pixel_size_mm:.6g} mm ({ps.method}, spread {100 * ps.spread:.2f} %)")
    return cal.updated("scale", {"from": str(args.image), **ps.source}, pixel_scale=ps)


def _write_acquisition(args, cal_path: Path, *, apply: bool):
    import dataclasses

    from ...calibration.file import apply_calibration, calibration_id, check_compatible, read_calibration
    from ...io.native import load_acquisition, write_acquisition

    from ...io.native import SUFFIX

    target = Path(args.output)
    if not target.name.endswith(SUFFIX):
        target = target.with_name(target.name + SUFFIX)
    if target.resolve() == Path(args.acquisition).resolve():
        raise ValueError(f"-o {args.output} is the input acquisition; the raw file is never replaced — write the "
                         "calibrated copy to another file")
    acq = load_acquisition(args.acquisition)
    ref = str(cal_path.resolve())
    if apply:
        steps = ("crosstalk", "flat_field", "lights", "pixel_size") + (("colour_correction",)
                                                                     if args.colour_correction else ())
        out = apply_calibration(acq, read_calibration(cal_path), steps=steps, reference=ref,
                                file_id=calibration_id(cal_path))
    else:
        check_compatible(acq, read_calibration(cal_path), what=str(cal_path))  # refuse an invalid or foreign file
        extra = {**acq.metadata.extra, "attached_calibration": {"reference": ref, "id": calibration_id(cal_path)}}
        out = acq.replace(metadata=dataclasses.replace(acq.metadata, calibration=ref, extra=extra))
    path = write_acquisition(out, args.output, overwrite=args.overwrite)
    done = out.metadata.extra.get("calibration_applied", {}).get("steps") if apply else "attached"
    print(f"wrote {path} ({done})")
    return 0


_STEPS = {"chart": _chart, "exposure": _exposure, "crosstalk": _crosstalk, "lights": _lights,
          "flatfield": _flatfield, "scale": _scale}


def run(args) -> int:
    import dataclasses

    from ...calibration.file import Calibration, read_calibration, write_calibration

    path: Path = args.calibration
    if path.suffix.lower() != ".json":
        raise ValueError(f"calibration file {path} must end in .json")
    if args.step in ("show", "apply", "attach"):
        if not path.is_file():
            raise FileNotFoundError(f"{path}: calibration file not found")
        if args.step == "show":
            print(read_calibration(path).summary())
            return 0
        return _write_acquisition(args, path, apply=args.step == "apply")
    cal = read_calibration(path) if path.exists() else Calibration()
    if args.device is not None:
        cal = dataclasses.replace(cal, device=args.device)
    cal = _STEPS[args.step](args, cal)
    write_calibration(cal, path, overwrite=True)
    print(f"updated {path}: {args.step}")
    return 0
