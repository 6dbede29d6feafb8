"""The `fjm` command."""

from __future__ import annotations

import typer

from fjm_cli import __version__
from fjm_cli.cli.collect import collect
from fjm_cli.cli.common import handle_sigterm
from fjm_cli.cli.compare import compare
from fjm_cli.cli.plot import plot
from fjm_cli.cli.run import run
from fjm_cli.cli.scenarios import scenarios
from fjm_cli.cli.sweep import sweep
from fjm_cli.cli.tune import tune
from fjm_cli.cli.validate import validate

app = typer.Typer(
    name="fjm",
    help="Adaptive neural-network backstepping control of a flexible-joint manipulator: run, "
    "compare, sweep, tune and plot experiments described in YAML files.\n\n"
    "Exit codes: 0 finished, 1 diverged, 2 invalid input, 3 comparison gate failed, "
    "4 the environment failed (permission, disk full, unreadable file).",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"fjm {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """fjm: experiment runner for flexible-joint manipulator control."""
    handle_sigterm()


app.command()(run)
app.command()(compare)
app.command()(sweep)
app.command()(scenarios)
app.command()(tune)
app.command()(plot)
app.command()(validate)
app.command()(collect)


if __name__ == "__main__":
    app()
