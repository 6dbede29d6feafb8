"""The Python face beside ``simulate``: comparisons and sweeps that return pandas DataFrames.

import fjm_cli
df = fjm_cli.compare("configs/paper/cnn.yaml", "configs/paper/rbf-liu.yaml")
grid = fjm_cli.sweep("configs/paper/cnn.yaml", ["controller.gains.*=0.5:3.0:6"], "out/")
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


class Comparison:
    """What ``compare`` returns: ``table`` (the DataFrame of ``fjm compare``, indexed by
    experiment), ``results`` (each run's SimResult, with its signals) and ``plot()`` (the
    figures of the runs together). It reads like its table: ``c["itae"]``, ``c.loc[...]``."""

    def __init__(self, table: Any, results: list[Any]) -> None:
        self.table, self.results = table, results

    def __getitem__(self, key: Any) -> Any:
        return self.table[key]

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name in ("table", "results"):
            raise AttributeError(name)
        return getattr(self.table, name)

    def __len__(self) -> int:
        return len(self.table)

    def __repr__(self) -> str:
        return repr(self.table)

    def _repr_html_(self) -> str:
        return self.table._repr_html_()

    def plot(self, which: str | None = None) -> Any:
        """The runs' figures together, as matplotlib Figures (see ``SimResult.plot``)."""
        from fjm_cli.viz.plotting import figures

        figs = figures(self.results, which)
        return next(iter(figs.values())) if which is not None and len(figs) == 1 else figs


def compare(
    *experiments: str | Path | dict[str, Any],
    overlays: list[str | Path] | None = None,
    sets: list[str] | None = None,
    same_terms: bool = True,
):
    """Run experiments on equal terms (the same plant, reference and simulation unless
    ``same_terms=False``) and return a ``Comparison``: the table of ``fjm compare`` (a
    DataFrame indexed by experiment name), the runs' results and their figures. Nothing is
    written."""
    from fjm_cli.io.config import load_experiment, validate
    from fjm_cli.io.extras import need

    pd = need("pandas", "data", "fjm_cli.compare()")
    from fjm_cli.sim.simulation import simulate
    from fjm_cli.studies.runs import check_comparable, rows_of, table

    exps = []
    for e in experiments:
        if isinstance(e, dict):
            exps.append(("<dict>", validate(e)))
        else:
            exps.append((str(e), load_experiment(e, sets or [], overlays)))
    check_comparable(exps, same_terms=same_terms)
    results = [simulate(e) for _, e in exps]
    header, body = table(rows_of(results))
    return Comparison(pd.DataFrame(body, columns=header).set_index("experiment"), results)


def sweep(
    experiment: str | Path,
    params: list[str],
    out: str | Path,
    sets: list[str] | None = None,
    **options: Any,
):
    """``fjm sweep`` from Python (``sets`` is ``--set``; the other options are those of
    ``fjm_cli.studies.sweep.run_sweep``: jobs, random, seed, overlays, ...): runs or continues the
    sweep into ``out`` and returns results.csv as a DataFrame indexed by point."""
    from fjm_cli.io.extras import need
    from fjm_cli.studies.sweep import run_sweep

    pd = need("pandas", "data", "fjm_cli.sweep()")

    if sets:
        options["overrides"] = [*options.get("overrides", []), *sets]
    folder, _ = run_sweep(experiment, params, Path(out), **options)
    return pd.read_csv(folder.results, index_col="point")
