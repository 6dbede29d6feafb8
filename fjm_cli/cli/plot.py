"""`fjm plot`: figures from a run folder, a trace, a comparison or a sweep."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Annotated

import typer

from fjm_cli.cli.common import (
    FormatOption,
    QuietOption,
    check_format,
    fail,
    invalid_input_exits,
    out_console,
)


def _comparison_traces(folder: Path) -> list[Path]:
    with open(folder / "comparison.csv", newline="") as fh:
        names = [row["experiment"] for row in csv.DictReader(fh)]
    return [folder / "runs" / n / "trace.h5" for n in names]


def plot(
    path: Annotated[
        Path, typer.Argument(help="A run folder, a trace.h5, a comparison or a sweep folder.")
    ],
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Folder for the figures (default: PATH).")
    ] = None,
    fmt: FormatOption = "png",
    metric: Annotated[str, typer.Option(help="Metric of sweep figures.")] = "itae",
    force: Annotated[
        bool,
        typer.Option(
            "--force", "-f", help="Replace files of the same name that fjm did not write."
        ),
    ] = False,
    quiet: QuietOption = False,
) -> None:
    """Draw figures (PNG, or PDF with --format pdf).

    For a run or a comparison: Fig. 1-4 of the paper (link states, motor states, tracking,
    tracking error), the torque, each network's output against the function it learns, and
    alpha_hat with the weight norms. For a sweep: the metric against the swept parameter, or a
    stability map for two parameters.

    A figure never replaces a file that fjm did not write (use --force); if one would,
    nothing is written.
    """
    from fjm_cli.io.atomic import staged_files
    from fjm_cli.io.trace import read_trace
    from fjm_cli.viz.plotting import all_figures

    fmt = check_format(fmt)
    if not path.exists():
        raise fail(f"{path}: no such file or folder")
    if out is not None and out.exists() and not out.is_dir():
        raise fail(f"--out {out}: exists and is not a folder")
    with invalid_input_exits():
        if path.is_dir() and (path / "sweep.yaml").is_file():
            from fjm_cli.viz.sweep_plots import sweep_figures

            with staged_files(out or path, force) as (tmp, written):
                written += sweep_figures(path, tmp, fmt, metric)
        else:
            if path.is_file():
                traces, default_out = [path], path.parent
            elif (path / "comparison.csv").is_file():
                traces, default_out = _comparison_traces(path), path
            elif (path / "trace.h5").is_file():
                traces, default_out = [path / "trace.h5"], path
            else:
                raise ValueError(
                    f"{path}: neither a trace, a run folder (trace.h5), a comparison "
                    "(comparison.csv) nor a sweep (sweep.yaml)"
                )
            results = [read_trace(t) for t in traces]
            with staged_files(out or default_out, force) as (tmp, written):
                written += all_figures(results, tmp, fmt)
    if not quiet:
        for w in written:
            out_console.print(f"wrote {w}", highlight=False)
