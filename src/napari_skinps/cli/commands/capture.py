"""``skinps capture``: take one acquisition with the rig (or the simulated rig) and save it as ``.skinps.tif``.

Example::

    skinps capture --simulate --subject-id S017 --site forehead -o S017_forehead
    skinps capture --port /dev/ttyACM0 --camera opencv:0 --subject-id S017 --exposure red=6000 green=8000 \\
                   blue=10000 --calibration rig.json -o S017_forehead.skinps.tif
    skinps capture --port /dev/ttyACM0 --polarised --analyser motor --subject-id S017 -o S017_pol

``--polarised`` turns the controller's motorised analyser (``POL``) when it has one (``--analyser auto``, the
default; ``motor`` requires one and fails before any frame otherwise), else asks the operator to turn it
(``manual`` always asks). The simulated rig (``--simulate``) has a motorised analyser.

On a fault or Ctrl-C the frames taken are kept as ``<name>.incomplete.skinps.tif`` (never as the output, never
over an existing file); the command says where and exits 1 (130 for Ctrl-C).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,31}$")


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
    p = subparsers.add_parser("capture", help="capture an acquisition with the LED rig (or --simulate)",
                              description="4 LEDs × red, green, blue (+ white, × polariser states): set the LED, "
                                          "expose with the colour's time, grab, check, save atomically.")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", help="LED controller serial port (/dev/ttyACM0, COM3, a pyserial URL) or "
                                      "'auto' to probe every port")
    where.add_argument("--simulate", action="store_true", help="the simulated rig (controller and camera)")
    p.add_argument("--camera", default=None, help="sim (default with --simulate), opencv:<index|path> (default "
                                                 "opencv:0), replay:<folder|file.skinps.tif>, <backend>:<device>")
    p.add_argument("--subject-id", required=True, help="pseudonymous subject ID such as S017 (never a name)")
    p.add_argument("--site", default="", help="body site, e.g. forehead")
    p.add_argument("--exposure", nargs="+", type=_exposure, default=[], metavar="COLOUR=US",
                   help="exposure per colour in µs (default: the calibration's, else red=6000 green=8000 "
                        "blue=10000 white=3000)")
    p.add_argument("--white", action="store_true", help="also capture under the white dies")
    p.add_argument("--polarised", action="store_true", help="capture twice: analyser parallel, then crossed "
                                                           "(turned by the controller's motor if fitted, else "
                                                           "you are asked to turn it; see --analyser)")
    p.add_argument("--analyser", choices=("auto", "motor", "manual"), default="auto",
                   help="with --polarised: auto = the motorised analyser if the controller has one, else ask; "
                        "motor = require it (error before any frame without one); manual = always ask")
    p.add_argument("--calibration", type=Path, help="rig calibration .json (skinps calibrate): lights, exposures, "
                                                    "pixel size, referenced by the acquisition; or an earlier "
                                                    ".skinps.tif whose lights and exposures are reused")
    p.add_argument("--notes", default="", help="free text saved with the acquisition (no names)")
    p.add_argument("--size", type=int, default=256, help="simulated rig: image side in px (default 256)")
    p.add_argument("--seed", type=int, default=0, help="simulated rig: surface seed")
    p.add_argument("-o", "--output", type=Path, required=True, help="output .skinps.tif (must not exist)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")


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
    from ...acquisition import AcquisitionMetadata
    from ...hardware.capture_records import DEFAULT_EXPOSURES_US, CaptureError, CapturePlan
    from ...hardware.rig import SIMULATOR, open_rig
    from ...hardware.sequence import output_path_for
    from ...synthetic.rendering import SkinSampleSettings

    if not _ID.match(args.subject_id):
        raise ValueError(f"--subject-id must be a pseudonymous code of letters, digits, '_', '.', '-' (≤ 32 "
                         f"characters, e.g. S017); got {args.subject_id!r}")
    out = output_path_for(args.output)
    if out.exists():
        raise FileExistsError(f"{out} exists; refusing to overwrite a capture (choose another -o name)")
    camera = args.camera or ("sim" if args.simulate else "opencv:0")
    port = SIMULATOR if args.simulate else (None if args.port == "auto" else args.port)
    if args.size < 16:
        raise ValueError(f"--size must be >= 16 px; got {args.size}")
    if args.analyser != "auto" and not args.polarised:
        raise ValueError(f"--analyser {args.analyser} chooses who turns the analyser of a --polarised capture; "
                         "add --polarised")
    colours = ("red", "green", "blue", "white") if args.white else ("red", "green", "blue")
    say = (lambda *a: None) if args.quiet else (lambda text: print(text, file=sys.stderr, flush=True))
    say(f"connecting to {port or 'the first controller found'} and camera {camera}…")
    settings = SkinSampleSettings(shape=(args.size, args.size), seed=args.seed)
    with open_rig(port, camera=camera, calibration=args.calibration, sim_settings=settings,
                  sim_analyser=True) as rig:
        say(f"connected: {rig.description}")
        exposures = {**DEFAULT_EXPOSURES_US, **rig.exposures_us, **dict(args.exposure)}
        plan = CapturePlan(exposures_us=exposures, colours=colours,
                           polariser_states=("parallel", "crossed") if args.polarised else ("none",))
        meta = AcquisitionMetadata(subject_id=args.subject_id, body_site=args.site, notes=args.notes)
        progress = None if args.quiet else (lambda m, f: print(f"[{100 * f:3.0f}%] {m}", file=sys.stderr))
        try:
            result = rig.capture(plan, output=out, metadata=meta, progress=progress,
                                 set_polariser=_polariser_prompt(rig.camera), analyser=args.analyser)
        except CaptureError as exc:
            print(f"skinps: error: {exc}", file=sys.stderr)
            return 1
        except KeyboardInterrupt as exc:
            error = getattr(exc, "capture_error", None)
            print(f"skinps: interrupted: {error or 'nothing was written'}", file=sys.stderr)
            return 130
    for warning in result.warnings:
        print(f"skinps: warning: {warning}", file=sys.stderr)
    per_frame = ", ".join(f"{f.frame_s * 1e3:.1f}" for f in result.frames)
    print(f"captured {result.summary()}")
    print(f"frame times (ms): {per_frame}")
    return 0
