"""Benchmark: sweep throughput on all cores against the single-process compiled loop.

Sweeps BENCH_SWEEP_POINTS (default 1000) random points of the paper's CNN experiment (gains
k1..k4 drawn in 1.5..2.0, all bounded) with a process pool, twice in this run: one point per
unit of work (--batch 1, the scalar loop) and in batches (the vectorised loop,
fjm_cli.batch_loop). Reports points/s of both, their ratio, the parallel efficiency of the
scalar sweep (throughput / (cores / time of one run)), and that both gave the same rows.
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
    ideal = jobs / single
    print(f"one run, one process: {single:.3f} s  -> ideal {ideal:.1f} points/s on {jobs} cores")
    walls, rows = {}, {}
    for label, batch in (("scalar (--batch 1)", 1), ("batched", None)):
        out = ROOT / "results" / "bench" / f"sweep-{'scalar' if batch == 1 else 'batched'}"
        shutil.rmtree(out, ignore_errors=True)
        t0 = time.perf_counter()
        _, prog = run_sweep(
            CONFIG, ["controller.gains.*=1.5..2.0"], out, jobs=jobs, random=n, seed=1, batch=batch
        )
        walls[label] = time.perf_counter() - t0
        rows[label] = sorted((out / "results.csv").read_text().splitlines())
        rate = n / walls[label]
        print(
            f"sweep of {n} points, --jobs {jobs}, {label}: {walls[label]:.1f} s = "
            f"{rate:.2f} points/s ({rate / ideal:.0%} of the scalar ideal); "
            f"diverged {prog.diverged}, errors {prog.errors}"
        )
    wall, fast = walls["scalar (--batch 1)"], walls["batched"]
    rate = n / wall
    same = rows["scalar (--batch 1)"] == rows["batched"]
    print(
        f"batched / scalar throughput: {wall / fast:.2f}x (target >= 3x: {wall / fast >= 3}); "
        f"the same rows to the last digit: {same}"
    )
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
                "batched_wall_s": fast,
                "batched_points_per_s": n / fast,
                "batched_over_scalar": wall / fast,
                "same_rows": same,
                "single_run_s": single,
                "efficiency": rate / ideal,
            },
            indent=2,
        )
        + "\n"
    )


if __name__ == "__main__":
    main()
