"""`fjm run`: one closed loop."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fjm_cli.cli.common import (
    EXIT_DIVERGED,
    EXIT_OK,
    ForceOption,
    LazyProgress,
    OutOption,
    OverlayOption,
    QuietOption,
    SetOption,
    invalid_input_exits,
    metrics_table,
    out_console,
    step_progress,
)


def run(
    experiment: Annotated[
        Path, typer.Argument(help="Experiment file (YAML).", metavar="EXPERIMENT")
    ],
    set_: SetOption = None,
    overlay: OverlayOption = None,
    out: OutOption = None,
    force: ForceOption = False,
    quiet: QuietOption = False,
) -> None:
    """Run one closed loop and write trace.h5, metrics.json and config.yaml.

    The output folder defaults to results/<name>-<hash of the resolved experiment>, so the same
    experiment always lands in the same place. Exit 0 when the run finished, 1 when it diverged,
    2 when the input was invalid.

    Example: fjm run configs/paper/cnn.yaml --set controller.gains.k1=2.0
    """
    from fjm_cli.config import load_experiment
    from fjm_cli.runs import default_run_dir, run_to_dir

    with invalid_input_exits():
        exp = load_experiment(experiment, set_ or [], overlay)
        folder = out or default_run_dir(exp)
        with LazyProgress(f"run {exp.name}") as bar:
            result = run_to_dir(exp, folder, force, step_progress(bar))
    if not quiet:
        out_console.print(metrics_table(result.metrics, f"{exp.name}: {result.status}"))
        out_console.print(f"wrote {folder}/", highlight=False)
    raise typer.Exit(EXIT_OK if result.ok else EXIT_DIVERGED)
