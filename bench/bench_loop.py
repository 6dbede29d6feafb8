"""Benchmark: the compiled RK4 loop against a plain-numpy right-hand side under solve_ivp.

Both run the paper's CNN experiment (30 s). The reference is the *same* closed-loop code run
interpreted (NUMBA_DISABLE_JIT=1, in a subprocess) and integrated by DOP853 at rtol 1e-8, with
ITAE as an extra state. Times are measured in this one run, on this machine; the figure that
matters is the ratio. The loop is also timed against a baseline version of fjm (the git
revision FJM_BENCH_BASELINE, default a472f22: the loop before controllers became parts), run
from an extracted copy in a subprocess of this same run, alternating with this version.
It also times the two-link chains against the single link (in this process, and again in five
fresh ones: the median per run), and, in fresh numba caches, the first ``fjm run`` before and
after compiling at install, with the compile time of each kind, and the first runs of the
paper's and the chain's CNN in one process against two (the helper process of a first
compile, fjm_cli.sim.precompile).
Writes results/bench/loop.json.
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
from fjm_cli.io.config import load_experiment
from fjm_cli.core.reference import evaluate
from fjm_cli.sim.simulation import build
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


TIMER = r"""
import json, statistics, sys, time
try:
    from fjm_cli.sim.simulation import simulate
    from fjm_cli.io.config import load_experiment
except ImportError:  # versions before the folders (issue 19)
    from fjm_cli.config import load_experiment
    try:
        from fjm_cli.simulation import simulate
    except ImportError:  # versions before the module was renamed
        from fjm_cli.simulate import simulate
import fjm_cli
exp = load_experiment(sys.argv[1])
simulate(exp, record=False)
times = []
for _ in range(int(sys.argv[2])):
    t0 = time.perf_counter()
    r = simulate(exp, record=False)
    times.append(time.perf_counter() - t0)
print(json.dumps({"best": min(times), "itae": r.metrics["itae"], "where": fjm_cli.__file__}))
"""


def time_versions(baseline: str, rounds: int = 3) -> dict | None:
    """Best loop time (record=False) of this version and of ``baseline``, alternating."""
    import shutil
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="fjm-baseline-"))
    try:
        tar = subprocess.run(
            ["git", "-C", str(ROOT), "archive", baseline, "fjm_cli"],
            capture_output=True,
            check=True,
        ).stdout
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=tar, check=True)
    except (subprocess.CalledProcessError, FileNotFoundError) as err:
        print(f"baseline {baseline}: not available ({err}); skipped")
        shutil.rmtree(tmp, ignore_errors=True)
        return None
    best = {"this": float("inf"), "baseline": float("inf")}
    itae = {}
    env_base = {**os.environ, "PYTHONPATH": str(tmp)}
    try:
        for _ in range(rounds):
            for name, env in (("baseline", env_base), ("this", dict(os.environ))):
                out = subprocess.run(
                    [sys.executable, "-c", TIMER, str(CONFIG), "5"],
                    env=env,
                    capture_output=True,
                    text=True,
                    check=True,
                    cwd=tmp,
                )
                res = json.loads(out.stdout.strip().splitlines()[-1])
                best[name] = min(best[name], res["best"])
                itae[name] = res["itae"]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {
        "baseline": baseline,
        "this_s": best["this"],
        "baseline_s": best["baseline"],
        "ratio": best["this"] / best["baseline"],
        "itae_this": itae["this"],
        "itae_baseline": itae["baseline"],
    }


def time_compiled(repeats: int = 7) -> tuple[float, float, float]:
    """(best, median, ITAE) of ``repeats`` runs after a warm-up."""
    from fjm_cli.io.config import load_experiment
    from fjm_cli.sim.simulation import simulate

    exp = load_experiment(CONFIG)
    simulate(exp)  # compile / load the cache
    times, itae = [], 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = simulate(exp)
        times.append(time.perf_counter() - t0)
        itae = r.metrics["itae"]
    return min(times), statistics.median(times), itae


CHAIN_RUNS = (
    ("2-link CNN (configs/chain/2link-neural.yaml)", "configs/chain/2link-neural.yaml", []),
    (
        "2-link CNN, leakage 0.2 (bounded for 30 s)",
        "configs/chain/2link-neural.yaml",
        ["controller.adaptation.leakage=0.2"],
    ),
    ("2-link model-neural", "configs/chain/2link-model-neural.yaml", []),
    ("2-link PD", "configs/chain/2link-pd.yaml", []),
)


def best_time(path: str, sets: list[str], repeats: int = 5) -> tuple[float, int, str]:
    """(best wall time, steps completed, status) of simulate(record=False), after a warm-up."""
    from fjm_cli.io.config import load_experiment
    from fjm_cli.sim.simulation import simulate

    exp = load_experiment(ROOT / path, sets)
    simulate(exp, record=False)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = simulate(exp, record=False)
        times.append(time.perf_counter() - t0)
    return min(times), round(r.t_end / exp.simulation.dt), r.status


def time_chains() -> list[dict]:
    """Each chain run against the single-link paper run, timed alternately in this process:
    the ratio of whole runs and of the time per step (a diverged run stops early)."""
    single, single_steps, _ = best_time("configs/paper/cnn.yaml", [])
    out = []
    for label, path, sets in CHAIN_RUNS:
        t, steps, status = best_time(path, sets)
        single = min(single, best_time("configs/paper/cnn.yaml", [], 3)[0])
        out.append({"run": label, "status": status, "steps": steps, "wall_s": t})
    for row in out:  # every ratio against the best single-link time of the whole series
        row["single_s"] = single
        row["ratio"] = row["wall_s"] / single
        row["ratio_per_step"] = (row["wall_s"] / row["steps"]) / (single / single_steps)
        print(
            f"{row['run']}: {row['status']} after {row['steps']} steps, {row['wall_s']:.3f} s; "
            f"{row['ratio']:.2f}x the single-link paper run ({single:.3f} s), "
            f"{row['ratio_per_step']:.2f}x per step (target <= 3x)"
        )
    return out


CHAINS_IN_A_PROCESS = """
import json, sys
sys.path.insert(0, sys.argv[1])
import contextlib, io
import bench_loop
with contextlib.redirect_stdout(io.StringIO()):
    rows = bench_loop.time_chains()
