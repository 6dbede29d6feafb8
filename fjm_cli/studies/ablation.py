"""The ablation of ``make ablation``: does learning do the work? Every neural controller against
its frozen twin (``adaptation.frozen: true``, the same code with the weights held at their
initial values), PD, the disturbance observer and the exact-model limit, on the nominal plant,
the model-error cases of configs/scenarios/ (payload, inertia error, stiffness drift, friction,
all combined) and the combined case with sensor noise or an actuator limit on top. One
configuration per controller, the same for every case.

    python -m fjm_cli.studies.ablation --out results/ablation --scenarios configs/scenarios \\
        --neural NEURAL.yaml ... --anchors ANCHOR.yaml ...

Writes OUT/results.csv (one row per run), OUT/summary.md (the tables, the ratios, the share of
each residual the networks explain, and the targets of the first neural controller, met or
not) and OUT/ablation.png.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from fjm_cli.io.atomic import write_text
from fjm_cli.studies.robust import steady_window

# (case, the overlays of configs/scenarios/ it stacks)
CASES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("nominal", ("nominal",)),
    ("payload", ("payload",)),
    ("inertia-error", ("inertia-error",)),
    ("stiffness-drift", ("stiffness-drift",)),
    ("friction", ("friction",)),
    ("combined", ("model-error",)),
    ("noise", ("model-error", "noise")),
    ("saturation", ("model-error", "saturation")),
)
# the targets of the issue that asked for this study
TARGET_CASES = ("payload", "inertia-error", "friction", "combined")
FACTOR = 5.0  # max ss error at least this many times below the frozen twin's and PD's
EXPLAINED = 0.95  # share of the link residual the networks explain in TARGET_CASES
NOMINAL = 1e-9  # nominal max ss error [rad]
TAU_FACTOR = 3.0  # tau_variation at most this many times the frozen twin's
COLUMNS = (
    "controller", "role", "case", "status", "t_end", "itae", "max_ss_error", "tau_variation",
    "max_abs_tau", "link_explained", "motor_explained", "link_estimate_explained",
    "motor_estimate_explained",
)  # fmt: skip
FROZEN = "controller.adaptation.frozen=true"


def explained(true, est) -> float:
    """1 - RMS(true - est) / RMS(true): 1 is a residual followed exactly, 0 or less one not
    followed at all; NaN when there is no residual. (The share of the mean square,
    1 - MS(true - est) / MS(true), is 1 - (1 - this)^2: 90 % here is 99 % there.)"""
    import numpy as np

    rms = float(np.sqrt(np.mean(true**2)))
    return 1.0 - float(np.sqrt(np.mean((true - est) ** 2))) / rms if rms > 1e-9 else math.nan


def _run(task: tuple[str, str, str, list[str], list[str]]) -> dict[str, Any]:
    from fjm_cli.io import kinds
    from fjm_cli.io.config import load_experiment
    from fjm_cli.sim.simulation import simulate

    path, role, case, overlays, sets = task
    exp = load_experiment(path, sets, overlays)
    residuals = kinds.get(exp.controller.kind).residuals
    r = simulate(exp, record=residuals)
    name = exp.name + (" (frozen)" if role == "frozen" else "")
    row: dict[str, Any] = {"controller": name, "role": role, "case": case,
                           "ss_from": exp.simulation.steady_state_from}  # fmt: skip
    row.update({k: r.metrics.get(k) for k in COLUMNS[3:9]})
    if residuals and r.ok:
        late = r.time >= exp.simulation.steady_state_from
        for side, n in (("link", 1), ("motor", 2)):
            true = r[f"f{n}_true"][late]
            row[f"{side}_explained"] = explained(true, r[f"f{n}_net"][late])
            row[f"{side}_estimate_explained"] = explained(true, r[f"f{n}_hat"][late])
    return row


def tasks(neural: list[Path], anchors: list[Path], scenarios: Path):
    out = []
    for case, names in CASES:
        overlays = [str(scenarios / f"{n}.yaml") for n in names]
        for p in neural:
            out.append((str(p), "learning", case, overlays, []))
            out.append((str(p), "frozen", case, overlays, [FROZEN]))
        out += [(str(p), "anchor", case, overlays, []) for p in anchors]
    return out


def run_study(
    neural: list[Path], anchors: list[Path], scenarios: Path, out: Path, jobs: int | None = None
) -> tuple[list[dict[str, Any]], str]:
    from fjm_cli.io.atomic import write_manifest
    from fjm_cli.io.config import load_experiment
    from fjm_cli.studies.sweep import _warm_up

    todo = tasks(neural, anchors, scenarios)
    for t in {(t[0], tuple(t[3]), tuple(t[4])) for t in todo}:  # refuse bad input before any run
        load_experiment(t[0], list(t[2]), list(t[1]))
    jobs = min(jobs or os.cpu_count() or 1, os.cpu_count() or 1)
    rows: list[dict[str, Any]] = []
    start = time.monotonic()
    with ProcessPoolExecutor(
        jobs, mp_context=get_context("spawn"), initializer=_warm_up, initargs=(os.getpid(),)
    ) as pool:
        for i, row in enumerate(pool.map(_run, todo)):
            rows.append(row)
            print(
                f"\r{i + 1}/{len(todo)} runs ({time.monotonic() - start:.0f} s)",
                end="" if i + 1 < len(todo) else "\n",
                file=sys.stderr,
                flush=True,
            )
    out.mkdir(parents=True, exist_ok=True)
    write_manifest(out, "ablation")
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: "" if r.get(k) is None else repr(r[k]) if isinstance(r[k], float)
                    else r[k] for k in COLUMNS})  # fmt: skip
    write_text(out / "results.csv", buf.getvalue())
    summary = summarize(rows, time.monotonic() - start)
    write_text(out / "summary.md", summary)
    figure(rows, out / "ablation.png")
    return rows, summary


def _num(x: float | None, fmt: str = ".2g") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def _cell(r: dict[str, Any] | None, key: str, fmt: str = ".2g") -> str:
    if r is None:
        return "-"
    if r["status"] != "ok":
        return f"diverged ({r['t_end']:.3g} s)"
    return _num(r[key], fmt)


def _table(rows, names, cases, key, fmt=".2g") -> list[str]:
    by = {(r["controller"], r["case"]): r for r in rows}
    out = ["| controller | " + " | ".join(cases) + " |", "|---|" + "---|" * len(cases)]
    for n in names:
        out.append(f"| {n} | " + " | ".join(_cell(by.get((n, c)), key, fmt) for c in cases) + " |")
    return out


def _ratio(a: dict | None, b: dict | None, key: str = "max_ss_error") -> float:
    """b / a of ``key``: how many times ``a`` is below ``b``; inf when b diverged."""
    if a is None or b is None or a["status"] != "ok":
        return math.nan
    if b["status"] != "ok":
        return math.inf
    return b[key] / a[key] if a[key] else math.inf


def summarize(rows: list[dict[str, Any]], seconds: float = math.nan) -> str:
    names = list(dict.fromkeys(r["controller"] for r in rows))
    cases = list(dict.fromkeys(r["case"] for r in rows))
    by = {(r["controller"], r["case"]): r for r in rows}
    learners = [r["controller"] for r in rows if r["role"] == "learning"]
    learners = list(dict.fromkeys(learners))
    anchors = list(dict.fromkeys(r["controller"] for r in rows if r["role"] == "anchor"))
    pd = next((a for a in anchors if a.startswith("pd")), None)
    lines = [
        "# Ablation: does learning do the work?",
        "",
        "Every neural controller against its frozen twin (the same configuration with "
        "`controller.adaptation.frozen: true`: the weights keep their initial values), and the "
        f"anchors {', '.join(anchors)}. One configuration per controller for every case. "
        "Cases: " + "; ".join(f"{c} = {' + '.join(o)}" for c, o in CASES) + " (overlays of "
        "configs/scenarios/).",
        "",
        f"{len(rows)} runs in {seconds:.0f} s. Regenerate: `make ablation`.",
        "",
        f"## Max steady-state error [rad] (max |e1| for {steady_window(rows)})",
        "",
        *_table(rows, names, cases, "max_ss_error"),
        "",
        "## ITAE [rad s^2]",
        "",
        *_table(rows, names, cases, "itae", ".3g"),
        "",
        "## Torque variation [N m/s] (total variation of tau per second)",
        "",
        *_table(rows, names, cases, "tau_variation", ".3g"),
        "",
        "## How many times lower the max steady-state error is",
        "",
        "Each learning controller against its frozen twin, and against "
        f"{pd or 'PD'} ('inf': the other diverged).",
        "",
        "| controller | against | " + " | ".join(cases) + " |",
        "|---|---|" + "---|" * len(cases),
    ]
    for n in learners:
        for other in (f"{n} (frozen)", pd):
            if other is None:
                continue
            cells = [_num(_ratio(by.get((n, c)), by.get((other, c))), ".3g") for c in cases]
            lines.append(f"| {n} | {other} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## What the networks explain (steady state)",
        "",
        "1 - RMS(true - network) / RMS(true) of the link and motor residuals of the nominal "
        f"model, {steady_window(rows)}; in brackets the estimate the law uses (network plus "
        "observer, "
        "filtered). '-': no residual (the nominal case) or a diverged run. This is stricter "
        "than the share of the mean square, 1 - MS(true - network) / MS(true) = "
        "1 - (1 - share)^2: 90 % here is 99 % of the mean square.",
        "",
        "| controller | side | " + " | ".join(cases) + " |",
        "|---|---|" + "---|" * len(cases),
    ]
    for n in [n for n in names if any("link_explained" in r for r in rows if r["controller"] == n)]:
        for side in ("link", "motor"):
            cells = []
            for c in cases:
                r = by.get((n, c)) or {}
                net, est = r.get(f"{side}_explained"), r.get(f"{side}_estimate_explained")
                cells.append("-" if net is None or math.isnan(net) else f"{net:.1%} ({est:.1%})")
            lines.append(f"| {n} | {side} | " + " | ".join(cells) + " |")
    if learners:
        lines += ["", *targets(rows, learners[0], pd)]
    return "\n".join(lines) + "\n"


def targets(rows: list[dict[str, Any]], n: str, pd: str | None) -> list[str]:
    """The targets of the learning issue for controller ``n``, each met or not, computed."""
    by = {(r["controller"], r["case"]): r for r in rows}
    frozen = f"{n} (frozen)"
    cases = list(dict.fromkeys(r["case"] for r in rows))
    out = [f"## Targets for {n}", ""]

    def line(ok: bool, text: str) -> None:
        out.append(f"- {'met' if ok else '**NOT met**'}: {text}")

    mine = [by.get((n, c)) for c in cases]
    bad = [c for c, r in zip(cases, mine, strict=True) if r is None or r["status"] != "ok"]
    line(not bad, "bounded in every case" + (f" (diverged: {', '.join(bad)})" if bad else ""))
    for c in TARGET_CASES:
        me = by.get((n, c))
        rf, rp = _ratio(me, by.get((frozen, c))), _ratio(me, by.get((pd, c)))
        line(rf >= FACTOR, f"{c}: {rf:.3g}x below the frozen twin (>= {FACTOR:g}x)")
        line(rp >= FACTOR, f"{c}: {rp:.3g}x below {pd} (>= {FACTOR:g}x)")
        ex = (me or {}).get("link_explained", math.nan)
        line(ex >= EXPLAINED, f"{c}: the networks explain {ex:.1%} of the link residual "
             f"(>= {EXPLAINED:.0%}; of its mean square: {1 - (1 - ex) ** 2:.2%})")  # fmt: skip
    for c in ("noise", "saturation"):
        me, p = by.get((n, c)), by.get((pd, c))
        ok = bool(me and me["status"] == "ok" and p and me["max_ss_error"] <= p["max_ss_error"])
        line(ok, f"{c}: bounded, max ss {_cell(me, 'max_ss_error')} against {pd}'s "
             f"{_cell(p, 'max_ss_error')}")  # fmt: skip
    nom = by.get((n, "nominal"))
    ok = bool(nom and nom["status"] == "ok" and nom["max_ss_error"] < NOMINAL)
    line(ok, f"nominal: max ss {_cell(nom, 'max_ss_error')} rad (< {NOMINAL:g})")
    worst = max((_ratio(by.get((frozen, c)), by.get((n, c)), "tau_variation") for c in cases),
                default=math.nan)  # fmt: skip
    line(worst <= TAU_FACTOR, f"tau_variation at most {worst:.3g}x the frozen twin's "
         f"(<= {TAU_FACTOR:g}x)")  # fmt: skip
    return out


def figure(rows: list[dict[str, Any]], path: Path) -> Path:
    """Grouped bars of the max steady-state error per case but the nominal one (log scale;
    diverged runs as a hatched bar to the top, marked x)."""
    import numpy as np

    from fjm_cli.io.atomic import atomic_path
    from fjm_cli.viz.plotting import plt

    names = list(dict.fromkeys(r["controller"] for r in rows))
    cases = [c for c in dict.fromkeys(r["case"] for r in rows) if c != "nominal"]
    by = {(r["controller"], r["case"]): r for r in rows}
    ok = [
        r["max_ss_error"]
        for r in rows
        if r["status"] == "ok" and r["max_ss_error"] and r["case"] in cases
    ]
    lo = 10 ** math.floor(math.log10(max(min(ok), 1e-16))) if ok else 1e-12
    top = 10 ** math.ceil(math.log10(max(ok))) * 10 if ok else 1.0
    fig, ax = plt.subplots(figsize=(13, 5.5), layout="constrained")
    width = 0.85 / len(names)
    cmap = plt.get_cmap("tab20")
    for i, n in enumerate(names):
        x = np.arange(len(cases)) + (i - (len(names) - 1) / 2) * width
        for j, c in enumerate(cases):
            r = by.get((n, c))
            if r is None:
                continue
            if r["status"] != "ok":
                ax.bar(x[j], top - lo, width, bottom=lo, color="none", edgecolor=cmap(i),
                       hatch="//", linewidth=0.5)  # fmt: skip
                ax.text(x[j], top * 0.5, "x", ha="center", va="center", color="red", fontsize=7)
            else:
                ax.bar(x[j], max(r["max_ss_error"], lo) - lo, width, bottom=lo, color=cmap(i))
        ax.bar(np.nan, 0, color=cmap(i), label=n)
    ax.set_yscale("log")
    ax.set_ylim(lo, top)
    ax.set_xticks(np.arange(len(cases)), cases)
    ax.set_ylabel(f"max steady-state error |e1|, {steady_window(rows)} [rad]")
    ax.set_title(
        "Ablation: each controller (dark) and its frozen twin (light), per case "
        "(hatched, x: diverged; nominal case in summary.md)"
    )
    ax.legend(fontsize=7, ncol=2, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.grid(axis="y", which="major", alpha=0.3)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130, format="png")
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m fjm_cli.studies.ablation", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--out", type=Path, default=Path("results/ablation"))
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--scenarios", type=Path, default=Path("configs/scenarios"))
    parser.add_argument("--neural", type=Path, nargs="+", required=True,
                        help="neural controllers: each runs as it is and frozen")  # fmt: skip
    parser.add_argument("--anchors", type=Path, nargs="*", default=[],
                        help="controllers without weights (PD, the observer, exact)")  # fmt: skip
    args = parser.parse_args(argv)
    from fjm_cli.io.config import ExperimentError

    try:
        _, summary = run_study(args.neural, args.anchors, args.scenarios, args.out, args.jobs)
    except (ExperimentError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(summary)
    print(f"wrote {args.out}/summary.md, results.csv, ablation.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
