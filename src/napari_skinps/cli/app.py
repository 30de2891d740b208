"""The ``skinps`` command line. Every command calls the same library functions as the napari dock.

Commands
--------
skinps demo [-o DIR] [--napari]           reconstruct the bundled synthetic forehead patch, write report + figures
skinps reconstruct PATH -o DIR [...]      reconstruct any supported acquisition (see README "Output layout")
skinps view [PATH] [--3d]                 open napari with the acquisition (default: the sample) and the dock
skinps info PATH                          describe an acquisition
skinps convert PATH -o FILE               import a DiLiGenT / UW / image-folder acquisition into .skinps.tif
skinps render -o FILE [...]               render a synthetic skin acquisition with ground truth

Further commands (``measure``, ``capture``, ...) live one per module in ``napari_skinps.cli.commands``: each module
defines ``add_parser(subparsers)`` and ``run(args) -> int`` and is found automatically.

Shared option helpers (for every command, so options are spelled alike)
-----------------------------------------------------------------------
quiet_parent()          parent parser with ``-q/--quiet``: ``subparsers.add_parser(name, parents=[quiet_parent()])``
Progress(quiet)         progress lines on stderr, ``[ 42%] message  (1.23 s)``; silent with ``--quiet``
add_mm_option(p, flag)  a length option in mm (``--pixel-size-mm``), optionally with a hidden old spelling
Terminated              SIGTERM, raised as a ``KeyboardInterrupt`` (exit 143) so that temporaries are removed
add_provenance_option(p)  ``--include-provenance``: the full acquisition record in derived files (default: IDs only)

Exit codes: 0 success, 1 bad input or failed step (one-line message on stderr naming the file and the problem),
2 wrong usage, 130 interrupted (Ctrl-C), 143 terminated (SIGTERM); interrupted or terminated, no output is left
half-written (temporary files and folders are removed).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .. import __version__
from ..acquisition import CHANNELS, DERIVED_GREY
from ..errors import MissingDependencyError, SkinpsError, UsageError

__all__ = ["CHANNEL_CHOICES", "Progress", "Terminated", "add_mm_option", "add_provenance_option", "main", "quiet_parent"]

CHANNEL_CHOICES = (*CHANNELS, DERIVED_GREY, "all")


def _integrators():
    from ..reconstruction.pipeline import INTEGRATOR_CHOICES  # the registry's methods + "auto", as in the dock

    return INTEGRATOR_CHOICES


def _ps_methods():
    from ..reconstruction.photometric_stereo import PS_METHOD_CHOICES  # the estimators' registry, as in the dock

    return PS_METHOD_CHOICES


def _recon_defaults():
    from ..reconstruction.pipeline import ReconstructionSettings  # the dock's defaults too

    return ReconstructionSettings()


def quiet_parent() -> argparse.ArgumentParser:
    """A parent parser holding ``-q/--quiet`` ("no progress lines"), for every command that prints progress."""
    parent = argparse.ArgumentParser(add_help=False)
    parent.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    return parent


def add_mm_option(p: argparse.ArgumentParser, flag: str, *, old: tuple[str, ...] = (), help: str | None = None,
                  **kwargs) -> None:
    """Add the float option ``flag`` (a length in mm, e.g. ``--pixel-size-mm``); ``old`` spellings are accepted
    too but not shown in ``--help`` (so scripts written with them keep working)."""
    kwargs.setdefault("metavar", "MM")
    p.add_argument(flag, type=float, help=help, **kwargs)
    dest = flag.lstrip("-").replace("-", "_")
    for alias in old:
        p.add_argument(alias, type=float, dest=dest, help=argparse.SUPPRESS)


def add_provenance_option(p: argparse.ArgumentParser) -> None:
    """The one opt-in to the full acquisition record in derived files (:mod:`napari_skinps.io.privacy`)."""
    from ..io.privacy import PROVENANCE_FLAG, PROVENANCE_HELP

    p.add_argument(PROVENANCE_FLAG, action="store_true", help=PROVENANCE_HELP)


class Progress:
    """Progress lines on stderr: ``[ 42%] red: integration (dct)  (1.23 s)``; nothing when ``quiet``.

    Call it as ``progress(message, fraction)`` (the library's progress callback signature).
    """

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.t0 = time.perf_counter()

    def __call__(self, message: str, fraction: float):
        if not self.quiet:
            print(f"[{100 * fraction:3.0f}%] {message}  ({time.perf_counter() - self.t0:.2f} s)",
                  file=sys.stderr, flush=True)


def _recon_options(p, defaults) -> None:
    """Options of demo and reconstruct (``-q`` comes from :func:`quiet_parent`)."""
    p.add_argument("--channel", choices=CHANNEL_CHOICES, default=None, action="append", dest="channels",
                   help="channel to reconstruct (repeatable; default: all stored channels)")
    p.add_argument("--integrator", choices=_integrators(), default=defaults.integrator,
                   help="normal integration: fft (Frankot–Chellappa), dct (Poisson, Neumann), lsq (masked "
                        "least squares); auto (default): lsq when a mask leaves pixels out, else dct")
    p.add_argument("--ps-method", choices=_ps_methods(), default=defaults.ps_method,
                   help=f"PS estimator: lsq (least squares) or robust (trimmed + Tukey IRLS: many lights, "
                        f"shadows, highlights) (default {defaults.ps_method})")
    p.add_argument("--robust", action="store_true", help="the same as --ps-method robust")
    p.add_argument("--dark-fraction", type=float, default=None, metavar="F",
                   help=f"shadow threshold as a fraction of each pixel's brightest light (default "
                        f"{defaults.dark_fraction:g}; 0 keeps every positive value)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    add_provenance_option(p)


def _add_demo(sub) -> None:
    p = sub.add_parser("demo", help="reconstruct the bundled synthetic skin sample", parents=[quiet_parent()])
    p.add_argument("-o", "--output", type=Path, default=Path("skinps-demo"), help="output folder (default ./skinps-demo)")
    _recon_options(p, _recon_defaults())
    p.add_argument("--napari", action="store_true", help="then open the sample in napari and reconstruct it there")


def _add_view(sub) -> None:
    defaults = _recon_defaults()
    p = sub.add_parser("view", help="open napari with an acquisition and the Reconstruction dock, and run it")
    p.add_argument("path", type=Path, nargs="?", help="acquisition (default: the bundled sample)")
    p.add_argument("--integrator", choices=_integrators(), default=defaults.integrator)
    p.add_argument("--ps-method", choices=_ps_methods(), default=defaults.ps_method)
    p.add_argument("--robust", action="store_true", help="the same as --ps-method robust")
    p.add_argument("--no-run", action="store_true", help="only open; press Run in the dock yourself")
    p.add_argument("--3d", dest="open_3d", action="store_true", help="also open the PyVista 3D window")
    p.add_argument("--lights", type=Path, help="lights file for an image folder")
    add_mm_option(p, "--pixel-size-mm", help="override / set the pixel size (mm)")


def _add_reconstruct(sub) -> None:
    p = sub.add_parser("reconstruct", help="reconstruct an acquisition per colour channel", parents=[quiet_parent()])
    p.add_argument("path", type=Path, help=".skinps.tif file, DiLiGenT folder, UW list .txt, or image folder")
    p.add_argument("-o", "--output", type=Path, required=True, help="output folder")
    p.add_argument("--lights", type=Path, help="lights file for an image folder")
    add_mm_option(p, "--pixel-size-mm", help="override / set the pixel size (mm)")
    p.add_argument("--near-light", type=Path, metavar="LEDS_TXT",
                   help="near LEDs: leds.txt, one row per image 'x y z' or 'x y z dx dy dz mu' (mm, camera frame, "
                        "origin at the patch centre); needs the pixel size (docs/near-light.md)")
    p.add_argument("--align", action="store_true", default=_recon_defaults().align,
                   help="register every frame to the first before photometric stereo (subject motion: subpixel "
                        "shift + rotation; the motion per frame goes to report.json; docs/motion.md)")
    _recon_options(p, _recon_defaults())


def _add_info(sub) -> None:
    p = sub.add_parser("info", help="describe an acquisition")
    p.add_argument("path", type=Path)


def _add_convert(sub) -> None:
    p = sub.add_parser("convert", help="import an acquisition into the .skinps.tif format", parents=[quiet_parent()])
    p.add_argument("path", type=Path)
    p.add_argument("-o", "--output", type=Path, required=True)
    p.add_argument("--lights", type=Path, help="lights file for an image folder")
    add_mm_option(p, "--pixel-size-mm", help="override / set the pixel size (mm)")
    p.add_argument("--subject-id", default=None, help="pseudonymous subject ID such as S017 (never a name); "
                                                      "replaces the stored one")
    p.add_argument("--body-site", default=None)
    p.add_argument("--overwrite", action="store_true")


def _add_render(sub) -> None:
    from ..synthetic.rendering import BIT_DEPTHS, SkinSampleSettings  # the library's defaults (numpy only)

    sample = SkinSampleSettings()
    size = sample.shape[0]
    field_mm = round(size * sample.pixel_size_mm, 6)
    p = sub.add_parser("render", help="render a synthetic skin acquisition with ground truth", parents=[quiet_parent()])
    p.add_argument("-o", "--output", type=Path, required=True)
    p.add_argument("--size", type=int, default=size, help=f"image side in pixels (default {size})")
    add_mm_option(p, "--field-mm", default=field_mm, help=f"field of view side in mm (default {field_mm:g})")
    p.add_argument("--seed", type=int, default=sample.seed)
    p.add_argument("--bit-depth", type=int, choices=BIT_DEPTHS, default=sample.bit_depth)
    for eff in ("shadows", "interreflection", "subsurface", "specular", "noise"):
        p.add_argument(f"--no-{eff}", action="store_true", help=f"switch {eff} off")
    p.add_argument("--overwrite", action="store_true")


#: The core commands (defined here); the others are the modules of :mod:`.commands`.
_CORE = {"demo": _add_demo, "view": _add_view, "reconstruct": _add_reconstruct, "info": _add_info,
         "convert": _add_convert, "render": _add_render}


def _command_names() -> list[str]:
    """Every command name, without importing the command modules."""
    import pkgutil

    from . import commands

    return [*_CORE, *(m.name.replace("_", "-") for m in sorted(pkgutil.iter_modules(commands.__path__),
                                                               key=lambda m: m.name) if not m.name.startswith("_"))]


def _parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``skinps`` parser; with ``only`` (a command name) just that command's sub-parser is built.

    Building a command's options imports its stage (for the registries' choices and the settings' defaults), so
    a run builds only its own command: ``skinps measure`` does not import the hardware or polarisation code.
    ``skinps --help`` and unknown commands get the full parser.
    """
    ap = argparse.ArgumentParser(prog="skinps", description="3D skin microrelief by multispectral photometric stereo")
    ap.add_argument("--version", action="version", version=f"napari-skinps {__version__}")
    ap.add_argument("--debug", action="store_true", help="show the full traceback of an error")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in ([only] if only is not None else _command_names()):
        if name in _CORE:
            _CORE[name](sub)
        else:
            _command_module(name).add_parser(sub)
    return ap


def _command_module(name: str):
    """The module of the command ``name`` (``specular-table`` is ``commands/specular_table.py``)."""
    import importlib

    return importlib.import_module(f"{__package__}.commands.{name.replace('-', '_')}")


def _channels(args) -> str | list[str]:
    chans = args.channels or ["all"]
    return "all" if "all" in chans else list(dict.fromkeys(chans))


def _load(path: Path, args):
    from ..io.native import detect_format, load_acquisition

    kwargs = {}
    if getattr(args, "lights", None) is not None:
        if detect_format(path) not in ("folder", "uw_psm"):
            raise UsageError(f"--lights applies to image folders and UW list files, not {path}")
        kwargs["lights_file"] = args.lights
    acq = load_acquisition(path, **kwargs)
    if getattr(args, "pixel_size_mm", None) is not None:
        acq = acq.with_pixel_size(args.pixel_size_mm)
    return acq


def _check_job_memory(path: Path, args) -> None:
    """Refuse a reconstruction that would not fit in memory, from the headers, before any pixel is read."""
    from ..io.header import reconstruction_bytes
    from ..io.imagefile import check_memory
    from ..io.importers import describe_acquisition, detect_format

    lights = getattr(args, "lights", None)
    d = describe_acquisition(path, **({"lights_file": lights} if lights and detect_format(path) != "skinps" else {}))
    k, h, w, c = d["shape"]
    check_memory(reconstruction_bytes(k, h, w, c, d["dtype"].itemsize),
                 f"{path}: reconstructing {k} × {w}×{h} px × {c} channel(s)")


def _run_reconstruction(acq, args, source: str, inputs=()) -> int:
    from ..reconstruction.pipeline import ReconstructionSettings, reconstruct_to_folder, summary_text

    progress = Progress(args.quiet)
    dark = {} if args.dark_fraction is None else {"dark_fraction": args.dark_fraction}
    if getattr(args, "near_light", None) is not None:
        from ..reconstruction.near_light import read_leds_txt

        dark["near_light"] = read_leds_txt(args.near_light, n_images=acq.n_lights)
    settings = ReconstructionSettings(channels=_channels(args), integrator=args.integrator, robust=args.robust,
                                      ps_method=args.ps_method, align=getattr(args, "align", False),
                                      **dark)
    # each channel written as it is done: the peak memory holds one channel's maps, not all (issue 14)
    rec, out = reconstruct_to_folder(acq, settings, args.output, progress=progress, overwrite=args.overwrite,
                                     source=source, inputs=inputs, figures=not args.no_figures,
                                     include_provenance=args.include_provenance)
    print(f"wrote {len(rec.results)} channel(s) to {out.resolve()}  (report: {out.resolve() / 'report.json'})")
    print(summary_text(rec))
    if rec.parameters.get("alignment"):
        from ..reconstruction.alignment import alignment_summary

        print(alignment_summary(rec.parameters["alignment"]))
    return 0


def _info(args) -> int:
    from ..io.importers import describe_acquisition  # headers only: a 27 GB file is described, not read

    d = describe_acquisition(args.path)
    (k, h, w, _c), m = d["shape"], d["metadata"]
    print(f"{args.path}: {k} lights × channels {', '.join(d['channels'])}, {w}×{h} px, {d['dtype']} "
          f"({d['bytes'] / 1e6:.4g} MB of pixels)")
    px = d["pixel_size_mm"]
    print(f"  pixel size: {px} mm" if px else "  pixel size: unknown (heights in px)")
    print(f"  mask: {'yes' if d['mask'] else 'none'}")
    print(f"  subject {m.subject_id or '-'}, site {m.body_site or '-'}, date {m.date or '-'}, device {m.device or '-'}")
    print(f"  ground truth: {'yes' if d['ground_truth'] else 'no'}")
    return 0


def _convert(args) -> int:
    import dataclasses

    from ..acquisition import AcquisitionError, AcquisitionMetadata
    from ..io.native import SUFFIX, write_acquisition
    from ..io.output import check_not_inputs

    progress = Progress(args.quiet)
    target = args.output if args.output.name.endswith(SUFFIX) else args.output.with_name(args.output.name + SUFFIX)
    check_not_inputs([target], [args.path, args.lights])  # not even with --overwrite
    changes = {k: v for k, v in (("subject_id", args.subject_id), ("body_site", args.body_site)) if v is not None}
    try:  # a name as --subject-id is refused before anything is read
        AcquisitionMetadata(**changes)
    except AcquisitionError as exc:
        raise UsageError(f"--subject-id: {exc}") from None
    progress(f"reading {args.path}", 0.0)
    acq = _load(args.path, args)
    meta = dataclasses.replace(acq.metadata, **changes)
    problem = meta.subject_id_problem()  # an old file's ID read as stored is not copied into a new file
    if problem:
        raise UsageError(f"{args.path}: {problem}; pass --subject-id CODE to replace it")
    acq = acq.replace(metadata=meta)
    progress(f"writing {args.output}", 0.5)
    out = write_acquisition(acq, args.output, overwrite=args.overwrite)
    print(f"wrote {out.resolve()}")
    return 0


def _render(args) -> int:
    from ..io.native import write_acquisition
    from ..synthetic.rendering import SkinSampleSettings, render_skin_sample

    if args.size < 16:
        raise UsageError(f"--size {args.size} is too small (need ≥ 16 px)")
    if args.field_mm <= 0:
        raise UsageError(f"--field-mm {args.field_mm} must be > 0")
    settings = SkinSampleSettings(
        shape=(args.size, args.size), pixel_size_mm=args.field_mm / args.size, seed=args.seed,
        bit_depth=args.bit_depth, **{eff: not getattr(args, f"no_{eff}") for eff in
                                     ("shadows", "interreflection", "subsurface", "specular", "noise")})
    progress = Progress(args.quiet)
    progress(f"rendering {args.size}×{args.size} px, seed {args.seed}", 0.0)
    acq = render_skin_sample(settings)
    progress(f"writing {args.output}", 0.9)
    out = write_acquisition(acq, args.output, overwrite=args.overwrite)
    print(f"wrote {out.resolve()}")
    return 0


def _view(acq, args) -> int:
    try:
        import napari
        from qtpy import QtCore  # noqa: F401  (a Qt binding is needed for the viewer)
    except Exception as exc:  # noqa: BLE001
        raise MissingDependencyError(f"napari cannot start ({exc}); install a Qt binding: "
                                     "pip install 'napari-skinps[pyqt6]'") from exc
    from .._widgets.launch import open_viewer

    open_viewer(acq, run=not getattr(args, "no_run", False), integrator=args.integrator, ps_method=args.ps_method,
                robust=args.robust, open_3d=getattr(args, "open_3d", False))
    napari.run()
    return 0


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that every ``finally`` removes its temporary output."""


def _on_sigterm(signum, frame):
    raise Terminated


def _handle_sigterm():
    """Install :func:`_on_sigterm` (main thread only); returns the previous handler, or None."""
    import signal

    try:
        return signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread (main() called from a worker): leave signals alone
        return None


def main(argv: list[str] | None = None) -> int:
    import signal

    previous = _handle_sigterm()
    try:
        return _main(argv)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _main(argv: list[str] | None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    for stream in (sys.stdout, sys.stderr):  # print a file name that is not UTF-8 as its bytes, not a crash
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="surrogateescape")
    command = next((a for a in argv if not a.startswith("-")), None)  # global options may come first
    args = _parser(command if command in _command_names() else None).parse_args(argv)
    try:
        if args.command == "demo":
            from ..synthetic.sample import SAMPLE_PATH, load_sample

            acq = load_sample()
            code = _run_reconstruction(acq, args, source=SAMPLE_PATH.name)
            return _view(acq, args) if args.napari else code
        if args.command == "view":
            from ..synthetic.sample import load_sample

            return _view(_load(args.path, args) if args.path else load_sample(), args)
        if args.command == "reconstruct":
            import threading  # scipy's imports (0.3-0.6 s, GIL-bound) run beside the image decoding (cv2, no GIL)
            threading.Thread(target=lambda: [__import__(m) for m in ("scipy.fft", "scipy.ndimage")], daemon=True).start()
            _check_job_memory(args.path, args)
            Progress(args.quiet)(f"reading {args.path}", 0.0)
            return _run_reconstruction(_load(args.path, args), args, source=args.path.name, inputs=(args.path,))
        builtin = {"info": _info, "convert": _convert, "render": _render}
        if args.command in builtin:
            return builtin[args.command](args)
        return _command_module(args.command).run(args)
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: the temporary outputs were removed on the way out
        how = "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"
        print(f"skinps: {how}; nothing was written", file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    except Exception as exc:  # noqa: BLE001 (one line for the user; --debug for the traceback)
        if args.debug:
            raise
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if not isinstance(exc, (SkinpsError, ValueError, OSError, KeyError)):
            msg = f"{type(exc).__name__}: {msg}"
        path = getattr(args, "path", None)  # a bad option is not the input file's fault: no path prefix
        if path is not None and not isinstance(exc, UsageError) and str(path) not in msg and path.name not in msg:
            msg = f"{path}: {msg}"
        print(f"skinps: error: {msg}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
