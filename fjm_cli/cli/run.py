"""`fjm run`: one closed loop."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fjm_cli.cli.common import (
    EXIT_DIVERGED,
    EXIT_OK,
    ForceOption,
    JsonOption,
    LazyProgress,
    OutOption,
    OverlayOption,
    QuietOption,
    SetOption,
    invalid_input_exits,
    metrics_table,
    out_console,
    print_json,
    step_progress,
)


def run(
    experiment: Annotated[
        Path,
        typer.Argument(
            help="Experiment file (YAML), or a shipped name such as paper/cnn (fjm list shows "
            "them; a local file of that name is used first).",
            metavar="EXPERIMENT",
        ),
    ],
    set_: SetOption = None,
    overlay: OverlayOption = None,
    out: OutOption = None,
    force: ForceOption = False,
    quiet: QuietOption = False,
    json_: JsonOption = False,
) -> None:
    """Run one closed loop and write trace.h5, metrics.json and config.yaml.

    The output folder defaults to results/<name>-<hash of the resolved experiment>, so the same
    experiment always lands in the same place; running it again is a cache hit that says so
    (--force recomputes). Exit 0 when the run finished, 1 when it diverged, 2 when the input was
    invalid, 4 when the environment failed.

    Example: fjm run configs/paper/cnn.yaml --set controller.gains.k1=2.0
    """
    from fjm_cli.io.config import load_experiment

    with invalid_input_exits():
        exp = load_experiment(experiment, set_ or [], overlay)
        from fjm_cli.sim import precompile

        precompile.ahead(exp)  # a first compile's helper process, while numba loads here
        from fjm_cli.studies.runs import cached_run, default_run_dir, run_to_dir

        folder = out or default_run_dir(exp)
        cached = None if force else cached_run(exp, folder)
        if cached is None:
            with LazyProgress(f"run {exp.name}") as bar:
                metrics = run_to_dir(exp, folder, force, step_progress(bar)).metrics
        else:
            metrics = {k: v for k, v in cached.items() if k != "provenance"}
    status = metrics["status"]
    if json_:
        print_json({"folder": str(folder), "cached": cached is not None, "metrics": metrics})
    elif not quiet:
        out_console.print(metrics_table(metrics, f"{exp.name}: {status}"))
        if cached is not None:
            out_console.print(
                f"cached: {folder}/ already holds this experiment's run (--force recomputes)",
                highlight=False,
            )
        else:
            out_console.print(f"wrote {folder}/", highlight=False)
    raise typer.Exit(EXIT_OK if status == "ok" else EXIT_DIVERGED)
