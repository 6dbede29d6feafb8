"""`fjm sweep`: every combination of parameter values, in parallel, resumable."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fjm_cli.cli.common import (
    EXIT_OK,
    ExecutorOption,
    JsonOption,
    LazyProgress,
    OutOption,
    OverlayOption,
    QuietOption,
    SchedulerOption,
    SetOption,
    checked_jobs,
    err_console,
    fail,
    invalid_input_exits,
    out_console,
    print_json,
)


def sweep(
    experiment: Annotated[Path, typer.Argument(help="Base experiment file (YAML).")],
    param: Annotated[
        list[str],
        typer.Option(
            "--param",
            "-p",
            metavar="PATH=VALUES",
            help="A swept field: PATH=V1,V2,... (a list), PATH=START:STOP:NUM (evenly spaced) "
            "or PATH=LO..HI (with --random). PATH may be a+b (set together) or a.b.* (every "
            "field of a section, e.g. controller.gains.*). Repeatable; the grid is the product.",
        ),
    ],
    set_: SetOption = None,
    overlay: OverlayOption = None,
    out: OutOption = None,
    jobs: Annotated[
        int | None, typer.Option("--jobs", "-j", help="Worker processes (default: all cores).")
    ] = None,
    random: Annotated[
        int | None, typer.Option(help="Draw N random points instead of the full grid.")
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of --random.")] = 0,
    save_traces: Annotated[
        bool, typer.Option(help="Write traces/point-NNNNN.h5 per point.")
    ] = False,
    executor: ExecutorOption = "local",
    scheduler: SchedulerOption = None,
    batch: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="Points per unit of work (default: chosen, up to 64, at least two units per job). "
            "Points of the paper controller, model-neural, the PD, exact (single link) or none, "
            "on the single link or a chain, that share their structure run in one vectorised "
            "loop, up to 128 of the unit's points at once "
            "(docs/speed.md says which); 1 runs them one by one. "
            "The results are the same to the last bit.",
        ),
    ] = None,
    metric: Annotated[str, typer.Option(help="Metric of the summary and figures.")] = "itae",
    plots: Annotated[bool, typer.Option(help="Draw the sweep figure when done.")] = True,
    quiet: QuietOption = False,
    json_: JsonOption = False,
) -> None:
    """Run every combination of the --param values; one row per point in DIR/results.csv.

    Running the same command again continues an interrupted sweep: finished points are kept and
    not computed again. A diverged point is a row with status diverged; a failing point is a
    row with status error and its message. DIR defaults to results/sweeps/<name>-<hash>.

    Example: fjm sweep configs/paper/cnn.yaml --param controller.gains.*=0.5:3.0:6
    --param controller.adaptation.leakage=0.01,0.1
    """
    import hashlib
    import json

    from fjm_cli.core.metrics import METRIC_KEYS
    from fjm_cli.io.config import load_experiment
    from fjm_cli.studies.sweep import run_sweep
    from fjm_cli.studies.sweep_summary import write_summary

    if executor not in {"local", "dask"}:
        raise typer.BadParameter("expected local or dask", param_hint="--executor")
    if metric not in METRIC_KEYS:
        raise fail(f"--metric {metric!r}: unknown metric; choose from {', '.join(METRIC_KEYS)}")
    jobs = checked_jobs(jobs, executor)
    resume = "finished points are kept: run the same command again to continue"
    with invalid_input_exits(on_interrupt=resume):
        exp = load_experiment(experiment, set_ or [], overlay)
        if out is None:
            key = json.dumps([exp.digest(), param, random, seed])
            out = (
                Path("results/sweeps")
                / f"{exp.name}-{hashlib.sha256(key.encode()).hexdigest()[:8]}"
            )
        with LazyProgress("sweep", delay=0.5) as bar:

            def show(p) -> None:
                bar.update(p.done, p.total, f"diverged {p.diverged}  errors {p.errors}")

            folder, prog = run_sweep(
                experiment,
                param,
                out,
                set_,
                jobs,
                random,
                seed,
                save_traces,
                executor,
                scheduler,
                show,
                overlay,
                batch,
            )
        summary = write_summary(out, metric)
        written = []
        if plots:
            from fjm_cli.viz.sweep_plots import sweep_figures

            try:
                written = sweep_figures(out, out, "png", metric)
            except ValueError as err:  # e.g. only categorical parameters: nothing to draw
                written = []
                if not quiet:
                    err_console.print(f"no figure: {err}", highlight=False)
    if json_:
        print_json(
            {
                "folder": str(folder.folder),
                "results": str(folder.results),
                "points": prog.total,
                "computed": prog.total - prog.skipped,
                "resumed": prog.skipped,
                "diverged": prog.diverged,
                "errors": prog.errors,
                "dropped": prog.dropped,
                "figures": [str(w) for w in written],
            }
        )
    elif not quiet:
        out_console.print(
            f"{prog.total} points: {prog.total - prog.skipped} computed, {prog.skipped} resumed, "
            f"{prog.diverged} diverged, {prog.errors} errors"
            + (
                f"; {prog.dropped} rows of results.csv did not match the spec and were recomputed"
                if prog.dropped
                else ""
            ),
            highlight=False,
        )
        typer.echo(summary)
        for w in written:
            out_console.print(f"wrote {w}", highlight=False)
        out_console.print(f"wrote {folder.results}", highlight=False)
    raise typer.Exit(EXIT_OK)
