"""What produced a file: fjm version, git describe, creation time."""

from __future__ import annotations

import datetime as dt
import functools
import subprocess
from pathlib import Path

from fjm_cli import __version__


@functools.cache
def git_describe() -> str | None:
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"],
            cwd=Path(__file__).resolve().parent,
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
