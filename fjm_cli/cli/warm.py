"""`fjm warm [KIND ...]`: compile the loops into numba's cache ahead of the first run."""

from __future__ import annotations

from typing import Annotated

import typer

from fjm_cli.cli.common import EXIT_OK, err_console, fail


def warm(
    kinds: Annotated[
        list[str] | None,
        typer.Argument(
            help="Short names: neural, model-neural, exact, pd, none, chain-neural, chain-pd, "
            "..., batched-neural, batched-chain-pd, ... (one batched loop per law), or batched "
            "and batched-chain for all of a family's. All if none.",
            metavar="KIND",
        ),
    ] = None,
) -> None:
    """Compile fjm's compiled loops into numba's cache (once per fjm version and numba), so
    that no first run waits for the compiler: about 10-30 s per kind, two at a time. A pip
    install should run it once; make install does.

    Example: fjm warm neural
    """
    from fjm_cli.sim.warm import run, select

    try:
        names = select(kinds or [])
    except ValueError as err:
        raise fail(str(err)) from None
    run(names, out=lambda text: err_console.print(text, highlight=False))
    raise typer.Exit(EXIT_OK)
