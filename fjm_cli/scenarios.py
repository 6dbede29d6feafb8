"""Scenario table: each controller under each scenario overlay, one comparison per scenario.
``fjm scenarios`` is its command.

Writes OUT/<scenario>/ (comparison.csv, comparison.md, runs/, figures) and OUT/summary.csv and
OUT/summary.md: one row per scenario and controller. `make scenarios` runs it on the paper's CNN,
the like-for-like RBF and Liu's RBF over configs/scenarios/.
"""

from __future__ import annotations

from pathlib import Path

from fjm_cli.atomic import staged_dir, write_text
from fjm_cli.config import load_experiment
from fjm_cli.runs import check_comparable, to_csv, to_markdown, write_comparison
from fjm_cli.simulation import simulate

COLUMNS = (
    "status",
    "t_end",
    "itae",
    "max_ss_error",
    "rmse",
    "control_energy",
    "max_abs_tau",
    "tau_variation",
)


def run_scenarios(
    controllers: list[Path],
    scenarios: list[Path],
    out: Path,
    plots: bool = True,
    on_scenario=None,
) -> tuple[list[str], list[list]]:
    header = ["scenario", "experiment", "network", *COLUMNS]
    body: list[list] = []
    for sc in scenarios:
        exps = [(str(c), load_experiment(c, overlays=[sc])) for c in controllers]
        check_comparable(exps)
        with staged_dir(out / sc.stem, force=True) as tmp:
            results = [simulate(e) for _, e in exps]
            write_comparison(tmp, results)
            if plots:
                from fjm_cli.plotting import all_figures

                all_figures(results, tmp)
        for r in results:
            body.append([sc.stem, r.name, r.network, *(r.metrics.get(k) for k in COLUMNS)])
        if on_scenario is not None:
            on_scenario(sc.stem, results)
    write_text(out / "summary.csv", to_csv(header, body))
    write_text(out / "summary.md", to_markdown(header, body))
    if plots:
        from fjm_cli.robust_study import heatmap

        cells = [dict(zip(header, b, strict=True)) for b in body]
        rows = [
            {
                "controller": c["experiment"],
                "group": "scenario",
                "case": c["scenario"],
                "status": c["status"],
                "t_end": c["t_end"],
                "max_ss_error": c["max_ss_error"],
            }
            for c in cells
        ]
        heatmap(rows, out / "heatmap_max_ss_error.png")
    return header, body
