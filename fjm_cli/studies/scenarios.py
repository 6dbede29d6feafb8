"""Scenario table: each controller under each scenario overlay, one comparison per scenario.
``fjm scenarios`` is its command.

Writes OUT/<scenario>/ (named after the scenario's file: comparison.csv, comparison.md, runs/,
figures) and OUT/summary.csv and OUT/summary.md: one row per scenario and controller.
`make scenarios` runs it on the paper's CNN, the like-for-like RBF and Liu's RBF over
configs/scenarios/.
"""

from __future__ import annotations

from pathlib import Path

from fjm_cli.io.atomic import staged_dir, write_text
from fjm_cli.io.config import load_experiment
from fjm_cli.sim.simulation import simulate
from fjm_cli.studies.runs import check_comparable, to_csv, to_markdown, write_comparison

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


def check_scenarios(scenarios: list[Path]) -> None:
    """Every scenario file readable, and no two with the same name (each names its folder and
    its rows): checked before any run."""
    from fjm_cli.io.config import ExperimentError, read_raw

    seen: dict[str, Path] = {}
    for sc in scenarios:
        read_raw(sc, "overlay")
        if sc.stem in seen:
            raise ExperimentError(
                f"--scenario {sc}: named {sc.stem!r} like --scenario {seen[sc.stem]}; each "
                "scenario names its folder and rows, so rename one of the files"
            )
        seen[sc.stem] = sc


def run_scenarios(
    controllers: list[Path],
    scenarios: list[Path],
    out: Path,
    plots: bool = True,
    on_scenario=None,
    force: bool = False,
) -> tuple[list[str], list[list]]:
    """Write OUT as one fjm folder, all or nothing: an existing OUT is replaced only with
    ``force``, and only if fjm wrote everything in it."""
    check_scenarios(scenarios)
    loaded = [
        (sc, [(str(c), load_experiment(c, overlays=[sc])) for c in controllers]) for sc in scenarios
    ]
    for _, exps in loaded:
        check_comparable(exps)
    header = ["scenario", "experiment", "network", *COLUMNS]
    body: list[list] = []
    with staged_dir(out, force, kind="scenarios") as top:
        for sc, exps in loaded:
            tmp = top / sc.stem
            tmp.mkdir()
            results = [simulate(e) for _, e in exps]
            write_comparison(tmp, results)
            if plots:
                from fjm_cli.viz.plotting import all_figures

                all_figures(results, tmp)
            for r in results:
                body.append([sc.stem, r.name, r.network, *(r.metrics.get(k) for k in COLUMNS)])
            if on_scenario is not None:
                on_scenario(sc.stem, results)
        write_text(top / "summary.csv", to_csv(header, body))
        write_text(top / "summary.md", to_markdown(header, body))
        if plots:
            from fjm_cli.studies.robust import heatmap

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
            heatmap(rows, top / "heatmap_max_ss_error.png")
    return header, body
