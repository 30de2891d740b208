"""``skinps calibrate STEP ... -c cal.json``: compute one calibration step and store it in a calibration file.

Steps (each runnable alone; each reads ``cal.json`` if it exists, replaces its own part and writes it back
atomically, recording what it was computed from):

chart IMAGE        ColorChecker → CCM (ΔE2000 table before/after); ``--corners`` when detection fails
exposure IMAGE     chart under each LED colour → exposure times that balance R, G, B on the neutral row
crosstalk R G B    white target under the red, green, blue LED alone → 3 × 3 mixing matrix
lights CHROME      chrome-sphere acquisition (with mask) → light directions; ``--matte`` → intensities
flatfield WHITE    flat white target acquisition (same lights) → gain maps
leds               chrome sphere at ≥ 2 known positions (``--sphere ACQ --sphere-centre-mm X,Y,Z``, repeated;
                   ``--sphere-radius-mm``) and / or flat diffuse target(s) (``--plane ACQ``) → near-LED positions,
                   principal directions, µ, RGB intensities; prints the ray miss distances and shading RMS
scale IMAGE        checkerboard (``--checkerboard 9x6 --square-mm 2``) or ruler (``--ruler R,C R,C --distance-mm``)
show               print the calibration
apply ACQ -o OUT   write a calibrated copy of an acquisition (.skinps.tif)
attach ACQ -o OUT  write a copy that refers to the calibration, so ``skinps reconstruct`` applies it
"""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "compute calibration steps (chart/CCM, exposures, crosstalk, lights, LEDs, flat field, scale) into a file"


def _point(text: str) -> tuple[float, float]:
    try:
        r, c = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"point {text!r} must be ROW,COL in pixels, e.g. 120.5,88") from None
    return r, c


def _xyz(text: str) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} must be X,Y,Z (three numbers), e.g. -6,5,12") from None
    return x, y, z


def _pattern(text: str) -> tuple[int, int]:
    try:
        a, b = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"pattern {text!r} must be COLSxROWS inner corners, e.g. 9x6") from None
    return a, b


def add_parser(subparsers) -> None:
    from ...calibration.colour_correction import CCM_METHODS
    from ...calibration.exposure import DEFAULT_CHANNELS
    from ...calibration.flatfield import FLATFIELD_METHODS
    from ...calibration.workflow import ChartSettings, ExposureSettings
    from ...calibration.workflow_stacks import FlatFieldSettings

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
        s.add_argument("--margin", type=float, default=ChartSettings.margin,
                       help=f"fraction of each patch cell left out ({ChartSettings.margin})")
        s.add_argument("--black-level", type=float, default=ChartSettings.black_level,
                       help="subtracted from the image first")

    s = step("chart", "ColorChecker → colour-correction matrix and ΔE2000")
    chart_options(s)
    s.add_argument("--method", choices=CCM_METHODS, default=ChartSettings.method,
                   help=f"CCM fit (default {ChartSettings.method!r})")
    s.add_argument("--terms", type=int, default=None, help="Cheung 2004 terms (default 3: the 3 × 3 matrix)")
    s.add_argument("--degree", type=int, default=None, help="Finlayson 2015 / Vandermonde degree")
    s.add_argument("--white-preservation", action="store_true", help="map the neutral exactly to neutral")
    s.add_argument("--exclude-saturated", action="store_true", help="leave saturated patches out of the fit")

    s = step("exposure", "chart under each LED colour → balanced exposure times")
    chart_options(s)
    s.add_argument("--exposure-ms", type=float, nargs=3, required=True, metavar=("R", "G", "B"),
                   help="exposure times the image was taken with, ms")
    s.add_argument("--reference-channel", choices=DEFAULT_CHANNELS, default=ExposureSettings.reference_channel,
                   help="channel kept at its exposure (default: strongest)")

    s = step("crosstalk", "white target under each LED colour alone → mixing matrix")
    s.add_argument("images", type=Path, nargs=3, metavar=("RED", "GREEN", "BLUE"),
                   help="RGB images of the white target under the red, green, blue LED alone")
    s.add_argument("--black-level", type=float, default=ChartSettings.black_level)

    s = step("lights", "chrome sphere → light directions (matte sphere → intensities)")
    s.add_argument("chrome", type=Path, help="acquisition of the chrome sphere (with a mask)")
    s.add_argument("--matte", type=Path, help="acquisition of a matte sphere under the same lights (with a mask)")

    s = step("leds", "chrome sphere at known positions and / or a flat target → near-LED positions, µ, intensity")
    s.add_argument("--sphere", type=Path, action="append", default=[], metavar="ACQ",
                   help="acquisition of the chrome sphere (with a mask), one per position (repeat, ≥ 2)")
    s.add_argument("--sphere-centre-mm", type=_xyz, action="append", default=[], metavar="X,Y,Z",
                   help="the sphere's centre (camera frame, mm), one per --sphere, in the same order; "
                        "write --sphere-centre-mm=-6,5,12 when X is negative")
    s.add_argument("--sphere-radius-mm", type=float, help="the chrome sphere's radius, mm")
    s.add_argument("--plane", type=Path, action="append", default=[], metavar="ACQ",
                   help="acquisition of a flat diffuse target under the same LEDs (repeat per target position)")
    s.add_argument("--plane-height-mm", type=float, action="append", default=[], metavar="Z",
                   help="the target's height at the image centre, mm, one per --plane (default 0)")
    s.add_argument("--plane-normal", type=_xyz, action="append", default=[], metavar="NX,NY,NZ",
                   help="the target's normal (tilt), one per --plane (default 0,0,1)")
    s.add_argument("--pixel-size-mm", type=float, help="pixel size (default: the acquisitions', the calibration's)")
    s.add_argument("--keep-sphere-positions", action="store_true",
                   help="the plane fit keeps the sphere's positions (fits direction, µ, intensity only)")
    s.add_argument("--leds-txt", type=Path, help="also write the LEDs as leds.txt (no intensities; refuses an existing file)")

    s = step("flatfield", "flat white target under each light → gain maps")
    s.add_argument("white", type=Path, help="acquisition of the flat white target (same lights and channels)")
    s.add_argument("--method", choices=sorted(FLATFIELD_METHODS), default=FlatFieldSettings.method)
    s.add_argument("--degree", type=int, default=FlatFieldSettings.degree,
                   help=f"polynomial degree ({FlatFieldSettings.degree})")
    s.add_argument("--sigma-mm", type=float, default=FlatFieldSettings.sigma_mm,
                   help="gaussian σ, mm (needs the pixel size)")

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
# Each step reads its input files and hands them to calibration.workflow, which does the step.
def _image(path: Path):
    from ...io.native import read_image  # TIFF via tifffile, PNG/JPEG at full bit depth

    return read_image(path)


