"""The robustness study of ``make robust``: every controller on the nominal case, every
scenario of configs/scenarios/, a reference of amplitude 1.0, the 42-cell gain x leakage (or
sigma) grid and the network sizes 1-6, with one configuration per controller for every case.
On chain experiments (``make robust-chain``, with configs/chain/scenarios/) the same, every
joint's reference at amplitude 1.0 and the worst joint's errors.

    python -m fjm_cli.studies.robust --out results/robust CONTROLLER.yaml ... -- SCENARIO.yaml ...

Writes OUT/results.csv (one row per run), OUT/summary.md and OUT/heatmap_max_ss_error.png
(controller x case, diverged cells marked).
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from fjm_cli.io.atomic import write_text

GAINS = (0.5, 1.0, 1.5, 1.75, 2.0, 2.5, 3.0)
LEAKAGES = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5)  # the paper's n, or sigma for model-neural
SIZES = (1, 2, 3, 4, 5, 6)
GOOD = 0.01  # a max steady-state error below this counts as good [rad]
COLUMNS = (
    "controller",
    "group",
    "case",
    "status",
    "t_end",
    "itae",
    "max_ss_error",
    "tau_variation",
    "max_abs_tau",
)


def _tasks(controller: Path, scenarios: list[Path]) -> list[tuple[str, str, list, list]]:
    """(group, case, overlays, overrides) of every run of one controller."""
    from fjm_cli.io import kinds
    from fjm_cli.io.config import read_raw

    raw = read_raw(controller)
    c = raw.get("controller", {}) or {}
    kind = kinds.get(str(c.get("kind", "neural")))
    net = (c.get("approximator") or {}).get("kind", "chebyshev")
    out: list[tuple[str, str, list, list]] = []
    for sc in sorted(scenarios, key=lambda s: (s.stem != "nominal", s.stem)):
        out.append(("scenario", sc.stem, [sc], []))
    ref = raw.get("reference")
    if isinstance(ref, list):  # a chain's, one per joint: every joint's amplitude
        amplitude = [f"reference.{i}.amplitude=1.0" for i in range(len(ref))]
    else:
        amplitude = ["reference.amplitude=1.0"]
    out.append(("scenario", "amplitude-1.0", [], amplitude))
    gain_paths = [f"controller.gains.k{i}" for i in range(1, 5)]
    if kind.grid:
        second = kind.grid_second
        for g in GAINS:
            for lk in LEAKAGES if second else (None,):
                sets = [f"{p}={g}" for p in gain_paths]
                if second:
                    sets.append(f"{second}={lk}")
                out.append(
                    (
                        "grid",
                        f"k={g}" + (f",{second.rsplit('.', 1)[1]}={lk}" if second else ""),
                        [],
                        sets,
                    )
                )
    if kind.sized:
        field = "order" if net == "chebyshev" else "nodes"
        for n in SIZES:
            out.append(("size", f"{field}={n}", [], [f"controller.approximator.{field}={n}"]))
    return out


RESIDUALS = (("f1_true", "f1_hat", "link"), ("f2_true", "f2_hat", "motor"))


def _explained(true, est) -> tuple[float, float]:
    """(RMS of the true residual, share of it the estimate explains: 1 - RMS(true - est) /
    RMS(true)); 1 means learnt, 0 or below means not."""
    import numpy as np

    rms = float(np.sqrt(np.mean(true**2)))
    miss = float(np.sqrt(np.mean((true - est) ** 2)))
    return rms, (1.0 - miss / rms) if rms > 0 else math.nan


def _run(task: tuple[str, str, str, list, list]) -> dict[str, Any]:
    from fjm_cli.io.config import load_experiment
    from fjm_cli.sim.simulation import simulate

    controller, group, case, overlays, overrides = task
    exp = load_experiment(controller, overrides, overlays)
    from fjm_cli.io import kinds

    learns = group == "scenario" and kinds.get(exp.controller.kind).residuals
    r = simulate(exp, record=learns)
    m = r.metrics
    row = {"controller": exp.name, "group": group, "case": case,
           "ss_from": exp.simulation.steady_state_from}  # fmt: skip
    row.update({k: m.get(k) for k in COLUMNS[3:]})
    if learns and r.ok:
        late = r.time >= exp.simulation.steady_state_from
        for true, est, side in RESIDUALS:
            row[f"{side}_rms"], row[f"{side}_explained"] = _explained(r[true][late], r[est][late])
    return row


def run_study(controllers: list[Path], scenarios: list[Path], out: Path, jobs: int | None = None):
    from fjm_cli.io.config import load_experiment
    from fjm_cli.studies.sweep import _warm_up

    tasks = [(str(c), *t) for c in controllers for t in _tasks(c, scenarios)]
    for c, _, _, overlays, overrides in tasks:  # every case valid before any runs
        load_experiment(c, overrides, overlays)
    jobs = min(jobs or os.cpu_count() or 1, os.cpu_count() or 1)
    rows: list[dict[str, Any]] = []
    ctx = get_context("spawn")
    with ProcessPoolExecutor(
        jobs, mp_context=ctx, initializer=_warm_up, initargs=(os.getpid(),)
    ) as pool:
        for i, row in enumerate(pool.map(_run, tasks, chunksize=4)):
            rows.append(row)
            if (i + 1) % 25 == 0 or i + 1 == len(tasks):
                print(f"{i + 1}/{len(tasks)} runs", file=sys.stderr, flush=True)
    from fjm_cli.io.atomic import write_manifest

    out.mkdir(parents=True, exist_ok=True)
    write_manifest(out, "robust-study")
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow(
            {
                k: ("" if v is None else repr(v) if isinstance(v, float) else v)
                for k, v in r.items()
                if k in COLUMNS
            }
        )
    write_text(out / "results.csv", buf.getvalue())
    summary = summarize(rows)
    write_text(out / "summary.md", summary)
    heatmap(rows, out / "heatmap_max_ss_error.png")
    return rows, summary


def _cell(r: dict[str, Any] | None) -> str:
    if r is None:
        return "-"
    if r["status"] != "ok":
        return f"diverges ({r['t_end']:.3g} s)"
    return f"{r['max_ss_error']:.2g}"


def steady_window(rows: list[dict[str, Any]]) -> str:
    """'t >= 15 s': the steady state of the rows' experiments (their steady_state_from)."""
    starts = sorted({r["ss_from"] for r in rows if r.get("ss_from") is not None})
    if not starts:
        return "the steady state"
    each = "" if len(starts) == 1 else " (each experiment's steady_state_from)"
    return "t >= " + " or ".join(f"{v:g}" for v in starts) + " s" + each


