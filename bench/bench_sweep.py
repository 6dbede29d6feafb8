"""Benchmark: sweep throughput on all cores against the single-process compiled loop.

Sweeps BENCH_SWEEP_POINTS (default 1000) random points of the paper's CNN experiment (gains
k1..k4 drawn in 1.5..2.0, all bounded) with a process pool, and reports points/s and the
parallel efficiency: throughput / (cores / time of one run), both measured in this run.
Writes results/bench/sweep.json.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "paper" / "cnn.yaml"


def main() -> None:
    from fjm_cli.simulation import simulate
    from fjm_cli.sweep import run_sweep

    n = int(os.environ.get("BENCH_SWEEP_POINTS", "1000"))
    jobs = os.cpu_count() or 1
    simulate(CONFIG, record=False)
    t0 = time.perf_counter()
    for _ in range(3):
        simulate(CONFIG, record=False)
    single = (time.perf_counter() - t0) / 3
    out = ROOT / "results" / "bench" / "sweep"
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    _, prog = run_sweep(CONFIG, ["controller.gains.*=1.5..2.0"], out, jobs=jobs, random=n, seed=1)
    wall = time.perf_counter() - t0
    rate = n / wall
    ideal = jobs / single
    print(f"one run, one process: {single:.3f} s  -> ideal {ideal:.1f} points/s on {jobs} cores")
    print(
        f"sweep of {n} points, --jobs {jobs}: {wall:.1f} s = {rate:.2f} points/s "
        f"({rate / ideal:.0%} of ideal); diverged {prog.diverged}, errors {prog.errors}"
    )
    print(f"target >= 12 points/s: {rate >= 12}")
    (ROOT / "results" / "bench").mkdir(parents=True, exist_ok=True)
    from fjm_cli.atomic import write_manifest

    write_manifest(ROOT / "results" / "bench", "bench")
    (ROOT / "results" / "bench" / "sweep.json").write_text(
        json.dumps(
            {
                "points": n,
                "jobs": jobs,
                "wall_s": wall,
                "points_per_s": rate,
                "single_run_s": single,
                "efficiency": rate / ideal,
            },
            indent=2,
        )
        + "\n"
    )


if __name__ == "__main__":
    main()
