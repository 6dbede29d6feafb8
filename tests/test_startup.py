"""What a command's process loads and does at exit (issue 23: start-up and a warm run's wall
time): help and validation never import numba, and the CLI freezes the heap at exit."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper" / "cnn.yaml"


def _loaded(*args: str) -> set[str]:
    """The modules a real `fjm ARGS` process imported (``python -X importtime``)."""
    cmd = [sys.executable, "-X", "importtime", "-m", "fjm_cli.cli.main", *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return {
        line.rsplit("|", 1)[1].strip()
        for line in proc.stderr.splitlines()
        if line.startswith("import time:") and "|" in line
    }


@pytest.mark.parametrize(
    "args",
    [("--help",), ("run", "--help"), ("sweep", "--help"), ("validate", str(PAPER))],
    ids=["help", "run-help", "sweep-help", "validate"],
)
def test_help_and_validation_do_not_import_numba(args: tuple[str, ...]) -> None:
    loaded = _loaded(*args)
    assert "fjm_cli.cli.common" in loaded  # the probe saw the command's imports at all
    assert not {m for m in loaded if m.split(".")[0] in {"numba", "llvmlite", "h5py"}}


def test_the_cli_freezes_the_heap_at_exit() -> None:
    """After a command, the objects alive are frozen before the interpreter's last
    collections (a probe registered before the command runs after the CLI's own handler)."""
    code = (
        "import atexit, gc\n"
        "atexit.register(lambda: print('frozen', gc.get_freeze_count() > 0, flush=True))\n"
        "from fjm_cli.cli.main import app\n"
        f"app(['validate', {str(PAPER)!r}], standalone_mode=False)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().splitlines()[-1] == "frozen True", proc.stdout
