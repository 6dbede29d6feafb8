"""Compiled code never runs stale: numba's cache is keyed on every core source."""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

from fjm_cli.core import jit as _jit

PACKAGE = Path(_jit.__file__).resolve().parent.parent


def test_every_module_that_compiles_is_in_the_cache_key():
    keyed = set(_jit.core_sources())
    assert keyed and all(p.suffix == ".py" for p in keyed)
    compiling = set()
    for f in PACKAGE.rglob("*.py"):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module == "fjm_cli.core.jit":
                compiling.add(f.resolve())
            if isinstance(node, ast.ImportFrom) and node.module == "numba.extending":
                compiling.add(f.resolve())
    assert compiling, "no module compiles: the test looks in the wrong place"
    assert compiling <= keyed, sorted(str(p) for p in compiling - keyed)


def test_editing_a_core_file_in_a_copy_changes_the_result(tmp_path):
    """In a copy of the package: run, set the weight law (in backstepping.py, which the loop
    only calls) to zero, run again with the same cache folder: the weights must stay zero."""
    shutil.copytree(PACKAGE, tmp_path / "fjm_cli", ignore=shutil.ignore_patterns("__pycache__"))
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "FJM_CACHE_DIR": str(tmp_path / "cache")}
    code = (
        "from fjm_cli.sim.simulation import simulate\n"
        "r = simulate({'simulation': {'duration': 0.05, 'steady_state_from': 0.0}})\n"
        "import fjm_cli; print(fjm_cli.__file__); print(r['W1_norm'][-1])"
    )

    def run() -> tuple[str, float]:
        out = subprocess.run(
            [sys.executable, "-c", code],
            env=env,
            cwd=tmp_path,
            capture_output=True,
            text=True,
            check=True,
        )
        where, norm = out.stdout.split()
        return where, float(norm)

    where, before = run()
    assert where.startswith(str(tmp_path)) and before > 0
    law = tmp_path / "fjm_cli" / "controllers" / "backstepping.py"
    text = law.read_text()
    assert "return gamma * (phi_j * e_next - leak * W_j)" in text
    law.write_text(text.replace("return gamma * (phi_j", "return 0.0 * gamma * (phi_j"))
    assert run()[1] == 0.0
    assert len(list((tmp_path / "cache").iterdir())) == 2  # one cache folder per source state
