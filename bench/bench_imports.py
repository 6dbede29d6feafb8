"""Benchmark: what `fjm run configs/paper/cnn.yaml` imports, from `python -X importtime`.

Prints the whole process's wall time, the imports' share of it, the heaviest top-level
packages (cumulative microseconds, as importtime reports them) and whether the packages a
run does not need (matplotlib, pandas, dask, xarray, optuna) stayed out. Then a warm `fjm run`
(best of 3) against the compiled limit as a whole process: a plain script that only runs the
same experiment's loop (``simulate(..., record=False)``: imports, the cached loop, no trace;
the CLI's quick exit), timed alternately with it, and in one process what the trace itself
costs (``trace_cost``). Writes results/bench/imports.json.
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


def trace_cost(rounds: int = 7) -> dict[str, float]:
    """In this process, best of ``rounds`` alternations: the run with its trace streamed to
    disk (what ``fjm run`` does: fjm_cli.studies.runs.simulate_to_trace), the same run with
    its rows kept in memory, and the loop alone (no rows), so that the trace's own cost is
    the difference."""
    from fjm_cli.io.loading import load_experiment
    from fjm_cli.sim.simulation import simulate
    from fjm_cli.studies.runs import simulate_to_trace

    exp = load_experiment(CONFIG)
    simulate(exp, record=False)  # the cache, loaded
    times: dict[str, list[float]] = {"to_disk_s": [], "in_memory_s": [], "loop_s": []}
    with tempfile.TemporaryDirectory() as d:
        for i in range(rounds):
            for key, fn in (
                ("to_disk_s", lambda i=i: simulate_to_trace(exp, Path(d) / f"t{i}.h5")),
                ("in_memory_s", lambda: simulate(exp)),
                ("loop_s", lambda: simulate(exp, record=False)),
            ):
                t0 = time.perf_counter()
                fn()
                times[key].append(time.perf_counter() - t0)
    out = {k: min(v) for k, v in times.items()}
    print(
        f"the run with its trace.h5 {out['to_disk_s']:.3f} s, with its rows in memory "
        f"{out['in_memory_s']:.3f} s, the loop alone {out['loop_s']:.3f} s (best of {rounds}, "
        f"alternated, in one process): the trace costs "
        f"{out['to_disk_s'] - out['in_memory_s']:.3f} s"
    )
    return out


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
    trace = trace_cost()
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
                "trace": trace,
            },
            indent=2,
        )
        + "\n"
    )


if __name__ == "__main__":
    main()
