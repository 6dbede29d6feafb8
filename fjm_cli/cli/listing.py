"""`fjm list`: the experiments and scenario overlays shipped with fjm."""

from __future__ import annotations

from typing import Annotated

import typer

from fjm_cli.cli.common import EXIT_OK, JsonOption, print_json


def list_(
    kind: Annotated[
        str | None,
        typer.Argument(help="Only this group, e.g. paper, baselines, robust, chain, scenarios."),
    ] = None,
    json_: JsonOption = False,
) -> None:
    """List the shipped experiments and overlays, one line each with its description. Every
    command takes one by this name (fjm run paper/cnn); a file of that name in the current
    folder is used first.

    Example: fjm list scenarios
    """
    from fjm_cli.io.config import SHIPPED, ExperimentError, read_raw, shipped

    rows = []
    for name in shipped():
        if kind and not name.startswith(f"{kind}/"):
            continue
        try:
            data = read_raw(SHIPPED / f"{name}.yaml")
        except ExperimentError:
            data = {}
        text = str(data.get("description") or "")
        if not text and "uncertainty" in data:
            text = "overlay: " + ", ".join(sorted(data["uncertainty"] or {}))
        rows.append({"name": name, "description": text})
    if json_:
        print_json({"shipped": rows})
    else:
        width = max((len(r["name"]) for r in rows), default=0)
        for r in rows:
            typer.echo(f"{r['name']:<{width}}  {r['description']}")
    raise typer.Exit(EXIT_OK)
