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
    assert "fjm: compiling the single-link none loop (once, about 5 s)" in first.stderr
    assert first.stderr.startswith("fjm: compiling")  # before anything else
    again = subprocess.run([*args, "--out", str(tmp_path / "b")], env=env, capture_output=True,
                           text=True, timeout=600)  # fmt: skip
    assert again.returncode == 0 and "compiling" not in again.stderr, again.stderr
    # numba's own cache gone, fjm's marker kept (as for another checkout of the same sources,
    # whose numba cache files are keyed on their paths): the compile is still announced
    index = list((tmp_path / "cache").rglob("*.nbi"))
    assert index
    for f in index:
        f.unlink()
    third = subprocess.run([*args, "--out", str(tmp_path / "c")], env=env, capture_output=True,
                           text=True, timeout=600)  # fmt: skip
    assert third.returncode == 0, third.stderr
    assert third.stderr.count("fjm: compiling the single-link none loop") == 1, third.stderr


def test_a_sweep_says_which_loop_its_workers_compile(tmp_path, monkeypatch, capsys):
    """Pool workers do not speak: on a terminal the sweep's parent names the loop they compile
    first (a batched family or the scalar kind), unless the cache holds it; a batch that ran
    marks its family compiled."""
    from fjm_cli.io.config import validate
    from fjm_cli.sim import batch, notice

    markers = {"batched-neural": tmp_path / "b", "batched-chain-neural": tmp_path / "bc"}
    monkeypatch.setattr(notice, "batch_marker", markers.__getitem__)
    monkeypatch.setattr(notice, "marker", lambda exp: tmp_path / "scalar")
    monkeypatch.delenv("CI", raising=False)
    link = {"mass": 1.0, "length": 1.0, "com_distance": 0.5, "inertia": 0.1, "stiffness": 100.0,
            "motor_inertia": 0.5}  # fmt: skip
    sim = {"dt": 1e-3, "duration": 0.003, "steady_state_from": 0.0}
    chain = validate({"plant": {"kind": "chain", "links": [link, link]}, "simulation": sim})
    single = validate({"simulation": sim})

    def said(exp, batched: bool) -> str:
        monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
        notice.announce(exp, batched)
        return capsys.readouterr().err

    assert "compile the batched-chain-neural loop first" in said(chain, True)
    assert "compile the chain neural loop first" in said(chain, False)
    assert "fjm warm" in said(single, True)
    batch.run_batch([single, single])
    assert markers["batched-neural"].exists() and not markers["batched-chain-neural"].exists()
    assert said(single, True) == ""
    monkeypatch.setenv("CI", "true")  # (and never in CI logs)
    assert said(chain, True) == ""
