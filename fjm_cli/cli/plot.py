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


def _sweep_points(folder: Path, points: str) -> list[tuple[Path, str]]:
    """(trace, label) of the sweep rows that ``--points`` names, from the traces that
    ``fjm sweep --save-traces`` kept; the label is the row's swept values."""
    with open(folder / "results.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        rows = {int(row["point"]): row for row in reader}
        cols = list(reader.fieldnames or [])
    swept = cols[1 : cols.index("status")] if "status" in cols else []
    found = []
    for tok in (s.strip() for s in points.split(",")):
        if not tok.isdigit():
            raise ValueError(f"--points {points}: {tok!r} is not a point number")
        if int(tok) not in rows:
            raise ValueError(f"{folder / 'results.csv'}: no row for point {tok}")
        trace = folder / "traces" / f"point-{int(tok):05d}.h5"
        if not trace.is_file():
            raise ValueError(
                f"{trace}: point {tok} kept no trace (run the sweep with --save-traces)"
            )
        row = rows[int(tok)]
        found.append((trace, f"point {tok}: " + ", ".join(f"{c}={row[c]}" for c in swept)))
    return found


def _traces_of(path: Path) -> tuple[list[Path], Path]:
    """(traces, default folder for the figures) of a trace, a run or a comparison folder."""
    if path.is_file():
        return [path], path.parent
    if (path / "comparison.csv").is_file():
        return _comparison_traces(path), path
    if (path / "trace.h5").is_file():
        return [path / "trace.h5"], path
    raise ValueError(
        f"{path}: neither a trace, a run folder (trace.h5), a comparison (comparison.csv) "
        "nor a sweep (sweep.yaml)"
    )


def plot(
    paths: Annotated[
        list[Path],
        typer.Argument(
            help="A run folder, a trace.h5, a comparison or a sweep folder; or several runs "
            "and comparisons, drawn together (with --out).",
            show_default=False,
            metavar="PATH",
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="Folder for the figures (default: PATH; needed for several).",
            show_default=False,
        ),
    ] = None,
    fmt: FormatOption = "png",
    metric: Annotated[str, typer.Option(help="Metric of sweep figures.")] = "itae",
    points: Annotated[
        str | None,
        typer.Option(
            help="Sweep rows to overlay as runs, e.g. 0,4,9 (from the traces of a sweep run "
            "with --save-traces), instead of the sweep's metric figure.",
            show_default=False,
        ),
    ] = None,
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
    alpha_hat with the weight norms. Several runs (or comparisons) are overlaid in the same
    figures from their traces, without running anything again:
    fjm plot results/paper-cnn-* results/robust-cnn-* --out results/overlay. For a sweep: the
    metric against the swept parameter, or a stability map for two parameters; with
    --points 0,4,9 the saved traces of those rows, overlaid like runs. For a campaign: the
    CDF of max_ss_error per controller and the paired scatter.

    A figure never replaces a file that fjm did not write (use --force); if one would,
    nothing is written.
    """
    from fjm_cli.io.atomic import staged_files
    from fjm_cli.io.trace import read_trace
    from fjm_cli.viz.plotting import all_figures

    fmt = check_format(fmt)
    for path in paths:
        if not path.exists():
            raise fail(f"{path}: no such file or folder")
    if out is not None and out.exists() and not out.is_dir():
        raise fail(f"--out {out}: exists and is not a folder")
    if len(paths) > 1 and out is None:
        raise fail(f"{len(paths)} paths: say where their figures go with --out FOLDER")
    with invalid_input_exits():
        sweeps = [p for p in paths if p.is_dir() and (p / "sweep.yaml").is_file()]
        if sweeps and len(paths) > 1:
            raise ValueError(f"{sweeps[0]}: a sweep is drawn alone, not over other runs")
        campaigns = [p for p in paths if p.is_dir() and (p / "campaign.json").is_file()]
        if campaigns:
            if len(paths) > 1 or points is not None:
                raise ValueError(f"{campaigns[0]}: a campaign is drawn alone")
            from fjm_cli.viz.campaign_plots import campaign_figures

            with staged_files(out or campaigns[0], force) as (tmp, written):
                written += campaign_figures(campaigns[0], tmp, fmt)
        elif points is not None and not sweeps:
            raise ValueError(f"--points {points}: names rows of a sweep folder (sweep.yaml)")
        elif sweeps and points is not None:
            from dataclasses import replace

            chosen = _sweep_points(sweeps[0], points)
            results = [replace(read_trace(t), name=label) for t, label in chosen]
            with staged_files(out or sweeps[0] / "points", force) as (tmp, written):
                written += all_figures(results, tmp, fmt)
        elif sweeps:
            from fjm_cli.viz.sweep_plots import sweep_figures

            with staged_files(out or sweeps[0], force) as (tmp, written):
                written += sweep_figures(sweeps[0], tmp, fmt, metric)
        else:
            traces: list[Path] = []
            default_out = None
            for path in paths:
                found, folder = _traces_of(path)
                traces += found
                default_out = default_out or folder
            results = [read_trace(t) for t in traces]
            names = [r.name for r in results]
            twice = sorted({n for n in names if names.count(n) > 1})
            if twice:
                raise ValueError(
                    f"two runs are both named {twice[0]!r}: their lines could not be told apart"
                )
            with staged_files(out or default_out, force) as (tmp, written):
                written += all_figures(results, tmp, fmt)
    if not quiet:
        for w in written:
            out_console.print(f"wrote {w}", highlight=False)
