"""`fjm collect`: the metrics and key settings of many runs in one table."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fjm_cli.cli.common import EXIT_OK, fail, invalid_input_exits, out_console


def collect(
    folders: Annotated[
        list[Path], typer.Argument(help="Run, comparison, sweep or tune folders (searched).")
    ],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="The table: a .csv or .parquet file.")
    ] = Path("runs.csv"),
) -> None:
    """Gather every run (metrics.json) and sweep or tune point (results.csv) found under the
    folders into one table: source, name, key settings (controller, network, gains, leakage
    or sigma, reference, step), status, t_end and every metric.

    Example: fjm collect results/ --out results/runs.csv
    """
    from fjm_cli.atomic import atomic_path, write_text
    from fjm_cli.collect import COLUMNS, collect, to_csv

    suffix = out.suffix.lower()
    if suffix not in {".csv", ".parquet"}:
        raise fail(f"--out {out}: expected a .csv or .parquet file")
    with invalid_input_exits():
        rows = collect(folders)
        if suffix == ".csv":
            write_text(out, to_csv(rows))
        else:
            try:
                import pandas as pd

                df = pd.DataFrame(rows, columns=list(COLUMNS))
                with atomic_path(out) as tmp:
                    df.to_parquet(tmp)
            except ImportError as err:
                raise fail(f"--out {out}: parquet needs pandas and pyarrow ({err.name})") from None
    out_console.print(
        f"{len(rows)} runs from {len(folders)} folder(s): wrote {out}", highlight=False
    )
    raise typer.Exit(EXIT_OK)
