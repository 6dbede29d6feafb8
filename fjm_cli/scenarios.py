"""Scenario table: each controller under each scenario overlay, one comparison per scenario.

    python -m fjm_cli.scenarios [--out results/scenarios] CONTROLLER.yaml ... -- SCENARIO.yaml ...

Writes OUT/<scenario>/ (comparison.csv, comparison.md, runs/, figures) and OUT/summary.csv and
OUT/summary.md: one row per scenario and controller. `make scenarios` runs it on the paper's CNN,
the like-for-like RBF and Liu's RBF over configs/scenarios/.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fjm_cli.atomic import staged_dir, write_text
from fjm_cli.config import load_experiment
from fjm_cli.runs import check_comparable, to_csv, to_markdown, write_comparison
from fjm_cli.simulation import simulate

COLUMNS = ("status", "t_end", "itae", "max_ss_error", "rmse", "control_energy", "max_abs_tau")


def run_scenarios(
    controllers: list[Path], scenarios: list[Path], out: Path, plots: bool = True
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
        print(
            f"{sc.stem}: "
            + ", ".join(f"{r.name} {r.status} itae={r.metrics['itae']}" for r in results),
            flush=True,
        )
    write_text(out / "summary.csv", to_csv(header, body))
    write_text(out / "summary.md", to_markdown(header, body))
    return header, body


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("results/scenarios"))
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("files", nargs="+", type=Path, help="controllers, then --, then scenarios")
    argv = sys.argv[1:] if argv is None else argv
    if "--" not in argv:
        ap.error("separate the controller files from the scenario files with --")
    i = argv.index("--")
    args = ap.parse_args(argv[:i])
    scenarios = [Path(p) for p in argv[i + 1 :]]
    header, body = run_scenarios(list(args.files), scenarios, args.out, not args.no_plots)
    print(to_markdown(header, body))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
