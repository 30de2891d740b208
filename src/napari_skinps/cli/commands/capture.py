"""``skinps capture``: take one acquisition with the rig (or the simulated rig) and save it as ``.skinps.tif``.

Example::

    skinps capture --simulate --subject-id S017 --body-site forehead -o S017_forehead
    skinps capture --port /dev/ttyACM0 --camera opencv:0 --subject-id S017 --exposure red=6000 green=8000 \\
                   blue=10000 --calibration rig.json -o S017_forehead.skinps.tif
    skinps capture --port /dev/ttyACM0 --polarised --analyser motor --subject-id S017 -o S017_pol
    skinps capture --simulate --multiplexed --subject-id S017 -o S017_mx

``--multiplexed`` takes 4 RGB frames instead of 12: frame k lights LED k red, LED k+1 green and LED k+2 blue at
once (``MULTI``, docs/multiplexing.md); the simulated rig then has an RGB camera with channel crosstalk, and
``skinps reconstruct`` unmixes and regroups the frames before photometric stereo.

``--polarised`` turns the controller's motorised analyser (``POL``) when it has one (``--analyser auto``, the
default; ``motor`` requires one and fails before any frame otherwise), else asks the operator to turn it
(``manual`` always asks). The simulated rig (``--simulate``) has a motorised analyser.

The subject ID must be a pseudonymous code (:data:`~napari_skinps.acquisition.SUBJECT_ID_RULE`, checked by
:class:`~napari_skinps.acquisition.AcquisitionMetadata` before the rig is opened). ``--site`` is the old spelling
of ``--body-site`` (accepted, not listed).

On a fault or Ctrl-C the frames taken are kept as ``<name>.incomplete.skinps.tif`` (never as the output, never
over an existing file); the command says where and exits 1 (130 for Ctrl-C, 143 for SIGTERM).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..app import quiet_parent


def _exposure(text: str) -> tuple[str, int]:
    colour, sep, value = text.partition("=")
    from ...hardware.protocol import check_colour

    try:
        colour, us = check_colour(colour), int(value)
    except ValueError:
        us = 0
    if not sep or us <= 0:
        raise argparse.ArgumentTypeError(f"expected COLOUR=MICROSECONDS (> 0) like red=6000; got {text!r}")
    return colour, us


def add_parser(subparsers) -> None:
    from ...hardware.camera import camera_backends
    from ...hardware.camera_sim import DEFAULT_SIM_SETTINGS
    from ...hardware.sequence import ANALYSER_MODES, DEFAULT_ANALYSER_MODE

    p = subparsers.add_parser("capture", help="capture an acquisition with the LED rig (or --simulate)",
                              parents=[quiet_parent()],
                              description="4 LEDs × red, green, blue (+ white, × polariser states): set the LED, "
                                          "expose with the colour's time, grab, check, save atomically.")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", help="LED controller serial port (/dev/ttyACM0, COM3, a pyserial URL) or "
                                      "'auto' to probe every port")
    where.add_argument("--simulate", action="store_true", help="the simulated rig (controller and camera)")
    p.add_argument("--camera", default=None, type=_camera,
                   help="sim (default with --simulate), opencv:<index|path> (default opencv:0), "
                        "replay:<folder|file.skinps.tif>, <backend>:<device>; backends: "
                        + ", ".join(camera_backends()))
    p.add_argument("--subject-id", required=True, help="pseudonymous subject ID such as S017 (never a name)")
    p.add_argument("--body-site", default="", help="body site, e.g. forehead")
    p.add_argument("--site", dest="body_site", help=argparse.SUPPRESS)  # the old spelling (README examples)
    p.add_argument("--exposure", nargs="+", type=_exposure, default=[], metavar="COLOUR=US",
                   help="exposure per colour in µs (default: the calibration's, else red=6000 green=8000 "
                        "blue=10000 white=3000)")
    p.add_argument("--white", action="store_true", help="also capture under the white dies")
    p.add_argument("--polarised", action="store_true", help="capture twice: analyser parallel, then crossed "
                                                           "(turned by the controller's motor if fitted, else "
                                                           "you are asked to turn it; see --analyser)")
    p.add_argument("--analyser", choices=ANALYSER_MODES, default=DEFAULT_ANALYSER_MODE,
                   help="with --polarised: auto = the motorised analyser if the controller has one, else ask; "
                        "motor = require it (error before any frame without one); manual = always ask")
    p.add_argument("--multiplexed", action="store_true",
                   help="spectral multiplexing: 4 RGB frames, frame k lights LED k red, k+1 green, k+2 blue at once "
                        "(needs an RGB camera and firmware with MULTI; the simulated rig's camera is then RGB)")
    p.add_argument("--calibration", type=Path, help="rig calibration .json (skinps calibrate): lights, exposures, "
                                                    "pixel size, referenced by the acquisition; or an earlier "
                                                    ".skinps.tif whose lights and exposures are reused")
    p.add_argument("--notes", default="", help="free text saved with the acquisition (no names)")
    size = DEFAULT_SIM_SETTINGS.shape[0]  # the simulated camera's own default, as in the Capture dock
    p.add_argument("--size", type=int, default=size, help=f"simulated rig: image side in px (default {size})")
    p.add_argument("--seed", type=int, default=0, help="simulated rig: surface seed")
    p.add_argument("--sim-leds", nargs=2, type=float, metavar=("RADIUS_MM", "HEIGHT_MM"),
                   help="simulated rig: near point LEDs on a ring of RADIUS_MM around the camera axis, HEIGHT_MM "
                        "above the skin (1/r² falloff); the capture writes <name>.leds.txt beside it for "
                        "skinps reconstruct --near-light")
    p.add_argument("--sim-motion", nargs=4, type=float, metavar=("DRIFT_PX_S", "TREMOR_PX", "BREATHING_PX", "ROT_DEG"),
                   help="simulated rig: the skin moves (drift speed px/s, tremor sd px, breathing amplitude px at "
                        "0.25 Hz, sway rotation deg; seeded by --seed), each frame at its modelled time")
    p.add_argument("-o", "--output", type=Path, required=True, help="output .skinps.tif (must not exist)")


def _camera(text: str) -> str:
    """``--camera``: a spec :func:`~napari_skinps.hardware.rig.parse_camera_spec` accepts (a usage error else)."""
    from ...hardware.rig import parse_camera_spec

    try:
        parse_camera_spec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _polariser_prompt(camera):
    """The simulated camera turns its own analyser; for a real rig the operator is asked to."""
    turn = getattr(camera, "set_polariser", None)

    def set_polariser(state: str) -> None:
        if callable(turn):
            turn(state)
            return
        try:
            input(f"Turn the analyser to {state.upper()} and press Enter (Ctrl-C aborts) ")
        except EOFError:
            raise KeyboardInterrupt from None  # no operator to turn it: abort, keeping the frames taken

    return set_polariser


def run(args) -> int:
    from ...acquisition import CHANNELS
    from ...errors import UsageError
    from ...hardware.capture_records import DEFAULT_EXPOSURES_US, CaptureError, CapturePlan, capture_metadata
    from ...hardware.rig import SIMULATOR, RigGeometry, open_rig
    from ...hardware.sequence import DEFAULT_ANALYSER_MODE, check_capture_output
    from ...synthetic.rendering import SkinSampleSettings

    meta = capture_metadata(args.subject_id, body_site=args.body_site, notes=args.notes)  # before the rig opens
    out = check_capture_output(args.output)
    camera = args.camera or ("sim" if args.simulate else "opencv:0")
    port = SIMULATOR if args.simulate else (None if args.port == "auto" else args.port)
    if args.size < 16:
        raise UsageError(f"--size must be >= 16 px; got {args.size}")
    if args.multiplexed and (args.polarised or args.white):
        raise UsageError("--multiplexed lights red, green and blue at once: it cannot be combined with "
                         f"{'--polarised' if args.polarised else '--white'}")
    if args.analyser != DEFAULT_ANALYSER_MODE and not args.polarised:
        raise UsageError(f"--analyser {args.analyser} chooses who turns the analyser of a --polarised capture; "
                         "add --polarised")
    colours = CHANNELS if args.white else CHANNELS[:3]  # red, green, blue (, white)
    say = (lambda *a: None) if args.quiet else (lambda text: print(text, file=sys.stderr, flush=True))
    say(f"connecting to {port or 'the first controller found'} and camera {camera}…")
    settings = SkinSampleSettings(shape=(args.size, args.size), seed=args.seed)
    if (args.sim_leds or args.sim_motion) and not args.simulate:
        raise UsageError("--sim-leds and --sim-motion configure the simulated rig: add --simulate")
    geometry = RigGeometry(*args.sim_leds) if args.sim_leds else None
    camera_options = {"sensor": "rgb"} if args.multiplexed and camera == "sim" else {}
    if args.sim_motion:
        from ...synthetic.motion import MotionModel

        drift, tremor, breathing, rotation = args.sim_motion
        camera_options["motion"] = MotionModel(drift_px_per_s=drift, tremor_px=tremor, breathing_px=breathing,
                                               rotation_deg=rotation, seed=args.seed)
    with open_rig(port, camera=camera, calibration=args.calibration, sim_settings=settings,
                  sim_analyser=True, camera_options=camera_options, sim_geometry=geometry) as rig:
        say(f"connected: {rig.description}")
        exposures = {**DEFAULT_EXPOSURES_US, **rig.exposures_us, **dict(args.exposure)}
        plan = CapturePlan(exposures_us=exposures, colours=colours, multiplexed=args.multiplexed,
                           polariser_states=("parallel", "crossed") if args.polarised else ("none",))
        progress = None if args.quiet else (lambda m, f: print(f"[{100 * f:3.0f}%] {m}", file=sys.stderr))
        try:
            result = rig.capture(plan, output=out, metadata=meta, progress=progress,
                                 set_polariser=_polariser_prompt(rig.camera), analyser=args.analyser)
        except CaptureError as exc:
            print(f"skinps: error: {exc}", file=sys.stderr)
            return 1
        except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (cli.app raises it as a KeyboardInterrupt too)
            from ..app import Terminated

            error = getattr(exc, "capture_error", None)
            term = isinstance(exc, Terminated)
            print(f"skinps: {'terminated (SIGTERM)' if term else 'interrupted'}: {error or 'nothing was written'}",
                  file=sys.stderr)
            return 143 if term else 130
    for warning in result.warnings:
        print(f"skinps: warning: {warning}", file=sys.stderr)
    per_frame = ", ".join(f"{f.frame_s * 1e3:.1f}" for f in result.frames)
    print(f"captured {result.summary()}")
    print(f"frame times (ms): {per_frame}")
    if geometry is not None and result.path is not None:
        from ...hardware.rig import leds_txt_for

        print(f"LED positions: {leds_txt_for(result.path)} (skinps reconstruct --near-light)")
    modelled = result.acquisition.metadata.extra["capture"].get("modelled_total_s")
    if modelled is not None:
        print(f"modelled rig time: {modelled:.3f} s ({len(result.frames)} frames; docs/multiplexing.md)")
    return 0
