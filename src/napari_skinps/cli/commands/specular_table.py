"""``skinps specular-table MANIFEST.csv -o table.csv``: Torrance–Sparrow lobes per skin type from your fits.

The manifest lists one acquisition per row (``subject_id,skin_type,polarisation_dir``; paths relative to the
manifest), each a ``skinps polarisation --shape-from-specular --fit-specular`` output folder whose
``report.json`` holds the fitted ρs and m per channel. The table (mean, SD and number of fits per skin type, and
the source: manifest, channel, subjects, date) is written atomically as CSV, with a Markdown copy beside it, and
is used by ``skinps polarisation --specular-table table.csv --skin-type TYPE``.
"""

from __future__ import annotations

from pathlib import Path


def add_parser(subparsers):
    p = subparsers.add_parser("specular-table", help="per-skin-type Torrance–Sparrow table from fitted "
                                                     "polarisation outputs (CSV for --specular-table)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("manifest", type=Path, metavar="MANIFEST", help="CSV: subject_id,skin_type,polarisation_dir")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="CSV", help="table to write (.csv)")
    p.add_argument("--channel", default="red", help="channel whose fits are averaged (default red)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing table")
    return p


def read_fits(manifest: Path, channel: str):
    """``(fits [TorranceSparrowParams], skin types, subject IDs)`` of a manifest (errors name the row)."""
    import csv
    import json

    from ...polarisation.separation import PolarisationError
    from ...reflectance import TorranceSparrowParams

    if not manifest.is_file():
        raise FileNotFoundError(f"{manifest}: no such manifest")
    fits, types, subjects = [], [], []
    with manifest.open(newline="", encoding="utf-8-sig") as f:  # -sig: spreadsheets write a byte-order mark
        reader = csv.DictReader(f)
        need = ("subject_id", "skin_type", "polarisation_dir")
        missing = [c for c in need if c not in (reader.fieldnames or [])]
        if missing:
            raise PolarisationError(f"{manifest}: columns {', '.join(need)} are needed; missing "
                                    f"{', '.join(missing)}")
        for i, row in enumerate(reader, start=2):
            row = {k: (v or "").strip() for k, v in row.items() if k is not None}  # short rows: missing = empty
            if not all(row.get(c) for c in need):
                raise PolarisationError(f"{manifest}, line {i}: subject_id, skin_type and polarisation_dir must "
                                        "not be empty")
            folder = Path(row["polarisation_dir"])
            folder = folder if folder.is_absolute() else manifest.parent / folder
            report = folder / "report.json"
            if not report.is_file():
                raise FileNotFoundError(f"{manifest}, line {i}: {report} not found (a skinps polarisation output)")
            try:
                fit = json.loads(report.read_text())["shape_from_specular"]["channels"][channel]["fit"]
            except (KeyError, TypeError, json.JSONDecodeError):
                raise PolarisationError(f"{manifest}, line {i}: {report} holds no {channel} fit; run skinps "
                                        "polarisation --shape-from-specular --fit-specular") from None
            if not isinstance(fit, dict):
                raise PolarisationError(f"{manifest}, line {i}: {report} holds no {channel} fit record")
            if "eta" not in fit or "success" not in fit:
                raise PolarisationError(f"{manifest}, line {i}: {report} was written before fits recorded η and "
                                        "convergence; run skinps polarisation --fit-specular again")
            if not fit["success"]:
                raise PolarisationError(f"{manifest}, line {i}: the {channel} fit in {report} did not converge; "
                                        "refit or leave the row out")
            fits.append(TorranceSparrowParams(rho_s=float(fit["rho_s"]), m=float(fit["m"]), eta=float(fit["eta"])))
            types.append(row["skin_type"])
            subjects.append(row["subject_id"])
    if not fits:
        raise PolarisationError(f"{manifest}: no rows")
    return fits, types, subjects


def run(args) -> int:
    import datetime
    import sys

    from ...errors import UsageError
    from ...io.native import atomic_write
    from ...polarisation.skin_specular import specular_table_from_fits, write_specular_table

    if args.output.suffix.lower() != ".csv":
        raise UsageError(f"--output {args.output}: the table is a .csv file")
    if args.output.resolve() == args.manifest.resolve():
        raise UsageError(f"--output {args.output} is the manifest itself; choose another file")
    md = args.output.with_suffix(".md")
    for path in (args.output, md):
        if path.exists() and not args.overwrite:
            raise FileExistsError(f"{path} exists; refusing to overwrite it (--overwrite)")
    fits, types, subjects = read_fits(args.manifest, args.channel)
    today = datetime.date.today().isoformat()
    source = {t: f"fitted from {args.manifest.name} ({args.channel} channel; subjects "
                 f"{', '.join(sorted({s for s, u in zip(subjects, types) if u == t}))}; {today})" for t in set(types)}
    table = specular_table_from_fits(fits, types, source=source)
    # both written to temporary files first; the Markdown is moved into place only after the CSV was written
    with atomic_write(md, overwrite=args.overwrite) as tmp:
        Path(tmp).write_text(f"# Torrance–Sparrow lobes by skin type\n\n{table.to_markdown()}", encoding="utf-8")
        write_specular_table(table, args.output, overwrite=args.overwrite)
    print(table.to_markdown())
    print(f"wrote {args.output} and {md}", file=sys.stderr)
    return 0
