"""The helper process of a first compile (fjm_cli.sim.precompile): its plans name fjm's
compiled callees with types that round-trip, it compiles them into the cache that a run then
takes them from, with the same results, and it starts only where a core is free."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numba
import pytest

from fjm_cli.core import jit
from fjm_cli.sim import precompile

RUN = [sys.executable, "-m", "fjm_cli.cli.main", "run", "baselines/pd", "-q",
       "--set", "simulation.duration=0.2", "--set", "simulation.steady_state_from=0.1"]  # fmt: skip


def _plans() -> dict:
    return json.loads(precompile.PLANS.read_text())


def test_every_plan_names_a_compiled_function_with_types_that_round_trip() -> None:
    import importlib

    plans = _plans()
    assert plans["format"] == precompile.FORMAT
    assert {"neural", "chain-neural", "pd"} <= set(plans["kinds"])
    for name, plan in plans["kinds"].items():
        assert plan, name
        for module, attr, sig in plan:
            disp = getattr(importlib.import_module(module), attr)
            assert isinstance(disp, jit.Dispatcher), (name, module, attr)
            types = [precompile.decode(t) for t in sig]
            assert [precompile.encode(t) for t in types] == sig
            assert disp.py_func.__code__.co_argcount == len(sig), (name, attr)


def test_the_codec_rejects_a_type_it_does_not_know() -> None:
    with pytest.raises(ValueError, match="no JSON form"):
        precompile.encode(numba.types.unicode_type)
    with pytest.raises(ValueError, match="unknown type tag"):
        precompile.decode(["set", "float64"])


@pytest.mark.skipif(not jit.NUMBA_CHECKED, reason="numba's own Dispatcher: no helper")
def test_the_plan_of_pd_is_what_a_first_compile_compiles(tmp_path: Path) -> None:
    """A fresh compile of the single-link PD kind records the shipped plan (``make plans``
    writes them): on the numba the plans were recorded with only."""
    if numba.__version__ != _plans()["numba"]:
        pytest.skip(f"plans recorded with numba {_plans()['numba']}, not {numba.__version__}")
    env = {**os.environ, "FJM_CACHE_DIR": str(tmp_path), "FJM_PRECOMPILE": "0"}
    out = subprocess.run([sys.executable, "-m", "fjm_cli.sim.precompile", "record-one",
                          "single-link pd"], env=env, capture_output=True, text=True,
                         timeout=600, check=True)  # fmt: skip
    assert json.loads(out.stdout.splitlines()[-1]) == _plans()["kinds"]["pd"]


@pytest.mark.skipif(not jit.NUMBA_CHECKED, reason="numba's own Dispatcher: no helper")
def test_a_run_takes_the_helpers_callees_and_gives_the_same_result(tmp_path: Path) -> None:
    """The helper's callees (compiled for compiled callers, into a fresh cache) are loaded,
    not compiled again, by a `fjm run` of that kind, whose trace and metrics are those of a
    run in a cache without them."""
    helped, alone = tmp_path / "helped", tmp_path / "alone"
    env = {**os.environ, "FJM_PRECOMPILE": "0"}
    cache = jit.cache_dir().name
    code = ("import sys; from fjm_cli.sim import precompile as p; "
            f"print(p.help_compile('pd', sys.argv[1], {os.getpid()}))")  # fmt: skip
    for folder in (helped, alone):
        env["FJM_CACHE_DIR"] = str(folder)
        if folder is helped:
            cmd = [sys.executable, "-c", code, str(folder / cache)]
            out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
            assert int(out.stdout) >= 5  # compiled (and their callees with them)
            before = {p.name for p in (folder / cache).rglob("*.nbc")}
        r = subprocess.run([*RUN, "--out", str(folder / "run")], env=env, capture_output=True,
                           text=True, timeout=600)  # fmt: skip
        assert r.returncode == 0, r.stderr
    added = {p.name for p in (helped / cache).rglob("*.nbc")} - before
    assert added and not any("plant_rhs" in n or "actuator" in n for n in added)
    metrics = [json.loads((f / "run/metrics.json").read_text()) for f in (helped, alone)]
    for m in metrics:
        m.pop("provenance")  # (when and where)
    assert metrics[0] == metrics[1] and metrics[0]["status"] == "ok"
    import h5py

    with h5py.File(helped / "run/trace.h5") as a, h5py.File(alone / "run/trace.h5") as b:
        assert set(a) == set(b)
        for key in a:
            if isinstance(a[key], h5py.Dataset):
                assert a[key][()].tobytes() == b[key][()].tobytes(), key


ASM = r"""
import gc, hashlib, re, sys
from numba.core.registry import CPUDispatcher
from fjm_cli.sim.simulation import simulate
simulate("baselines/pd", sets=["simulation.duration=0.01", "simulation.steady_state_from=0.0"])
(loop,) = [d for d in gc.get_objects()
           if isinstance(d, CPUDispatcher) and d.py_func.__name__ == "run_steps"
           and d.signatures]
