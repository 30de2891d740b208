"""``skinps correct RECON_DIR --method segmentation|gradient_spread -o DIR``: interreflection correction.

Reads a reconstruction output folder (red, green and blue channels), runs
:func:`napari_skinps.interreflection.correction.correct_interreflection` and writes, into a new folder ``DIR``
(atomically; an existing non-empty folder is refused, or with ``--overwrite`` replaced if it is a previous
``skinps correct`` output):

``height_corrected.tif``  corrected height, float32 mm (pixel size in the resolution tags)
``difference.tif``        corrected − red height, float32 mm (negative = deepened; 0 where the method did not act)
``wrinkle_mask.png``      where the method acted (255), 8-bit
``t.tif``                 gradient spread only: the chosen path parameter per pixel (0 = red, 1 = green)
``correction.json``       input, method, parameters, diagnostics (residuals, slope ratios, timings), version
``weight_calibration.csv`` with ``--calibrate``: the RMS wrinkle error per tried weight

The segmentation weight w (``T = (1 − w)·g_red + w·(g_green + g_blue)/2``, ½ in the thesis) can be calibrated
against a reference height of the same skin (``--calibrate REFERENCE``: registered as ``skinps validate`` does)
and reused for other subjects (``--weight-from DIR``, the calibrated output folder: the weight with the mask
growth and segmentation it was chosen for). A reference with our shape and pixel size is taken as already on our
grid; any other is registered onto the red height first.
"""

from __future__ import annotations

import json
import sys


def add_parser(subparsers):
    p = subparsers.add_parser("correct", help="interreflection correction of a red/green/blue reconstruction",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("recon_dir", metavar="RECON_DIR", help="reconstruction output folder (skinps reconstruct)")
    p.add_argument("--method", required=True, choices=("segmentation", "gradient_spread"),
                   help="segmentation (thesis §4.6.3) or gradient_spread (§4.7.3)")
    p.add_argument("--integrator", default="auto",
                   help="auto (lsq on a partial mask, else dct), dct, fft or lsq")
    p.add_argument("--labels", metavar="IMAGE", help="wrinkle labels/mask image (non-zero = wrinkle) for the "
                   "segmentation method; default: automatic segmentation of the red height")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="a method parameter, e.g. path=quadratic, cg_maxiter=4 (integrability term on), "
                   "mask_growth=0 (segmentation as written) (repeatable)")
    p.add_argument("--calibrate", metavar="REFERENCE", help="segmentation: choose the weight w that best matches "
                   "this reference height (.tif from skinps, .x3p, .npy with --reference-pixel-size); registered "
                   "onto the red height unless it has our shape and pixel size")
    p.add_argument("--reference-pixel-size", type=float, metavar="MM", help="reference pixel size, mm")
    p.add_argument("--register", action="store_true", help="register the --calibrate reference even when it has "
                   "our shape and pixel size (e.g. an export of the same size that may be shifted or rotated)")
    p.add_argument("--markers", metavar="FILE", help="marker pairs CSV for the reference's coarse registration")
    p.add_argument("--weight-from", metavar="DIR", help="segmentation: use the weight (and the mask growth and "
                   "segmentation it was chosen with) recorded in an earlier output, e.g. a --calibrate run")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder (new or empty)")
    p.add_argument("--overwrite", action="store_true", help="replace a previous `skinps correct` output folder")
    return p


def _parse_params(items: list[str]) -> dict:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ValueError(f"--param {item!r}: expected NAME=VALUE")
        try:
            out[name] = json.loads(value)
        except json.JSONDecodeError:
            out[name] = value
        if isinstance(out[name], list):
            out[name] = tuple(out[name])
    return out


def _read_labels(path: str, shape):
    from pathlib import Path

    import cv2
    import tifffile

    p = Path(path)
    if not p.is_file():
        raise OSError(f"--labels {path}: no such file")
    arr = tifffile.imread(p) if p.suffix.lower() in (".tif", ".tiff") else cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if arr is None or arr.ndim != 2 or arr.shape != tuple(shape):
        got = None if arr is None else arr.shape
        raise ValueError(f"--labels {path}: expected a single-channel {shape[1]}×{shape[0]} image, got {got}")
    return arr


