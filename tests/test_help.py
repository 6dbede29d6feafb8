"""`--help` shows names, not the formatter's placeholders ({experiment}, <list[Path]>)."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from fjm_cli.cli.main import app

COMMANDS = ["run", "compare", "sweep", "scenarios", "tune", "plot", "validate", "collect",
            "export", "list", "warm", "campaign"]  # fmt: skip


@pytest.mark.parametrize("command", COMMANDS)
def test_help_has_no_placeholders(command):
    res = CliRunner().invoke(app, [command, "--help"])
    assert res.exit_code == 0, res.output
    usage = next(line for line in res.output.splitlines() if line.startswith("Usage:"))
    assert "{" not in usage and "}" not in usage, usage
    assert "<list[" not in res.output, res.output
    assert usage.startswith(f"Usage: fjm {command} [OPTIONS]")


def test_run_help_names_the_shipped_experiments():
    res = CliRunner().invoke(app, ["run", "--help"])
    assert "paper/cnn" in res.output and "EXPERIMENT" in res.output
