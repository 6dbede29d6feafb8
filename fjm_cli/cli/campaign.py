"""`fjm campaign`: paired Monte Carlo over a space of uncertainties, with intervals."""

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
    QuietOption,
    SchedulerOption,
    SetOption,
    checked_jobs,
    invalid_input_exits,
    out_console,
    print_json,
)


def campaign(
    experiments: Annotated[
        list[Path],
        typer.Argument(help="One or more experiment files (the controllers).", metavar="A.yaml"),
    ],
    space: Annotated[
        Path,
        typer.Option(
            help="The space file: an overlay and the distributions of fields, e.g. "
            "uncertainty.parameters.mass.steps.0.change: uniform(0.0, 0.5).",
            show_default=False,
        ),
    ],
    draws: Annotated[int, typer.Option(help="Random draws, the same for every controller.")] = 100,
    seed: Annotated[int, typer.Option(help="Seed of the draws (numpy SeedSequence).")] = 0,
    tolerance: Annotated[
        float, typer.Option(help="A success is bounded with max_ss_error at most this [rad].")
    ] = 0.01,
    set_: SetOption = None,
    out: OutOption = None,
    jobs: Annotated[
        int | None, typer.Option("--jobs", "-j", help="Worker processes (default: all cores).")
    ] = None,
    executor: ExecutorOption = "local",
    scheduler: SchedulerOption = None,
    only: Annotated[
        int | None,
        typer.Option(help="Run draw I alone for every controller, print it, write nothing."),
    ] = None,
    plots: Annotated[bool, typer.Option(help="Draw the CDF and the paired scatter.")] = True,
    quiet: QuietOption = False,
    json_: JsonOption = False,
) -> None:
    """Run every controller on the same random draws of the uncertainty (common random numbers)
    and report success rates and quantiles with 95 % intervals, and paired tests.

    Writes DIR/results.csv (one row per controller and draw, the sweep's columns),
    DIR/campaign.md and campaign.json (per controller: success rate with a Wilson interval;
    median, p90 and worst of max_ss_error, itae and tau_variation with bootstrap intervals;
    per pair: the paired win rate and the Wilcoxon signed-rank p-value, Holm-corrected),
    campaign_ecdf.png and campaign_pairs.png, and DIR/draws/NNNN.yaml: draw N as an overlay,
    so that fjm run A.yaml --overlay DIR/draws/0017.yaml gives its row again. Running the same
    command again continues an interrupted campaign. DIR defaults to
    results/campaigns/<space>-<hash>.

    Example: fjm campaign paper/cnn baselines/pd robust/cnn --space campaigns/uncertain
    --draws 200
    """
    import hashlib
    import json

    from fjm_cli.studies.campaign import load_space, run_campaign
    from fjm_cli.studies.campaign import only as only_draw

    if executor not in {"local", "dask"}:
        raise typer.BadParameter("expected local or dask", param_hint="--executor")
    jobs = checked_jobs(jobs, executor)
    with invalid_input_exits(on_interrupt="finished draws are kept: run it again to continue"):
        if only is not None:
            _, overlay, results = only_draw(experiments, space, seed, only, set_ or [])
            if json_:
                print_json({"draw": only, "overlay": overlay, "metrics": dict(results)})
            else:
                from fjm_cli.io.config import dump_yaml

                typer.echo(f"draw {only} (seed {seed}) as an overlay:")
                typer.echo(dump_yaml(overlay).rstrip())
                for name, m in results:
                    typer.echo(
                        f"{name:<24} {m['status']:<9} max_ss_error {m.get('max_ss_error')}  "
                        f"itae {m.get('itae')}  tau_variation {m.get('tau_variation')}"
                    )
            raise typer.Exit(EXIT_OK)
        sp = load_space(space)
        if out is None:
            key = json.dumps([str(e) for e in experiments] + [sp.source, draws, seed, set_])
            out = Path("results/campaigns") / (
                f"{sp.name}-{hashlib.sha256(key.encode()).hexdigest()[:8]}"
            )
        with LazyProgress("campaign", delay=0.5) as bar:
            result = run_campaign(
                experiments, space, draws, seed, out, set_, jobs, executor, scheduler,
                tolerance, on_progress=lambda done, total: bar.update(done, total),
            )  # fmt: skip
        written = []
        if plots:
            from fjm_cli.viz.campaign_plots import campaign_figures

            written = campaign_figures(out, out)
    if json_:
        from fjm_cli.io.atomic import json_safe

        p = result.progress
        print_json({"folder": str(out), "runs": p.total, "computed": p.total - p.skipped,
                    "resumed": p.skipped, **json_safe(result.summary)[0]})  # fmt: skip
        raise typer.Exit(EXIT_OK)
    if not quiet:
        p = result.progress
        out_console.print(
            f"{p.total} runs ({len(result.names)} controllers x {draws} draws): "
            f"{p.total - p.skipped} computed, {p.skipped} resumed, {p.diverged} diverged, "
            f"{p.errors} errors",
            highlight=False,
        )
        typer.echo((out / "campaign.md").read_text().split("\n## ", 1)[0].rstrip())
        for w in [*written, out / "campaign.md", out / "results.csv"]:
            out_console.print(f"wrote {w}", highlight=False)
    raise typer.Exit(EXIT_OK)
