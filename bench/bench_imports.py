"""Benchmark: what `fjm run configs/paper/cnn.yaml` imports, from `python -X importtime`.

Prints the whole process's wall time, the imports' share of it, the heaviest top-level
packages (cumulative microseconds, as importtime reports them) and whether the packages a
run does not need (matplotlib, pandas, dask, xarray, optuna) stayed out. Then a warm `fjm run`
(best of 3) against the compiled limit as a whole process: a plain script that only runs the
same experiment's loop (``simulate(..., record=False)``: imports, the cached loop, no trace;
the CLI's quick exit), timed alternately with it. Writes results/bench/imports.json.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "paper" / "cnn.yaml"
NOT_NEEDED = ("matplotlib", "pandas", "dask", "distributed", "xarray", "optuna")


# the loop alone, with the CLI's quick exit (gc.freeze: fjm_cli.cli.common.freeze_at_exit)
LIMIT = (
    "import gc; from fjm_cli.sim.simulation import simulate; "
    "simulate({path!r}, record=False); gc.freeze()"
)


def _wall(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, capture_output=True, check=True, cwd=ROOT)
    return time.perf_counter() - t0


def main() -> None:
    with tempfile.TemporaryDirectory() as out:
        run = [sys.executable, "-m", "fjm_cli.cli.main", "run", str(CONFIG), "--out", out,
               "--force", "-q"]  # fmt: skip
        cmd = [sys.executable, "-X", "importtime", *run[1:]]
        subprocess.run(cmd, capture_output=True, check=True, cwd=ROOT)  # the cache, loaded
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=ROOT)
        wall = time.perf_counter() - t0
        limit_cmd = [sys.executable, "-c", LIMIT.format(path=str(CONFIG))]
        runs, limits = [], []
        for _ in range(3):
            runs.append(_wall(run))
            limits.append(_wall(limit_cmd))
    top: dict[str, int] = {}
    total = 0
    for line in proc.stderr.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        _, cumulative, raw = line.split(":", 1)[1].split("|")
        cumulative = cumulative.strip()
        if not cumulative.isdigit():
            continue
        name = raw[1:]  # importtime indents a nested import by two spaces per level
        if not name.startswith(" "):  # imported by the program itself, not by another module
            top[name.split(".")[0]] = top.get(name.split(".")[0], 0) + int(cumulative)
    loaded = {n.split("|")[-1].strip() for n in proc.stderr.splitlines() if "|" in n}
    total = sum(top.values())
    stray = [p for p in NOT_NEEDED if p in loaded]
    best, limit = min(runs), min(limits)
    print(f"fjm run (cached loop): {wall:.2f} s wall, of which imports {total / 1e6:.2f} s")
    print(
        f"warm fjm run {best:.2f} s against the loop alone as a process {limit:.2f} s "
        f"(best of 3 each, alternated): {best / limit:.2f}x (target 1.3x)"
    )
    for name, us in sorted(top.items(), key=lambda kv: -kv[1])[:12]:
        print(f"  {name:<24} {us / 1e3:7.1f} ms")
    print(f"not imported by a run: {', '.join(p for p in NOT_NEEDED if p not in stray)}")
    if stray:
        print(f"imported although a run does not need them: {', '.join(stray)}")
    dest = ROOT / "results" / "bench"
    dest.mkdir(parents=True, exist_ok=True)
    from fjm_cli.io.atomic import write_manifest

    write_manifest(dest, "bench")
    (dest / "imports.json").write_text(
        json.dumps(
            {
                "wall_s": wall,
                "imports_s": total / 1e6,
                "top_ms": top,
                "stray": stray,
                "run_best_s": best,
                "loop_process_best_s": limit,
                "ratio": best / limit,
            },
            indent=2,
        )
        + "\n"
    )


if __name__ == "__main__":
    main()