print(json.dumps([row["ratio_per_step"] for row in rows]))
"""


def time_chains_in_processes(processes: int = 5) -> list[dict]:
    """``time_chains`` again in fresh processes (the loops from the cache): one process's
    ratio is one draw, since the chain's time moves by up to 1.5x from one process to the next
    while the single link's holds (docs/speed.md); the median of the draws per run."""
    draws = []
    for _ in range(processes):
        out = subprocess.run(
            [sys.executable, "-c", CHAINS_IN_A_PROCESS, str(Path(__file__).parent)],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        draws.append(json.loads(out.stdout.strip().splitlines()[-1]))
    out = []
    for i, (label, _, _) in enumerate(CHAIN_RUNS):
        ratios = sorted(d[i] for d in draws)
        median = statistics.median(ratios)
        out.append({"run": label, "ratio_per_step": ratios, "median": median})
        print(
            f"{label}: per step in {processes} processes "
            f"{' / '.join(f'{r:.2f}' for r in ratios)}x, median {median:.2f}x (target <= 3x)"
        )
    return out


def time_plugin(rounds: int = 5) -> dict:
    """The motor PD as a plugin (examples/controllers/pd.py) against the built-in kind pd, the
    paper's 300,000 steps, timed alternately in this process (target <= 1.1x)."""
    import tempfile

    import yaml

    with tempfile.TemporaryDirectory() as d:
        builtin = Path(d) / "pd.yaml"
        plugin = Path(d) / "pd-plugin.yaml"
        builtin.write_text(yaml.safe_dump({"controller": {"kind": "pd", "kp": 20.0, "kd": 2.0}}))
        module = str(ROOT / "examples" / "controllers" / "pd.py")
        plugin.write_text(
            yaml.safe_dump({"controller": {"kind": "plugin", "module": module,
                                           "params": {"kp": 20.0, "kd": 2.0}}})
        )  # fmt: skip
        tb, tp = [], []
        for _ in range(rounds):
            tb.append(best_time(str(builtin), [], 3)[0])
            tp.append(best_time(str(plugin), [], 3)[0])
    out = {"builtin_s": min(tb), "plugin_s": min(tp), "ratio": min(tp) / min(tb)}
    print(
        f"PD plugin {out['plugin_s']:.3f} s vs built-in pd {out['builtin_s']:.3f} s (best of "
        f"{rounds} alternating rounds): {out['ratio']:.3f}x (target <= 1.1x)"
    )
    return out


def _first_run(cache: str, config: Path = CONFIG, helper: bool = True) -> float:
    """The wall time of ``fjm run config`` with numba's cache in ``cache``, with or without
    the helper process of a first compile (``FJM_PRECOMPILE``, fjm_cli.sim.precompile)."""
    import tempfile

    fjm = Path(sys.executable).with_name("fjm")
    env = {**os.environ, "FJM_CACHE_DIR": cache, "FJM_PRECOMPILE": "1" if helper else "0"}
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        r = subprocess.run([str(fjm), "run", str(config), "--out", out, "--force", "-q"],
                           env=env, cwd=ROOT, stderr=subprocess.DEVNULL)  # fmt: skip
        assert r.returncode in (0, 1), f"fjm run {config}: exit {r.returncode}"  # 1: diverged
        return time.perf_counter() - t0


def time_helper(rounds: int = 2) -> dict:
    """The first ``fjm run`` in a fresh cache, one process against two (the helper process
    compiles the callees), alternated; best of ``rounds`` each."""
    import tempfile

    out = {}
    for config in (CONFIG, ROOT / "configs" / "chain" / "2link-neural.yaml"):
        times: dict[bool, list[float]] = {False: [], True: []}
        for _ in range(rounds):
            for helper in (False, True):
                with tempfile.TemporaryDirectory() as cache:
                    times[helper].append(_first_run(cache, config, helper))
        name = config.relative_to(ROOT).as_posix()
        alone, helped = min(times[False]), min(times[True])
        out[name] = {"one_process_s": alone, "with_helper_s": helped}
        print(f"first fjm run {name} in a fresh cache: {alone:.2f} s in one process, "
              f"{helped:.2f} s with the helper process ({helped / alone:.2f}x)")  # fmt: skip
    return out


def time_first_runs() -> dict:
    """In fresh numba caches: the first ``fjm run configs/paper/cnn.yaml`` without and after
    ``python -m fjm_cli.sim.warm`` (what ``make install`` runs), and the compile time of every
    kind (warm, one process, so the kinds compiled later reuse the shared pieces)."""
    import tempfile

    with tempfile.TemporaryDirectory() as cold, tempfile.TemporaryDirectory() as warm_dir:
        cold_s = _first_run(cold)
        t0 = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-c", "import json; from fjm_cli.sim.warm import warm; "
             "print(json.dumps(warm(1)))"],
            env={**os.environ, "FJM_CACHE_DIR": warm_dir}, capture_output=True, text=True,
            check=True,
        )  # fmt: skip
        install_s = time.perf_counter() - t0
        kinds = json.loads(out.stdout.strip().splitlines()[-1])
        warm_s = _first_run(warm_dir)
    for name, secs in kinds.items():
        print(f"compile {name}: {secs:.1f} s")
    print(
        f"first fjm run configs/paper/cnn.yaml: {cold_s:.1f} s without warming, {warm_s:.2f} s "
        f"after python -m fjm_cli.sim.warm ({install_s:.0f} s at install; target <= 3 s: "
        f"{warm_s <= 3.0})"
    )
    return {"first_run_cold_s": cold_s, "first_run_warm_s": warm_s, "warm_s": install_s,
            "compile_s": kinds}  # fmt: skip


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
    versus = time_versions(os.environ.get("FJM_BENCH_BASELINE", "a472f22"))
    if versus:
        print(
            f"loop (metrics only) this version {versus['this_s']:.3f} s, baseline "
            f"{versus['baseline']} {versus['baseline_s']:.3f} s: {versus['ratio']:.2f}x "
            f"(target <= 1.15x: {versus['ratio'] <= 1.15}); ITAE {versus['itae_this']:.10f} "
            f"vs {versus['itae_baseline']:.10f}"
        )
    chains = time_chains()
    chains_in_processes = time_chains_in_processes()
    plugin = time_plugin()
    first = time_first_runs()
    first["helper"] = time_helper()
    report = {
        "plugin_pd": plugin,
        "first_runs": first,
        "chain": chains,
        "chain_in_processes": chains_in_processes,
        "versus_baseline": versus,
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
    from fjm_cli.io.atomic import write_manifest

    write_manifest(dest, "bench")
    (dest / "loop.json").write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
