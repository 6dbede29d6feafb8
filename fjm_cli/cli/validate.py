"""`fjm validate`: check an experiment file and print it resolved, with every default."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fjm_cli.cli.common import OverlayOption, SetOption, invalid_input_exits, out_console


def validate(
    experiment: Annotated[Path, typer.Argument(help="Experiment file (YAML).")],
    set_: SetOption = None,
    overlay: OverlayOption = None,
) -> None:
    """Validate an experiment (with any --set overrides) and print the resolved YAML.

    Exit 0 when valid, 2 with the file, field path and reason when not.
    """
    from fjm_cli.config import dump_yaml, load_experiment

    with invalid_input_exits():
        exp = load_experiment(experiment, set_ or [], overlay)
    out_console.print(dump_yaml(exp.to_dict()), highlight=False, markup=False, end="")
    out_console.print(f"# valid; digest {exp.digest()}", highlight=False, markup=False)
