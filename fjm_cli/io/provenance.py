"""What produced a file: fjm version, git describe, creation time, the versions of Python,
numpy and numba, and the command line (with its overrides)."""

from __future__ import annotations

import datetime as dt
import functools
import json
import subprocess
from pathlib import Path

from fjm_cli import __version__


@functools.cache
def git_describe() -> str | None:
    """``git describe`` of fjm's own source checkout, or None when fjm is installed from a
    wheel or sits inside someone else's repository (a venv in a user's project must not
    record the user's commit as fjm's)."""
    root = Path(__file__).resolve().parent.parent.parent
    try:
        own = 'name = "fjm-cli"' in (root / "pyproject.toml").read_text()
    except OSError:
        own = False
    if not own:
        return None
    try:
        top = subprocess.run(
            ["git", "rev-parse", "--show-toplevel"], cwd=root, capture_output=True, text=True,
            timeout=5,
        )  # fmt: skip
        if top.returncode != 0 or Path(top.stdout.strip()).resolve() != root:
            return None
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def stamp() -> dict[str, str]:
    return {
        "fjm_version": __version__,
        "git_describe": git_describe() or "",
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }


def command_line() -> str:
    """The command as typed (``fjm ...``), when fjm runs as a command."""
    import shlex
    import sys

    argv = list(sys.argv)
    if not argv or not argv[0]:
        return ""
    name = Path(argv[0]).name
    if name in {"fjm", "__main__.py", "main.py"} or name.startswith("fjm"):
        argv[0] = "fjm"
    return shlex.join(argv)


def provenance() -> dict[str, str]:
    """Everything that says what produced a result (for metrics.json, config.yaml and
    sweep.yaml)."""
    import platform

    import numpy

    try:
        import numba

        numba_version = numba.__version__
    except ImportError:  # pragma: no cover
        numba_version = ""
    return {
        **stamp(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "numba": numba_version,
        "command": command_line(),
    }


def yaml_header(prov: dict[str, str]) -> str:
    """The provenance as YAML comments (config.yaml stays a valid experiment file)."""
    return "".join(f"# {k}: {_one_line(v)}\n" for k, v in prov.items() if v)


def _one_line(text: str) -> str:
    """A value on one comment line: line breaks and other control characters escaped."""
    if text.isprintable():
        return text
    return json.dumps(text)[1:-1]
