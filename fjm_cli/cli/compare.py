"""`fjm compare`: the same plant and reference under several controllers."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Annotated

import typer

from fjm_cli.cli.common import (
    EXIT_GATE,
    EXIT_OK,
    ForceOption,
    FormatOption,
    JsonOption,
    LazyProgress,
    OutOption,
    OverlayOption,
    QuietOption,
    SetOption,
    check_format,
    err_console,
    fail,
    invalid_input_exits,
    labelled,
    out_console,
    print_json,
)


def compare(
    experiments: Annotated[
        list[Path], typer.Argument(help="Two or more experiment files.", metavar="A.yaml B.yaml")
    ],
    set_: SetOption = None,
    overlay: OverlayOption = None,
    out: OutOption = None,
    gate: Annotated[
        str | None,
        typer.Option(
            help="Comma-separated metrics: exit 3 unless the first experiment is strictly lower "
            "than every other on each, e.g. --gate itae,max_ss_error.",
        ),
    ] = None,
    force: ForceOption = False,
    allow_mismatch: Annotated[
        bool, typer.Option(help="Compare even if plant, reference or simulation differ.")
    ] = False,
    plots: Annotated[bool, typer.Option(help="Draw the figures.")] = True,
    fmt: FormatOption = "png",
    quiet: QuietOption = False,
    json_: JsonOption = False,
) -> None:
    """Run several experiments on equal terms; write comparison.csv, comparison.md, each run's
    files under runs/, and figures in the style of the paper's Fig. 1-4 plus torque, network
    outputs and adaptation. --set applies to every experiment.

    Example: fjm compare configs/paper/cnn.yaml configs/paper/rbf-liu.yaml --gate itae
    """
    from fjm_cli.core.metrics import METRIC_KEYS
    from fjm_cli.io.atomic import foreign_entries, is_fjm_folder, staged_dir
    from fjm_cli.io.config import load_experiment, read_raw
    from fjm_cli.sim.simulation import check_memory, simulate
    from fjm_cli.studies.runs import check_comparable, rows_of, table, write_comparison
    from fjm_cli.studies.runs import gate as gate_check

    fmt = check_format(fmt)
    if len(experiments) < 2:
        raise fail("compare needs at least two experiment files")
    gate_metrics = [m.strip() for m in gate.split(",") if m.strip()] if gate else []
    bad = [m for m in gate_metrics if m not in METRIC_KEYS]
    if bad:
        raise fail(
            f"--gate: unknown metric(s) {', '.join(bad)}; choose from {', '.join(METRIC_KEYS)}"
        )
    with invalid_input_exits():
        exps = [(str(p), load_experiment(p, set_ or [], overlay)) for p in experiments]
        check_comparable(exps, same_terms=not allow_mismatch)
        for _, exp in exps:  # every run of a comparison is held in memory for the figures
            check_memory(exp, trace_in_memory=True)
        for p, (_, exp) in zip(experiments, exps, strict=True):
            if read_raw(p).get("reported") and not exp.reported and not quiet:
                err_console.print(
                    f"note: {p}: its reported values are not shown, because --overlay or --set "
                    "changed the experiment they were published for",
                    highlight=False,
                )
        if out is None:
            key = hashlib.sha256("".join(e.digest() for _, e in exps).encode()).hexdigest()[:8]
            out = Path("results") / f"compare-{key}"
            # the folder is named after these experiments: one fjm wrote holds this comparison
            if out.is_dir() and is_fjm_folder(out) and not foreign_entries(out):
                force = True
                if not quiet:
                    err_console.print(f"note: {out} holds this comparison; running it again")
        with staged_dir(out, force, kind="compare") as tmp:
            results = []
            total = sum(e.simulation.n_steps for _, e in exps)
            with LazyProgress("compare") as bar:
                base = 0
                for _, exp in exps:

                    def cb(done: int, _n: int, base: int = base) -> None:
                        bar.update(base + done, total)

                    results.append(simulate(exp, cb))
                    base += exp.simulation.n_steps
            write_comparison(tmp, results)
            if plots:
                from fjm_cli.viz.plotting import all_figures

                all_figures(results, tmp, fmt)
    ok, reasons = gate_check(rows_of(results), gate_metrics) if gate_metrics else (True, [])
    if json_:
        header, body = table(rows_of(results))
        rows = [dict(zip(header, line, strict=True)) for line in body]
        gate_doc = {"metrics": gate_metrics, "passed": ok, "reasons": reasons}
        print_json({"folder": str(out), "rows": rows, "gate": gate_doc if gate_metrics else None})
    elif not quiet:
        from fjm_cli.studies.runs import to_terminal

        typer.echo(to_terminal(*table(rows_of(results))))
        out_console.print(
            f"wrote {out}/ (the whole table: comparison.md, comparison.csv)", highlight=False
        )
    if gate_metrics:
        if not ok:
            for r in reasons:
                err_console.print(labelled("gate failed:", "bold red", r), highlight=False)
            raise typer.Exit(EXIT_GATE)
        if not quiet and not json_:
            out_console.print(
                f"gate passed: {results[0].name} is lower than every other on "
                f"{', '.join(gate_metrics)}",
                highlight=False,
            )
    raise typer.Exit(EXIT_OK)