def _stack(path: Path):
    from ...calibration.workflow_stacks import StackSource
    from ...io.native import load_acquisition

    return StackSource.from_acquisition(load_acquisition(path), str(path))


def _chart(args, cal):
    from ...calibration.workflow import ChartSettings, run_chart

    settings = ChartSettings(corners=args.corners, margin=args.margin, black_level=args.black_level,
                             method=args.method, terms=args.terms, degree=args.degree,
                             white_preservation=args.white_preservation, exclude_saturated=args.exclude_saturated)
    res = run_chart(_image(args.image), settings, cal, name=str(args.image))
    print(f"{'patch':24s} ΔE2000 before  after")
    for name, before, after in res.result.delta_e_table():
        print(f"{name:24s} {before:12.2f} {after:6.2f}")
    return res


def _exposure(args, cal):
    from ...calibration.workflow import ExposureSettings, run_exposure

    settings = ExposureSettings(exposure_ms=tuple(args.exposure_ms), corners=args.corners, margin=args.margin,
                                black_level=args.black_level, reference_channel=args.reference_channel)
    return run_exposure(_image(args.image), settings, cal, name=str(args.image))


def _crosstalk(args, cal):
    from ...calibration.workflow import CrosstalkSettings, run_crosstalk

    return run_crosstalk([_image(p) for p in args.images], CrosstalkSettings(black_level=args.black_level), cal,
                         names=[str(p) for p in args.images])


def _lights(args, cal):
    from ...calibration.workflow_stacks import run_lights

    return run_lights(_stack(args.chrome), None if args.matte is None else _stack(args.matte), calibration=cal)