def summarize(rows: list[dict[str, Any]]) -> str:
    names = list(dict.fromkeys(r["controller"] for r in rows))
    cases = list(dict.fromkeys(r["case"] for r in rows if r["group"] == "scenario"))
    by = {(r["controller"], r["case"]): r for r in rows}
    head = [
        "controller",
        "nominal ITAE",
        "nominal tau_variation [N m/s]",
        *(f"{c} max ss" for c in cases),
        "grid bounded / good",
        "sizes 1-6 bounded",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for n in names:
        nom = by.get((n, "nominal"))
        itae = f"{nom['itae']:.4g}" if nom and nom["status"] == "ok" else "-"
        tv = f"{nom['tau_variation']:.3g}" if nom and nom["status"] == "ok" else "-"
        grid = [r for r in rows if r["controller"] == n and r["group"] == "grid"]
        sizes = [r for r in rows if r["controller"] == n and r["group"] == "size"]
        ok = [r for r in grid if r["status"] == "ok"]
        good = [r for r in ok if r["max_ss_error"] is not None and r["max_ss_error"] < GOOD]
        g = f"{len(ok)}/{len(grid)} / {len(good)}" if grid else "-"
        bounded_sizes = [r["case"].split("=")[1] for r in sizes if r["status"] == "ok"]
        s = f"{len(bounded_sizes)}/6 ({','.join(bounded_sizes) or 'none'})" if sizes else "-"
        cells = [n, itae, tv, *(_cell(by.get((n, c))) for c in cases), g, s]
        lines.append("| " + " | ".join(cells) + " |")
    notes = (
        f"\nmax ss: max |e1| for {steady_window(rows)} [rad] (on a chain, the worst joint's). "
        "Grid: k1..k4 "
        "together in "
        f"{', '.join(map(str, GAINS))} x the leakage n (paper's controller) or sigma "
        f"(model-neural) in {', '.join(map(str, LEAKAGES))}; the exact controller has gains "
        f"only; good means max ss < {GOOD} rad. Sizes: Chebyshev order or RBF nodes. One "
        "configuration per controller, the same for every case.\n"
    )
    return "\n".join(lines) + "\n" + notes + learning(rows)


def learning(rows: list[dict[str, Any]]) -> str:
    """Where the networks learn: the share of each true residual their estimate explains in
    the steady state (t >= steady_state_from), per model-neural controller and scenario."""
    have = [r for r in rows if "link_rms" in r]
    if not have:
        return ""
    lines = [
        "\n### What the networks learn (steady state)\n",
        "| controller | case | link residual RMS [rad/s^2] | explained | motor residual RMS "
        "[rad/s^4] | explained |",
        "|---|---|---|---|---|---|",
    ]
    for r in have:
        cells = [r["controller"], r["case"]]
        for side in ("link", "motor"):
            rms, ex = r[f"{side}_rms"], r[f"{side}_explained"]
            cells += [f"{rms:.3g}", "-" if rms < 1e-9 else f"{ex:.0%}"]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append(
        "\nexplained = 1 - RMS(true - estimate) / RMS(true): 100 % is a residual learnt "
        "exactly, 0 % or less one the network does not follow (there it only adds gain). "
        "'-': no residual to learn (the nominal model is exact there).\n"
    )
    return "\n".join(lines) + "\n"


def heatmap(rows: list[dict[str, Any]], path: Path) -> Path:
    import numpy as np

    from fjm_cli.viz.plotting import plt

    names = list(dict.fromkeys(r["controller"] for r in rows))
    cases = list(dict.fromkeys(r["case"] for r in rows if r["group"] == "scenario"))
    by = {(r["controller"], r["case"]): r for r in rows}
    z = np.full((len(names), len(cases)), np.nan)
    fig, ax = plt.subplots(
        figsize=(1.25 * len(cases) + 3, 0.6 * len(names) + 2), layout="constrained"
    )
    ax.set_facecolor("#d9d9d9")
    for i, n in enumerate(names):
        for j, c in enumerate(cases):
            r = by.get((n, c))
            if r and r["status"] == "ok" and r["max_ss_error"]:
                z[i, j] = math.log10(max(r["max_ss_error"], 1e-16))
    im = ax.pcolormesh(
        np.arange(len(cases) + 1), np.arange(len(names) + 1), z, cmap="viridis_r", vmin=-12, vmax=0
    )
    for i, n in enumerate(names):
        for j, c in enumerate(cases):
            r = by.get((n, c))
            if r and r["status"] != "ok":
                ax.text(
                    j + 0.5,
                    i + 0.5,
                    "x",
                    ha="center",
                    va="center",
                    color="red",
                    fontsize=14,
                    fontweight="bold",
                )
            elif r:
                ax.text(
                    j + 0.5,
                    i + 0.5,
                    f"{r['max_ss_error']:.1g}",
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="white" if z[i, j] > -6 else "black",
                )
    ax.set_xticks(np.arange(len(cases)) + 0.5, cases, rotation=30, ha="right", fontsize=8)
    ax.set_yticks(np.arange(len(names)) + 0.5, names, fontsize=8)
    ax.invert_yaxis()
    fig.colorbar(im, ax=ax, label="log10 max ss error [rad]")
    ax.set_title(
        "Max steady-state error, controller x case (x = diverged; same settings everywhere)"
    )
    from fjm_cli.io.atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=150, format="png")
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--" not in argv:
        print(
            "usage: python -m fjm_cli.studies.robust [--out DIR] [--jobs N] CONTROLLER.yaml "
            "... -- SCENARIO.yaml ...",
            file=sys.stderr,
        )
        return 2
    i = argv.index("--")
    parser = argparse.ArgumentParser(prog="python -m fjm_cli.studies.robust")
    parser.add_argument("--out", type=Path, default=Path("results/robust"))
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("controllers", nargs="+", type=Path)
    args = parser.parse_args(argv[:i])
    from fjm_cli.io.config import ExperimentError

    try:
        _, summary = run_study(args.controllers, [Path(s) for s in argv[i + 1 :]], args.out,
                               args.jobs)  # fmt: skip
    except (ExperimentError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(summary)
    print(f"wrote {args.out}/summary.md, results.csv, heatmap_max_ss_error.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