asm = loop.inspect_asm(loop.signatures[0])
# the machine code of each function, its labels and the names' per-process ids left out
funcs, cur = {}, None
for line in asm.splitlines():
    m = re.match(r"^(_ZN[^:\s]+):", line)
    if m:
        cur = re.sub(r"B\d+v\d+B\d+\w+", "", m.group(1))
        funcs[cur] = []
    elif cur:
        line = re.sub(r"B\d+v\d+B\d+\w+|v\d+B\d+\w+", "", line)
        line = re.sub(r"\.L\w+", "L", re.sub(r"(\.const\.pickle\w+)\.\d+", r"\1", line))
        funcs[cur].append(line)
for name in sorted(funcs):
    print(name, hashlib.sha256("\n".join(funcs[name]).encode()).hexdigest())
"""


@pytest.mark.skipif(not jit.NUMBA_CHECKED, reason="numba's own Dispatcher: no helper")
def test_the_loop_is_the_same_machine_code_with_the_helpers_callees(tmp_path: Path) -> None:
    """The helper compiles each callee as the loop would (numba's inherited flags: no NRT),
    so the loop that links them is the same machine code as one compiled alone; a callee with
    NRT made the chain CNN's loop 1.3x slower, the same bits."""
    env = {**os.environ, "FJM_PRECOMPILE": "0"}
    code = ("import sys; from fjm_cli.sim import precompile as p; "
            f"p.help_compile('pd', sys.argv[1], {os.getpid()})")  # fmt: skip
    out = {}
    for name in ("alone", "helped"):
        env["FJM_CACHE_DIR"] = str(tmp_path / name)
        if name == "helped":
            cache = str(tmp_path / name / jit.cache_dir().name)
            subprocess.run([sys.executable, "-c", code, cache], env=env, check=True)
        out[name] = subprocess.run([sys.executable, "-c", ASM], env=env, capture_output=True,
                                   text=True, check=True).stdout  # fmt: skip
    assert out["alone"].count("\n") >= 3 and out["helped"] == out["alone"]


def test_the_helper_starts_only_where_a_core_is_free(monkeypatch) -> None:
    monkeypatch.delenv("FJM_PRECOMPILE", raising=False)
    started = []
    monkeypatch.setattr(precompile.subprocess, "Popen", lambda cmd, **kw: started.append(cmd))
    monkeypatch.setattr(precompile.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(precompile, "_helper", None)
    assert precompile.start("no such kind") is None and not started
    monkeypatch.setenv("FJM_PRECOMPILE", "0")
    assert precompile.start("pd") is None and not started
    monkeypatch.delenv("FJM_PRECOMPILE")
    import multiprocessing

    monkeypatch.setattr(multiprocessing, "parent_process", lambda: object())  # a pool worker
    assert precompile.start("pd") is None and not started
    monkeypatch.setattr(precompile, "ALONE", True)  # `fjm warm pd`'s one worker
    precompile.start("pd")
    assert started and started[0][3:5] == ["help", "pd"]
    assert started[0][5] == str(jit.cache_dir()) and started[0][6] == str(os.getpid())
