"""``python -m fjm_cli``: the fjm command."""

from fjm_cli.cli.main import app

app(prog_name="fjm")
