"""`fjm collect`: the metrics and key settings of many runs in one table."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fjm_cli.cli.common import (
    EXIT_ENVIRONMENT,
    EXIT_OK,
    err_console,
    fail,
    invalid_input_exits,
    labelled,
    out_console,
)


def check_table_target(out: Path, force: bool, ours) -> None:
    """Refuse to replace a folder, a file of an fjm folder, or (without --force) a file that
    is not one of this command's own tables."""
    from fjm_cli.io.atomic import owning_fjm_folder

    if out.is_dir():
        raise fail(f"--out {out}: is a folder; give a file name")
    owner = owning_fjm_folder(out)
    if out.exists() and owner is not None:
        raise fail(
            f"--out {out}: belongs to the fjm folder {owner}; choose a file outside it",
        )
    if out.exists() and not force and not ours(out):
        raise fail(f"--out {out}: exists and fjm collect did not write it (use --force)")


def collect(
    folders: Annotated[
        list[Path], typer.Argument(help="Run, comparison, sweep or tune folders (searched).")
    ],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="The table: a .csv or .parquet file.")
    ] = Path("runs.csv"),
    force: Annotated[
        bool, typer.Option("--force", "-f", help="Replace an existing file fjm did not write.")
    ] = False,
) -> None:
    """Gather every run (metrics.json) and sweep or tune point (results.csv) found under the
    folders into one table: source, name, key settings (controller, network, gains, leakage
    or sigma, reference, step), status, t_end and every metric.

    An existing --out is replaced only if it is an earlier collect table, or with --force;
    a file that belongs to an fjm folder (a sweep's results.csv) is never replaced. A folder
    whose files are damaged is skipped with a warning.

    Example: fjm collect results/ --out results/runs.csv
    """
    from fjm_cli.io.atomic import atomic_path, write_text
    from fjm_cli.studies.collect import COLUMNS, collect, is_collect_table, to_csv

    suffix = out.suffix.lower()
    if suffix not in {".csv", ".parquet"}:
        raise fail(f"--out {out}: expected a .csv or .parquet file")
    check_table_target(out, force, is_collect_table)
    for f in folders:
        if not f.exists():
            raise fail(f"{f}: no such folder")
        if not f.is_dir():
            raise fail(f"{f}: not a folder (collect searches folders)")

    def warn(text: str) -> None:
        err_console.print(labelled("warning:", "yellow", text), highlight=False)

    with invalid_input_exits():
        rows = collect(folders, warn)
        if suffix == ".csv":
            write_text(out, to_csv(rows))
        else:
            from fjm_cli.io.extras import MissingExtraError, need

            try:
                pd = need("pandas", "data", f"--out {out} (parquet)")
                need("pyarrow", "data", f"--out {out} (parquet)")
            except MissingExtraError as err:
                raise fail(str(err), EXIT_ENVIRONMENT) from None
            df = pd.DataFrame(rows, columns=list(COLUMNS))
            with atomic_path(out) as tmp:
                df.to_parquet(tmp)
    out_console.print(
        f"{len(rows)} runs from {len(folders)} folder(s): wrote {out}", highlight=False
    )
    raise typer.Exit(EXIT_OK)
