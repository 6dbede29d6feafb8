"""The `fjm` command."""

from __future__ import annotations

import sys
from typing import Any

import typer
from typer.core import TyperCommand, TyperGroup

from fjm_cli import __version__
from fjm_cli.cli.campaign import campaign
from fjm_cli.cli.collect import collect
from fjm_cli.cli.common import freeze_at_exit, handle_sigterm, required
from fjm_cli.cli.compare import compare
from fjm_cli.cli.export import export
from fjm_cli.cli.init import init_app
from fjm_cli.cli.listing import list_
from fjm_cli.cli.plot import plot
from fjm_cli.cli.run import run
from fjm_cli.cli.scenarios import scenarios
from fjm_cli.cli.sweep import sweep
from fjm_cli.cli.tune import tune
from fjm_cli.cli.validate import validate
from fjm_cli.cli.warm import warm


def _click_errors() -> tuple[tuple[type, ...], tuple[type, ...]]:
    """click's UsageError and ClickException classes: typer >= 0.2x vendors click, older
    typer uses click itself (the floors)."""
    mods = []
    try:
        from typer._click import exceptions as vendored

        mods.append(vendored)
    except ImportError:
        pass
    try:
        from click import exceptions as real

        mods.append(real)
    except ImportError:  # pragma: no cover
        pass
    return tuple(m.UsageError for m in mods), tuple(m.ClickException for m in mods)


class _OneLineErrors(TyperGroup):
    """Usage errors as one complete line on stderr (``error: fjm run: No such option: -x``),
    exit 2, instead of click's usage block whose first line is not the error."""

    def main(self, args: Any = None, prog_name: Any = None, complete_var: Any = None,
             standalone_mode: bool = True, **extra: Any) -> Any:  # fmt: skip
        usage, other = _click_errors()
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except usage as err:
            ctx = getattr(err, "ctx", None)
            if type(err).__name__ == "NoArgsIsHelpError" and ctx is not None:
                typer.echo(ctx.get_help())  # bare `fjm`: the help, as before
                rv = 2
            else:
                where = ctx.command_path if ctx is not None else "fjm"
                hint = f" (see {where} --help)" if ctx is not None else ""
                msg = " ".join(err.format_message().split())
                typer.echo(f"error: {where}: {msg}{hint}", err=True)
                rv = 2
        except other as err:
            typer.echo(f"error: {' '.join(err.format_message().split())}", err=True)
            rv = err.exit_code
        except (typer.Abort, KeyboardInterrupt):
            typer.echo("error: interrupted", err=True)
            rv = 130
        if not standalone_mode:
            return rv
        sys.exit(rv if isinstance(rv, int) else 0)


class _PlainHelp(TyperCommand):
    """Help without the formatter's placeholders: ``Usage: fjm run [OPTIONS] EXPERIMENT``, not
    ``{EXPERIMENT}``; ``PATH... <path>``, not ``<list[Path]>``."""

    def format_help(self, ctx: Any, formatter: Any) -> None:
        super().format_help(ctx, formatter)
        formatter.buffer[:] = [_plain(line) for line in formatter.buffer]


def _plain(text: str) -> str:
    import re

    def name(m: re.Match) -> str:
        inner = m.group(1)
        return inner.upper() if re.fullmatch(r"[a-z_]+", inner) else inner

    text = re.sub(r"\{([A-Za-z][^{}]*)\}", name, text)
    return re.sub(r"<list\[(\w+)\]>", lambda m: f"<{m.group(1).lower()}>...", text)


app = typer.Typer(
    name="fjm",
    cls=_OneLineErrors,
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
    import os

    os.environ.setdefault("MPLBACKEND", "Agg")  # files, never a window (the API leaves it be)
    handle_sigterm()
    freeze_at_exit()


app.command(cls=_PlainHelp)(required("experiment")(run))
app.command(cls=_PlainHelp)(required("experiments")(compare))
app.command(cls=_PlainHelp)(required("experiment")(sweep))
app.command(cls=_PlainHelp)(required("controllers")(scenarios))
app.command(cls=_PlainHelp)(required("experiment")(tune))
app.command(cls=_PlainHelp)(required("experiments")(campaign))
app.command(cls=_PlainHelp)(required("paths")(plot))
app.command(cls=_PlainHelp)(required("experiment")(validate))
app.command(cls=_PlainHelp)(required("folders")(collect))
app.command(cls=_PlainHelp)(required("run")(export))
app.command("list", cls=_PlainHelp)(list_)
app.command(cls=_PlainHelp)(warm)
app.add_typer(init_app, name="init")


if __name__ == "__main__":
    app()
