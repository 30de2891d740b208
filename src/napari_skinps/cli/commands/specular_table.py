"""``skinps specular-table MANIFEST.csv -o table.csv``: Torrance–Sparrow lobes per skin type from your fits.

The manifest lists one acquisition per row (``subject_id,skin_type,polarisation_dir``; paths relative to the
manifest), each a ``skinps polarisation --shape-from-specular --fit-specular`` output folder whose
``report.json`` holds the fitted ρs and m per channel. The table (mean, SD and number of fits per skin type, and
the source: manifest, channel, subjects, date) is written atomically as CSV, with a Markdown copy beside it, and
is used by ``skinps polarisation --specular-table table.csv --skin-type TYPE``.
"""

from __future__ import annotations

from pathlib import Path

from ...errors import OutputExistsError


def add_parser(subparsers):
    p = subparsers.add_parser("specular-table", help="per-skin-type Torrance–Sparrow table from fitted "
                                                     "polarisation outputs (CSV for --specular-table)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("manifest", type=Path, metavar="MANIFEST", help="CSV: subject_id,skin_type,polarisation_dir")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="CSV", help="table to write (.csv)")
    p.add_argument("--channel", default="red", help="channel whose fits are averaged (default red)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing table")
    return p


def run(args) -> int:
    import datetime
    import sys

    from ...errors import UsageError
    from ...io.native import atomic_write
    from ...io.output import check_not_inputs
    from ...polarisation.lobe_tables import read_fit_manifest, specular_table_from_fits, write_specular_table

    if args.output.suffix.lower() != ".csv":
        raise UsageError(f"--output {args.output}: the table is a .csv file")
    if args.output.resolve() == args.manifest.resolve():
        raise UsageError(f"--output {args.output} is the manifest itself; choose another file")
    md = args.output.with_suffix(".md")
    check_not_inputs([md], [args.manifest])  # the Markdown beside it must not be the manifest either
    for path in (args.output, md):
        if path.exists() and not args.overwrite:
            raise OutputExistsError(f"{path} exists; refusing to overwrite it (--overwrite)")
    fits, types, subjects = read_fit_manifest(args.manifest, args.channel)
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
