"""`fjm init controller NAME`: a commented template plugin that runs as written."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated

import typer

from fjm_cli.cli.common import EXIT_OK, fail, invalid_input_exits, out_console, required

init_app = typer.Typer(
    help="Write starting points: `fjm init controller NAME` writes NAME.py, a controller "
    "plugin (see `controller: {kind: plugin, module: NAME.py}`).",
    no_args_is_help=True,
)


@init_app.command("controller")
@required("name", command="init controller")
def controller(
    name: Annotated[str, typer.Argument(help="The plugin's name: NAME.py is written.")],
    folder: Annotated[
        Path, typer.Option("--out", "-o", help="Folder to write NAME.py into.", file_okay=False)
    ] = Path("."),
) -> None:
    """Write NAME.py: a controller plugin (a motor PD with an integral state, commented) that
    runs as written. Use it with

    controller: {kind: plugin, module: NAME.py, params: {kp: 40.0}}

    in an experiment file next to it. An existing file is never replaced.
    """
    from fjm_cli.controllers.plugin import template
    from fjm_cli.io.atomic import write_text

    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise fail(f"{name!r}: a plugin name is letters, digits and _ (a Python identifier)")
    target = folder / f"{name}.py"
    if target.exists():
        raise fail(f"{target}: exists; choose another name or --out")
    with invalid_input_exits():
        write_text(target, template(name))
    out_console.print(
        f"wrote {target}; use it with controller: {{kind: plugin, module: {target.name}}}",
        highlight=False,
    )
    raise typer.Exit(EXIT_OK)