def _leds(args, cal):
    from ...calibration.leds import PlaneTarget, SpherePose
    from ...calibration.workflow_leds import LEDSettings, run_leds
    from ...errors import UsageError

    if len(args.sphere_centre_mm) != len(args.sphere) or (args.sphere and args.sphere_radius_mm is None):
        raise UsageError(f"leds: give one --sphere-centre-mm per --sphere ({len(args.sphere)} sphere(s), "
                         f"{len(args.sphere_centre_mm)} centre(s)) and --sphere-radius-mm")
    n = len(args.plane)
    if len(args.plane_height_mm) not in (0, n) or len(args.plane_normal) not in (0, n):
        raise UsageError(f"leds: --plane-height-mm and --plane-normal, when given, once per --plane ({n})")
    if args.leds_txt is not None and args.leds_txt.exists():  # before any work: the text file is never replaced
        from ...errors import OutputExistsError

        raise OutputExistsError(f"{args.leds_txt} exists; refusing to overwrite it")
    spheres = [(_stack(p), SpherePose(c, args.sphere_radius_mm)) for p, c in zip(args.sphere, args.sphere_centre_mm)]
    heights, normals = args.plane_height_mm or [0.0] * n, args.plane_normal or [(0.0, 0.0, 1.0)] * n
    planes = [(_stack(p), PlaneTarget(heights[i], normals[i])) for i, p in enumerate(args.plane)]
    return run_leds(spheres, planes, LEDSettings(pixel_size_mm=args.pixel_size_mm,
                                                 fit_position=not args.keep_sphere_positions), cal)


def _flatfield(args, cal):
    from ...calibration.workflow_stacks import FlatFieldSettings, run_flat_field

    settings = FlatFieldSettings(method=args.method, degree=args.degree, sigma_mm=args.sigma_mm)
    return run_flat_field(_stack(args.white), settings, cal)


def _scale(args, cal):
    from ...calibration.workflow import ScaleSettings, run_scale
    from ...errors import UsageError

    if (args.checkerboard is None) == (args.ruler is None):
        raise UsageError("scale: give either --checkerboard COLSxROWS --square-mm S or --ruler R,C R,C --distance-mm D")
    if args.checkerboard is not None:
        if args.square_mm is None:
            raise UsageError("scale: --checkerboard needs --square-mm")
        settings = ScaleSettings(method="checkerboard", pattern=args.checkerboard, square_mm=args.square_mm)
        return run_scale(_image(args.image), settings, cal, name=str(args.image))
    if args.distance_mm is None:
        raise UsageError("scale: --ruler needs --distance-mm")
    settings = ScaleSettings(method="ruler", ruler_rc=tuple(args.ruler), distance_mm=args.distance_mm)
    return run_scale(None, settings, cal, name=str(args.image))


def _write_acquisition(args, cal_path: Path, *, apply: bool) -> int:
    from ...calibration.workflow import calibrated_copy
    from ...io.native import SUFFIX, load_acquisition, write_acquisition
    from ...io.output import check_not_inputs

    target = Path(args.output)
    if not target.name.endswith(SUFFIX):
        target = target.with_name(target.name + SUFFIX)
    check_not_inputs([target], [args.acquisition, cal_path])  # never over (or into) an input, even --overwrite
    out = calibrated_copy(load_acquisition(args.acquisition), cal_path, apply=apply,
                          colour_correction=apply and args.colour_correction)
    path = write_acquisition(out, args.output, overwrite=args.overwrite)
    done = out.metadata.extra.get("calibration_applied", {}).get("steps") if apply else "attached"
    print(f"wrote {path} ({done})")
    return 0


_STEPS = {"chart": _chart, "exposure": _exposure, "crosstalk": _crosstalk, "lights": _lights,
          "leds": _leds, "flatfield": _flatfield, "scale": _scale}


def run(args) -> int:
    from ...calibration.file import read_calibration
    from ...calibration.workflow import open_calibration, save_calibration
    from ...errors import InputNotFoundError, UsageError

    path: Path = args.calibration
    if path.suffix.lower() != ".json":
        raise UsageError(f"calibration file {path} must end in .json")
    if args.step in ("show", "apply", "attach"):
        if not path.is_file():
            raise InputNotFoundError(f"{path}: calibration file not found")
        if args.step == "show":
            print(read_calibration(path).summary())
            return 0
        return _write_acquisition(args, path, apply=args.step == "apply")
    res = _STEPS[args.step](args, open_calibration(path))
    print(res.summary)
    for note in res.warnings:
        print(f"warning: {note}")
    save_calibration(res.calibration, path, device=args.device or "")
    print(f"updated {path}: {args.step}")
    if args.step == "leds" and args.leds_txt is not None:  # after the calibration: never a leds.txt without it
        from ...reconstruction.near_light import write_leds_txt

        print(f"wrote {write_leds_txt(args.leds_txt, res.result.leds)}")
    return 0
