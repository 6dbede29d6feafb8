"""`fjm scenarios`: every controller under every uncertainty scenario."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fjm_cli.cli.common import (
    EXIT_OK,
    ForceOption,
    JsonOption,
    QuietOption,
    err_console,
    fail,
    invalid_input_exits,
    out_console,
    print_json,
)


def scenarios(
    controllers: Annotated[
        list[Path], typer.Argument(help="Controller experiment files.", metavar="A.yaml ...")
    ],
    scenario: Annotated[
        list[Path] | None,
        typer.Option(
            "--scenario",
            "-S",
            metavar="FILE",
            help="A scenario overlay (repeatable); default: every file of configs/scenarios/.",
        ),
    ] = None,
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Output folder.", file_okay=False)
    ] = Path("results/scenarios"),
    plots: Annotated[bool, typer.Option(help="Draw each scenario's figures.")] = True,
    force: ForceOption = False,
    quiet: QuietOption = False,
    json_: JsonOption = False,
) -> None:
    """Run each controller under each scenario overlay (one comparison per scenario, in
    OUT/<scenario>/) and write OUT/summary.csv and OUT/summary.md: one row per scenario and
    controller. Diverged runs are rows, not failures. OUT is written as a whole when every run
    is done; an existing OUT is replaced only with --force, and only if fjm wrote all of it.

    Example: fjm scenarios configs/paper/cnn.yaml configs/robust/cnn.yaml
    -S configs/scenarios/payload.yaml
    """
    from fjm_cli.io.config import SHIPPED
    from fjm_cli.studies.runs import to_markdown
    from fjm_cli.studies.scenarios import run_scenarios

    here = sorted(Path("configs/scenarios").glob("*.yaml"))
    files = scenario or here or sorted((SHIPPED / "scenarios").glob("*.yaml"))
    if not files:
        raise fail("no scenario: give --scenario FILE (configs/scenarios/ holds none here)")

    def show(name: str, results) -> None:
        if not quiet and not json_:
            line = ", ".join(f"{r.name} {r.status}" for r in results)
            err_console.print(f"{name}: {line}", highlight=False)

    with invalid_input_exits():
        header, body = run_scenarios(list(controllers), list(files), out, plots, show, force)
    if json_:
        print_json({"folder": str(out), "rows": [dict(zip(header, b, strict=True)) for b in body]})
    elif not quiet:
        typer.echo(to_markdown(header, body))
        out_console.print(f"wrote {out}/summary.md", highlight=False)
    raise typer.Exit(EXIT_OK)
