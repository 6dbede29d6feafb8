"""Benchmark: sweep throughput on all cores against the single-process compiled loop.

Sweeps BENCH_SWEEP_POINTS (default 1000) random points of the paper's CNN experiment (gains
k1..k4 drawn in 1.5..2.0, all bounded), of the PD baseline (kp, kd drawn), of the robust
study's model-neural CNN (gains and sigma drawn), and a quarter as many of the two-link chain
with the paper's controller per joint (gains drawn), the PD (kp, kd drawn) and model-neural
(gains and sigma drawn), with a process pool (``BENCH_SWEEP_CASES``
picks some of them by label), twice each in this run: one point per unit of work (--batch 1,
the scalar loop) and in batches (the vectorised loop, fjm_cli.loops.batched). Reports
points/s of both, their ratio, the ratio of the batched sweep to the scalar two-core limit
(cores / time of one run), the parallel efficiency of the scalar sweep, and that both gave
the same rows. Writes results/bench/sweep.json.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "paper" / "cnn.yaml"


def simd_mix() -> dict[str, int]:
    """Packed (vector) against scalar double-precision arithmetic in the machine code of the
    paper CNN's batched loop, compiled afresh (numba shows no assembly for cached code)."""
    import re

    from numba import njit

    from fjm_cli.core.jit import HAS_NOALIAS
    from fjm_cli.io.config import validate
    from fjm_cli.loops.batched import NEURAL, batch_runs, new_work
    from fjm_cli.sim import batch

    opts = {"noalias": True} if HAS_NOALIAS else {}
    fresh = njit(error_model="numpy", _nrt=False, **opts)(batch_runs[NEURAL].py_func)
    exps = [validate({"name": f"p{i}", "simulation": {"dt": 1e-3, "duration": 0.002,
                      "steady_state_from": 0.0}}) for i in range(2)]  # fmt: skip
    P, Z = batch._params(exps)
    fresh(Z, 0, 2, 2, 1e-3, P, new_work(Z.shape[0], P.nb, 2))
    asm = fresh.inspect_asm(fresh.signatures[0])
    count = {}
    for kind, pattern in (
        ("packed", r"\bv?(mul|add|sub|div)pd\b"),
        ("scalar", r"\bv?(mul|add|sub|div)sd\b"),
    ):
        count[kind] = len(re.findall(pattern, asm))
    count["512-bit"] = len(re.findall(r"\bzmm\d", asm))
    count["256-bit"] = len(re.findall(r"\bymm\d", asm))
    return count


# (label, experiment, the random space of its sweep, --set overrides, share of the points)
CASES = (
    ("paper CNN", CONFIG, ["controller.gains.*=1.5..2.0"], [], 1.0),
    ("PD", ROOT / "configs" / "baselines" / "pd.yaml",
     ["controller.kp=5.0..40.0", "controller.kd=0.5..4.0"], [], 1.0),
    ("model-neural", ROOT / "configs" / "robust" / "cnn.yaml",
     ["controller.gains.*=1.5..2.0", "controller.adaptation.sigma=0.1..0.4"], [], 1.0),
    # the chain's runs take 4x the single link's: a quarter of the points. Leakage 0.2 keeps
    # the paper's design on both joints bounded for 30 s (0.1 diverges at 23.2 s)
    ("2-link chain CNN", ROOT / "configs" / "chain" / "2link-neural.yaml",
     ["controller.gains.*=1.5..2.0"], ["controller.adaptation.leakage=0.2"], 0.25),
    ("2-link chain PD", ROOT / "configs" / "chain" / "2link-pd.yaml",
     ["controller.kp=50.0..150.0", "controller.kd=10.0..30.0"], [], 0.25),
    ("2-link chain model-neural", ROOT / "configs" / "chain" / "2link-model-neural.yaml",
     ["controller.gains.*=1.5..2.0", "controller.adaptation.sigma=0.1..0.4"], [], 0.25),
)  # fmt: skip


