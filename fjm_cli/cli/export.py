"""`fjm export`: a run's trace as a MATLAB file or a CSV table."""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path
from typing import Annotated, Any

import typer

from fjm_cli.cli.common import QuietOption, fail, invalid_input_exits, out_console

FORMATS = ("mat", "csv")


def _matlab_name(name: str) -> str:
    """A valid MATLAB variable name: letters, digits and _, starting with a letter."""
    s = re.sub(r"\W", "_", name)
    return s if s[:1].isalpha() else f"s_{s}"


def mat_dict(r: Any) -> dict[str, Any]:
    """The variables of the .mat file: every signal (a column, or time x joint for a chain),
    ``units`` and ``metrics`` as structs, ``status``, ``name`` and the resolved experiment as
    YAML text (``experiment``)."""
    from fjm_cli.io.yamlio import dump_yaml

    out: dict[str, Any] = {_matlab_name(k): v for k, v in r.signals.items()}
    out["units"] = {_matlab_name(k): v for k, v in r.units.items()}
    out["metrics"] = {
        k: float("nan") if v is None else v
        for k, v in r.metrics.items()
        if v is None or isinstance(v, int | float)
    }
    out["status"] = r.status
    out["name"] = r.name
    out["experiment"] = dump_yaml(r.experiment)
    return out


def csv_text(r: Any) -> str:
    """One row per recorded time; a header of ``name [unit]`` (a chain's per-joint signals
    as ``name[j] [unit]``), then the values with repr precision (they read back exactly)."""
    cols: list[tuple[str, Any]] = []
    for name, v in r.signals.items():
        unit = r.units.get(name, "")
        if v.ndim == 2:
            cols += [(f"{name}[{j}] [{unit}]", v[:, j]) for j in range(v.shape[1])]
        else:
            cols.append((f"{name} [{unit}]", v))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([c for c, _ in cols])
    for i in range(len(r.signals["time"])):
        w.writerow([repr(float(v[i])) for _, v in cols])
    return buf.getvalue()


def export(
    run: Annotated[Path, typer.Argument(help="A run folder (with trace.h5) or a trace.h5.")],
    fmt: Annotated[
        str, typer.Option("--format", "-F", help="mat (MATLAB, scipy.io.savemat) or csv.")
    ] = "mat",
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="The file to write (default: trace.mat or trace.csv beside the trace).",
        ),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", "-f", help="Replace a file fjm did not write.")
    ] = False,
    quiet: QuietOption = False,
) -> None:
    """Export a run's trace for MATLAB or a spreadsheet.

    mat: one variable per signal (time x joint for a chain), plus the structs units and
    metrics, status, name and experiment (the resolved experiment file as YAML text); load it
    with load('trace.mat'). csv: a header of name [unit], then one row per recorded time.

    Example: fjm export results/paper-cnn --format mat
    """
    from fjm_cli.io.atomic import staged_files
    from fjm_cli.io.trace import read_trace

    if fmt not in FORMATS:
        raise fail(f"--format {fmt!r}: choose one of {', '.join(FORMATS)}")
    trace = run / "trace.h5" if run.is_dir() else run
    if not trace.is_file():
        raise fail(f"{run}: neither a trace nor a run folder with a trace.h5")
    target = out or trace.with_name(f"trace.{fmt}")
    if target.exists() and target.is_dir():
        raise fail(f"--out {target}: is a folder; give a file name")
    if target.suffix != f".{fmt}":
        raise fail(f"--out {target}: a {fmt} file must end in .{fmt}")
    with invalid_input_exits():
        r = read_trace(trace)
        with staged_files(target.parent, force) as (tmp, written):
            staged = tmp / target.name
            if fmt == "mat":
                from scipy.io import savemat

                savemat(staged, mat_dict(r), do_compression=True, oned_as="column")
            else:
                staged.write_text(csv_text(r))
            written.append(staged)
    if not quiet:
        out_console.print(f"wrote {target}", highlight=False)
        if r.status != "ok":
            out_console.print(
                f"(the run {json.dumps(r.status)} at {r.t_end:g} s: the file ends there)",
                highlight=False,
            )
