"""Benchmark: the compiled RK4 loop against a plain-numpy right-hand side under solve_ivp.

Both run the paper's CNN experiment (30 s). The reference is the *same* closed-loop code run
interpreted (NUMBA_DISABLE_JIT=1, in a subprocess) and integrated by DOP853 at rtol 1e-8, with
ITAE as an extra state. Times are measured in this one run, on this machine; the figure that
matters is the ratio. Writes results/bench/loop.json.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "paper" / "cnn.yaml"

REFERENCE = r"""
import json, sys, time
import numpy as np
from scipy.integrate import solve_ivp
from fjm_cli.config import load_experiment
from fjm_cli.reference import evaluate
from fjm_cli.simulate import build
exp = load_experiment(sys.argv[1])
loop = build(exp)
T = exp.simulation.duration
def f(t, y):
    dz = loop.rhs(t, y[:-1])
    e1 = y[0] - evaluate(loop.ref, t)[0]
    return np.append(dz, t * abs(e1))
y0 = np.append(loop.z0, 0.0)
t0 = time.perf_counter()
sol = solve_ivp(f, (0.0, T), y0, method="DOP853", rtol=1e-8, atol=1e-10)
wall = time.perf_counter() - t0
print(json.dumps({"wall": wall, "itae": float(sol.y[-1, -1]), "nfev": int(sol.nfev),
                  "success": bool(sol.success)}))
"""


def time_compiled(repeats: int = 7) -> tuple[float, float, float]:
    """(best, median, ITAE) of ``repeats`` runs after a warm-up."""
    from fjm_cli.config import load_experiment
    from fjm_cli.simulate import simulate

    exp = load_experiment(CONFIG)
    simulate(exp)  # compile / load the cache
    times, itae = [], 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = simulate(exp)
        times.append(time.perf_counter() - t0)
        itae = r.metrics["itae"]
    return min(times), statistics.median(times), itae


def main() -> None:
    compiled, median, itae = time_compiled()
    print(
        f"compiled RK4 loop (300,000 steps): best {compiled:.3f} s, median {median:.3f} s  "
        f"ITAE {itae:.6f}",
        flush=True,
    )
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run(
        [sys.executable, "-c", REFERENCE, str(CONFIG)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    ref = json.loads(out.stdout.strip().splitlines()[-1])
    ratio = ref["wall"] / compiled
    same = f"{itae:.4g}" == f"{ref['itae']:.4g}"
    print(
        f"solve_ivp DOP853 rtol 1e-8, interpreted rhs: {ref['wall']:.2f} s  "
        f"ITAE {ref['itae']:.6f}  ({ref['nfev']} evaluations)"
    )
    print(f"speed-up {ratio:.0f}x; ITAE agrees to 4 digits: {same}")
    print(f"targets: loop <= 0.2 s: {compiled <= 0.2}; >= 30x: {ratio >= 30}")
    report = {
        "compiled_loop_s": compiled,
        "compiled_loop_median_s": median,
        "compiled_itae": itae,
        "reference_s": ref["wall"],
        "reference_itae": ref["itae"],
        "reference_nfev": ref["nfev"],
        "speedup": ratio,
        "itae_agrees_4_digits": same,
    }
    dest = ROOT / "results" / "bench"
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "loop.json").write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