def sweep_case(
    label: str, config: Path, space: list[str], sets: list[str], n: int, jobs: int
) -> dict:
    """One case: the time of one scalar run in this process, then the sweep with --batch 1 and
    batched, and their ratios to each other and to the scalar two-core limit."""
    from fjm_cli.io.config import apply_overrides, read_with_overlays
    from fjm_cli.sim.simulation import simulate
    from fjm_cli.studies.sweep import run_sweep

    one = apply_overrides(read_with_overlays(config, None), sets, str(config))
    simulate(one, record=False)
    t0 = time.perf_counter()
    for _ in range(3):
        simulate(one, record=False)
    single = (time.perf_counter() - t0) / 3
    ideal = jobs / single
    print(f"{label}: one run, one process: {single:.3f} s -> ideal {ideal:.1f} points/s on "
          f"{jobs} cores")  # fmt: skip
    walls, rows = {}, {}
    for kind, batch in (("scalar", 1), ("batched", None)):
        out = ROOT / "results" / "bench" / f"sweep-{label.replace(' ', '-').lower()}-{kind}"
        shutil.rmtree(out, ignore_errors=True)
        t0 = time.perf_counter()
        _, prog = run_sweep(config, space, out, sets, jobs=jobs, random=n, seed=1, batch=batch)
        walls[kind] = time.perf_counter() - t0
        rows[kind] = sorted((out / "results.csv").read_text().splitlines())
        rate = n / walls[kind]
        print(
            f"  sweep of {n} points, --jobs {jobs}, {kind}: {walls[kind]:.1f} s = "
            f"{rate:.2f} points/s ({rate / ideal:.2f}x the scalar limit); "
            f"diverged {prog.diverged}, errors {prog.errors}"
        )
    same = rows["scalar"] == rows["batched"]
    over_limit = n / walls["batched"] / ideal
    print(
        f"  batched / scalar sweep: {walls['scalar'] / walls['batched']:.2f}x; batched / "
        f"scalar two-core limit: {over_limit:.2f}x; the same rows to the last digit: {same}"
    )
    return {
        "points": n, "jobs": jobs, "single_run_s": single, "wall_s": walls["scalar"],
        "points_per_s": n / walls["scalar"], "batched_wall_s": walls["batched"],
        "batched_points_per_s": n / walls["batched"],
        "batched_over_scalar": walls["scalar"] / walls["batched"],
        "batched_over_limit": over_limit, "efficiency": n / walls["scalar"] / ideal,
        "same_rows": same,
    }  # fmt: skip


def main() -> None:
    n = int(os.environ.get("BENCH_SWEEP_POINTS", "1000"))
    jobs = os.cpu_count() or 1
    from fjm_cli.sim.warm import BATCHES, compile_kind

    # the batched loops compiled (or loaded) first: the pool's workers then load them, and no
    # compile time enters the batched sweep's wall time
    for name in BATCHES:
        print(f"{name}: ready in {compile_kind(name)[1]:.1f} s")
    only = os.environ.get("BENCH_SWEEP_CASES")  # e.g. "PD,model-neural"; default: every case
    picked = [c for c in CASES if only is None or c[0] in only.split(",")]
    cases = {
        label: sweep_case(label, config, space, sets, max(2, round(share * n)), jobs)
        for label, config, space, sets, share in picked
    }
    mix = simd_mix()
    print(
        f"batched loop machine code: {mix['packed']} packed and {mix['scalar']} scalar double "
        f"mul/add/sub/div; registers named {mix['256-bit']}x ymm, {mix['512-bit']}x zmm"
    )
    (ROOT / "results" / "bench").mkdir(parents=True, exist_ok=True)
    from fjm_cli.io.atomic import write_manifest

    write_manifest(ROOT / "results" / "bench", "bench")
    (ROOT / "results" / "bench" / "sweep.json").write_text(
        json.dumps({"cases": cases, "simd_mix": mix}, indent=2) + "\n"
    )


if __name__ == "__main__":
    main()
