"""A first run that compiles says so on stderr before the wait; a cached one says nothing."""

from __future__ import annotations

import os
import subprocess
import sys


def test_a_compile_is_announced_once(tmp_path):
    env = {**os.environ, "FJM_CACHE_DIR": str(tmp_path / "cache")}
    args = [sys.executable, "-m", "fjm_cli.cli.main", "run", "paper/cnn", "-q",
            "--set", "controller={kind: none}", "--set", "simulation.duration=0.01",
            "--set", "simulation.steady_state_from=0.0"]  # fmt: skip
    first = subprocess.run([*args, "--out", str(tmp_path / "a")], env=env, capture_output=True,
                           text=True, timeout=600)  # fmt: skip
    assert first.returncode == 0, first.stderr
    assert "fjm: compiling the single-link none loop (once, about 10 s)" in first.stderr
    assert first.stderr.startswith("fjm: compiling")  # before anything else
    again = subprocess.run([*args, "--out", str(tmp_path / "b")], env=env, capture_output=True,
                           text=True, timeout=600)  # fmt: skip
    assert again.returncode == 0 and "compiling" not in again.stderr, again.stderr
