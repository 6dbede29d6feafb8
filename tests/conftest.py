"""Shared fixtures: short versions of the paper's experiments."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest
import yaml

PAPER_CNN: dict[str, Any] = {
    "name": "paper-cnn",
    "controller": {"approximator": {"kind": "chebyshev", "order": 3}},
}
LIU_RBF: dict[str, Any] = {
    "name": "liu-rbf",
    "controller": {
        "approximator": {"kind": "rbf", "nodes": 5, "centers": 0.0, "width": 1.5},
        "adaptation": {"leakage": 0.01},
    },
}


def short(exp: dict[str, Any], duration: float = 2.0, **sim: Any) -> dict[str, Any]:
    out = copy.deepcopy(exp)
    out["simulation"] = {"duration": duration, "steady_state_from": duration / 2, **sim}
    return out


@pytest.fixture(params=["cnn", "rbf"])
def experiment(request) -> dict[str, Any]:
    return copy.deepcopy(PAPER_CNN if request.param == "cnn" else LIU_RBF)


def invoke(*args: Any):
    """``fjm ARGS`` through the typer app, in-process, as the ``fjm`` script runs it."""
    from typer.testing import CliRunner

    from fjm_cli.cli.main import app

    return CliRunner().invoke(app, [str(a) for a in args])


def write(path: Path, data: dict | str) -> Path:
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def one_line(r, code: int, *words: str) -> None:
    """Exit ``code`` with one line of error that contains ``words``, and no traceback."""
    assert r.exit_code == code, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    text = r.output.strip()
    assert "Traceback" not in text and len(text.splitlines()) == 1, text
    for w in words:
        assert w in text, text


def children(pid: int) -> list[int]:
    """The child processes of ``pid`` (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out