def _check_calibration_options(args, params: dict) -> None:
    """Refuse inconsistent weight options before any work."""
    if (args.calibrate or args.weight_from) and args.method != "segmentation":
        raise ValueError("--calibrate and --weight-from set the segmentation method's weight; use "
                         "--method segmentation")
    if args.calibrate and args.weight_from:
        raise ValueError("give either --calibrate REFERENCE or --weight-from DIR, not both")
    if "weight" in params and (args.calibrate or args.weight_from):
        raise ValueError("--param weight=… conflicts with --calibrate / --weight-from")
    if (args.reference_pixel_size is not None or args.markers or args.register) and not args.calibrate:
        raise ValueError("--reference-pixel-size, --markers and --register describe the --calibrate reference; add "
                         "--calibrate")


def _apply_weight_from(path, params: dict, user_labels) -> None:
    """Take the weight AND the segmentation settings it was chosen for; refuse a --param that contradicts them."""
    from ...interreflection.weight_calibration import read_calibrated_params

    recorded = read_calibrated_params(path)
    calibrated, labels = recorded.pop("calibrated"), recorded.pop("labels")
    for key, value in recorded.items():
        if key in params and params[key] != value:
            raise ValueError(f"--param {key}={params[key]!r} differs from {value!r}, with which the weight in {path} "
                             "was chosen; drop it (the recorded value is used) or calibrate again")
        params[key] = value
    if not calibrated:
        print(f"note: the weight in {path} was set by hand, not calibrated (--calibrate)", file=sys.stderr)
    if labels and not user_labels:
        print(f"note: the weight in {path} was chosen with drawn labels ({labels}); this run segments "
              "automatically (--labels for your own)", file=sys.stderr)


def _calibrate(args, params: dict, gradients, mask, labels, integrator, ps):
    """``(WeightCalibration, Registration or None)`` of ``--calibrate`` (None without it)."""
    from ...interreflection.weight_calibration import calibrate_weight_to_reference

    if not args.calibrate:
        return None
    from ...validation.reference_io import read_markers, read_reference

    ref, rps = read_reference(args.calibrate, pixel_size_mm=args.reference_pixel_size)
    options = {"markers": read_markers(args.markers)} if args.markers else {}
    cal, reg = calibrate_weight_to_reference(gradients, ref, pixel_size_mm=ps, reference_pixel_size_mm=rps,
                                             mask=mask, labels=labels, integrator=integrator, params=params,
                                             register=True if args.register else None, **options)
    if reg is not None:
        print(f"reference registered: rotation {reg.rotation_deg:.3f}°, scale {reg.scale:.4f}, ICP RMS "
              f"{reg.rms_mm * 1000:.2f} µm", file=sys.stderr)
    return cal, reg


def _not_a_correction_output(folder) -> str | None:
    from pathlib import Path

    try:
        record = json.loads((Path(folder) / "correction.json").read_text())
        ours = (isinstance(record, dict) and "method" in record and isinstance(record.get("software"), dict)
                and "napari-skinps" in record["software"])
    except (OSError, ValueError):
        ours = False
    return None if ours else "no 'skinps correct' correction.json in it"


def _check_output(out, overwrite: bool, inputs):
    """The output folder: new, empty, or (with --overwrite) a previous `skinps correct` output only."""
    from ...io.output import check_output_folder

    return check_output_folder(out, overwrite=overwrite, inputs=inputs, not_ours=_not_a_correction_output,
                               what="'skinps correct'")


def _json_safe(value):
    """NaN/inf → None, recursively (``correction.json`` stays strict JSON)."""
    import math

    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _warn_assumption(ratios: dict) -> None:
    """Both methods assume green/blue steeper than red in wrinkles (thesis §4.5); say so when it fails."""
    low = {c: r for c, r in ratios.items() if c in ("green", "blue") and r is not None and r <= 1}
    if low:
        print("warning: on the corrected pixels " + ", ".join(f"{c} slopes are {r:.2f}× red's" for c, r in
              low.items()) + " — the methods assume green/blue steeper than red (thesis §4.5), so they cannot "
              "deepen the wrinkles beyond green/blue here", file=sys.stderr)


