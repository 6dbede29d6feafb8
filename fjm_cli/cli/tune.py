"""`fjm tune`: gain tuning by optimisation on an Optuna study, resumable."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fjm_cli.cli.common import (
    EXIT_ENVIRONMENT,
    EXIT_OK,
    ExecutorOption,
    LazyProgress,
    OutOption,
    OverlayOption,
    QuietOption,
    SchedulerOption,
    SetOption,
    checked_jobs,
    fail,
    invalid_input_exits,
    out_console,
)


def tune(
    experiment: Annotated[Path, typer.Argument(help="Base experiment file (YAML).")],
    param: Annotated[
        list[str],
        typer.Option(
            "--param",
            "-p",
            metavar="PATH=LO..HI",
            help="A tuned field and its range. PATH may be a+b (set together) or a.b.* (every "
            "field of a section: controller.gains.* tunes k1..k4 as one). Repeatable.",
        ),
    ],
    objective: Annotated[
        str,
        typer.Option(
            help="What to minimise: a metric, or +, -, * and / of metrics and numbers, e.g. "
            "itae+0.1*tau_variation.",
        ),
    ] = "itae",
    constraint: Annotated[
        list[str] | None,
        typer.Option(
            "--constraint",
            "-c",
            metavar="EXPR<=NUMBER",
            help="A constraint on the metrics, e.g. max_abs_tau<=0.5 (also <, >=, >). "
            "Repeatable. Infeasible trials never count as the best.",
        ),
    ] = None,
    trials: Annotated[int, typer.Option(help="Finished trials the study should reach.")] = 50,
    sampler: Annotated[str, typer.Option(help="tpe or cmaes (Optuna's samplers).")] = "tpe",
    seed: Annotated[int, typer.Option(help="Seed of the sampler.")] = 0,
    jobs: Annotated[
        int | None, typer.Option("--jobs", "-j", help="Trials in parallel (default: all cores).")
    ] = None,
    executor: ExecutorOption = "local",
    scheduler: SchedulerOption = None,
    set_: SetOption = None,
    overlay: OverlayOption = None,
    out: OutOption = None,
    quiet: QuietOption = False,
) -> None:
    """Tune fields of an experiment by optimisation (Optuna, TPE or CMA-ES), minimising an
    objective of the metrics under optional constraints.

    The study lives in DIR/study.db (SQLite): running the same command again continues it,
    losing at most the trials that were in flight. Every finished trial is a row of
    DIR/results.csv in the sweep format (fjm plot DIR draws it). A diverged trial is pruned
    with its time and never counts as good. At the end DIR/best.yaml is the experiment with the
    best parameters, ready for fjm run, beside convergence.png and importance.png.

    Example: fjm tune configs/paper/cnn.yaml --param 'controller.gains.*=0.5..3.0'
    --objective itae --trials 40 --out results/tune/cnn
    """
    import hashlib
    import json

    from fjm_cli.io.config import load_experiment
    from fjm_cli.io.extras import MissingExtraError, need
    from fjm_cli.studies.tune import run_tune

    try:
        need("optuna", "tune", "fjm tune")
    except MissingExtraError as err:
        raise fail(str(err), EXIT_ENVIRONMENT) from None
    if executor not in {"local", "dask"}:
        raise fail(f"--executor {executor!r}: expected local or dask")
    jobs = checked_jobs(jobs, executor)
    resume = "finished trials are kept: run the same command again to continue"
    with invalid_input_exits(on_interrupt=resume):
        exp = load_experiment(experiment, set_ or [], overlay)
        if out is None:
            key = json.dumps([exp.digest(), param, objective, constraint, sampler, seed])
            out = (
                Path("results/tune") / f"{exp.name}-{hashlib.sha256(key.encode()).hexdigest()[:8]}"
            )
        with LazyProgress("tune", delay=0.5) as bar:

            def show(p) -> None:
                best = "-" if p.best is None else f"{p.best:.4g}"
                bar.update(p.done, p.total, f"best {best}  diverged {p.diverged}")

            folder, prog = run_tune(
                experiment,
                param,
                out,
                objective,
                constraint or [],
                trials,
                jobs,
                seed,
                sampler,
                set_,
                overlay,
                executor,
                scheduler,
                show,
            )
    if not quiet:
        out_console.print(
            f"{prog.done} trials: {prog.done - prog.resumed} run, {prog.resumed} resumed"
            + (f" ({prog.lost} lost in flight, asked again)" if prog.lost else "")
            + f", {prog.diverged} diverged, {prog.errors} invalid",
            highlight=False,
        )
        best = folder / "best.yaml"
        if best.exists():
            out_console.print(best.read_text().split("\n", 2)[0].lstrip("# "), highlight=False)
            out_console.print(f"wrote {best}; fjm run {best} reproduces it", highlight=False)
        else:
            out_console.print("no trial finished with a finite, feasible objective")
    raise typer.Exit(EXIT_OK)
