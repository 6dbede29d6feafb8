"""`fjm validate`: check an experiment file and print it resolved, with every default."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from fjm_cli.cli.common import OverlayOption, SetOption, invalid_input_exits


def validate(
    experiment: Annotated[Path, typer.Argument(help="Experiment file (YAML).")],
    set_: SetOption = None,
    overlay: OverlayOption = None,
) -> None:
    """Validate an experiment (with any --set overrides) and print the resolved YAML.

    Exit 0 when valid, 2 with the file, field path and reason when not.
    """
    from fjm_cli.io.config import dump_yaml, load_experiment

    with invalid_input_exits():
        exp = load_experiment(experiment, set_ or [], overlay)
    # plain text, never wrapped or styled: `fjm validate X > resolved.yaml` is valid YAML
    typer.echo(dump_yaml(exp.to_dict()), nl=False)
    typer.echo(f"# valid; digest {exp.digest()}")