def run(args) -> int:
    import shutil
    import tempfile
    from pathlib import Path

    import cv2
    import numpy as np

    from ... import __version__
    from ...interreflection.correction import correct_interreflection, gradients_from_reconstruction
    from ...io.native import write_height_tiff
    from ...reconstruction.pipeline import resolve_integrator
    from ...io.output import move_into_place
    from ...io.results import read_reconstruction

    params = _parse_params(args.param)
    _check_calibration_options(args, params)
    if args.weight_from:
        _apply_weight_from(args.weight_from, params, args.labels)
    src = Path(args.recon_dir)
    inputs = [p for p in (src, args.labels, args.calibrate, args.markers, args.weight_from) if p]
    out = _check_output(Path(args.output), args.overwrite, inputs)  # before the work, and again before writing
    if src.resolve() in out.parents:
        raise ValueError(f"output folder {out} must not be inside the input {src}")
    rec = read_reconstruction(src)
    gradients, mask, ps = gradients_from_reconstruction(rec)
    if ps is None:
        raise ValueError(f"{src}: the reconstruction has no pixel size; the correction's parameters are in mm "
                         "(reconstruct with a calibrated pixel size)")
    labels = _read_labels(args.labels, mask.shape) if args.labels else None
    integrator = resolve_integrator(args.integrator, mask)
    calibration, registration = _calibrate(args, params, gradients, mask, labels, integrator, ps) or (None, None)
    if calibration is not None:
        params["weight"] = calibration.weight
    res = correct_interreflection(gradients, method=args.method, pixel_size_mm=ps, integrator=integrator,
                                  mask=mask, labels=labels, params=params or None)
    diag = res.diagnostics
    record = {"software": {"napari-skinps": __version__}, "input": str(src.resolve()), **res.params,
              "labels": str(Path(args.labels).resolve()) if args.labels else None,
              "diagnostics": {k: v for k, v in diag.items() if not isinstance(v, np.ndarray)},
              "calibration": None if calibration is None else {
                  "reference": str(Path(args.calibrate).resolve()), **calibration.to_dict(),
                  "registration": None if registration is None else registration.to_dict()},
              "weight_from": str(Path(args.weight_from).resolve()) if args.weight_from else None,
              "wrinkle_pixels": int(res.wrinkle_mask.sum()),
              "difference_mm": {"min": float(np.nanmin(res.difference_mm)),
                                "max": float(np.nanmax(res.difference_mm)),
                                "offset": float(np.nanmedian((res.height_mm - diag["height_red_mm"] -
                                                              res.difference_mm)))}}
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".part", dir=out.parent))
    try:
        meta = {"method": args.method, "integrator": integrator}
        write_height_tiff(tmp / "height_corrected.tif", res.height_mm, pixel_size_mm=ps, unit="mm", extra=meta)
        write_height_tiff(tmp / "difference.tif", res.difference_mm, pixel_size_mm=ps, unit="mm",
                          extra={**meta, "what": "corrected - red"})
        if "t" in diag:
            write_height_tiff(tmp / "t.tif", diag["t"], pixel_size_mm=ps, unit="1", extra={"what": "path t"})
        if not cv2.imwrite(str(tmp / "wrinkle_mask.png"), res.wrinkle_mask.astype(np.uint8) * 255):
            raise OSError(f"could not write {tmp / 'wrinkle_mask.png'}")
        if calibration is not None:
            rows = "".join(f"{r['weight']:.3f},{r['rms_um']:.3f}\n" for r in calibration.to_dict()["table"])
            (tmp / "weight_calibration.csv").write_text("weight,rms_wrinkle_error_um\n" + rows)
        (tmp / "correction.json").write_text(json.dumps(_json_safe(record), indent=2, default=str))
        _check_output(out, args.overwrite, inputs)
        move_into_place(tmp, out)  # a previous output is kept until the new one is in place
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _warn_assumption(record["diagnostics"].get("slope_ratio", {}))
    if calibration is not None:
        print(f"calibrated weight w = {calibration.weight:.2f}: RMS wrinkle error "
              f"{1e3 * calibration.rms_at(calibration.weight):.2f} µm (w = 0.5: {1e3 * calibration.rms_at(0.5):.2f} µm, "
              f"red: {1e3 * calibration.rms_at(0.0):.2f} µm) on {calibration.n_pixels} px", file=sys.stderr)
    print(f"{args.method}: corrected height written to {out} ({record['wrinkle_pixels']} wrinkle px, "
          f"depth change {1e3 * record['difference_mm']['min']:.1f} µm … {1e3 * record['difference_mm']['max']:.1f} µm)")
    return 0
