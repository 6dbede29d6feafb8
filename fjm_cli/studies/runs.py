"""Run folders and comparisons: the file-level work behind `fjm run` and `fjm compare`.

No typer here: the CLI parses and prints, this module runs and writes.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fjm_cli.core.metrics import METRIC_KEYS
from fjm_cli.io.atomic import json_text, staged_dir, write_text
from fjm_cli.io.config import Experiment, dump_yaml
from fjm_cli.io.result import SimResult
from fjm_cli.io.trace import TraceWriter, check_space, estimate_bytes, write_trace
from fjm_cli.sim.simulation import ProgressFn, n_signals, record_rows, simulate

TRACE, METRICS, CONFIG = "trace.h5", "metrics.json", "config.yaml"


def default_run_dir(exp: Experiment, root: Path = Path("results")) -> Path:
    return root / f"{exp.name}-{exp.digest()}"


def write_run_files(folder: Path, result: SimResult, trace: bool = True) -> None:
    """metrics.json (with a ``provenance`` entry), config.yaml (provenance as comments) and,
    unless already streamed, trace.h5."""
    from fjm_cli.io.provenance import provenance, yaml_header

    folder.mkdir(parents=True, exist_ok=True)
    if trace:
        write_trace(folder / TRACE, result)
    prov = provenance()
    write_text(folder / METRICS, json_text({**result.metrics, "provenance": prov}))
    write_text(folder / CONFIG, yaml_header(prov) + dump_yaml(result.experiment))


def cached_run(exp: Experiment, out: Path) -> dict[str, Any] | None:
    """The metrics of ``out`` if it is fjm's complete, intact run folder of exactly ``exp``:
    every file the manifest lists has the size and checksum fjm wrote (a truncated trace is
    no hit), and config.yaml reads back to ``exp``."""
    import yaml

    from fjm_cli.io.atomic import intact
    from fjm_cli.io.config import load_yaml

    if not (out.is_dir() and intact(out, (TRACE, METRICS, CONFIG))):
        return None
    try:
        same = load_yaml((out / CONFIG).read_text()) == exp.to_dict()
        metrics = json.loads((out / METRICS).read_text())
    except (OSError, ValueError, yaml.YAMLError, RecursionError):
        return None
    if not isinstance(metrics, dict):
        return None
    return metrics if same and metrics.get("status") in {"ok", "diverged"} else None


def simulate_to_trace(exp: Experiment, path: Path, progress: ProgressFn | None = None) -> SimResult:
    """Simulate with the trace streamed into ``path`` (memory bounded whatever the duration);
    the disk space it may need is checked first."""
    check_space(path.parent, estimate_bytes(record_rows(exp), n_signals(exp)))
    writer = TraceWriter(path)
    try:
        result = simulate(exp, progress, sink=writer)
    except BaseException:
        writer.abort()
        raise
    writer.close(result)
    return result


def run_to_dir(
    exp: Experiment, out: Path, force: bool = False, progress: ProgressFn | None = None
) -> SimResult:
    """Simulate and write trace.h5, metrics.json and config.yaml; all or nothing."""
    with staged_dir(out, force) as tmp:
        result = simulate_to_trace(exp, tmp / TRACE, progress)
        write_run_files(tmp, result, trace=False)
    return result


# ---------------------------------------------------------------------------------- compare
class ComparisonError(ValueError):
    pass


SAME_FIELDS = ("plant", "reference", "simulation")


def check_comparable(exps: list[tuple[str, Experiment]], same_terms: bool = True) -> None:
    """Distinct names; with ``same_terms`` also the same plant, reference and simulation."""
    names = [e.name for _, e in exps]
    if len(set(names)) != len(names):
        raise ComparisonError(f"experiment names must be distinct, got {names}")
    first_src, first = exps[0]
    base = first.to_dict()
    for src, exp in exps[1:] if same_terms else []:
        d = exp.to_dict()
        for section in SAME_FIELDS:
            if d[section] != base[section]:
                diff = _first_difference(base[section], d[section], section)
                raise ComparisonError(
                    f"{src}: {diff} differs from {first_src}; a comparison needs the same plant, "
                    "reference and simulation (use --allow-mismatch to compare anyway)"
                )


def _first_difference(a: Any, b: Any, path: str) -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            if a.get(k) != b.get(k):
                return _first_difference(a.get(k), b.get(k), f"{path}.{k}")
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            if x != y:
                return _first_difference(x, y, f"{path}[{i}]")
    return f"{path} ({b!r} vs {a!r})"


@dataclass(frozen=True)
class Row:
    name: str
    network: str
    metrics: dict[str, Any]
    reported: dict[str, float]


def rows_of(results: list[SimResult]) -> list[Row]:
    return [
        Row(r.name, r.network, r.metrics, dict(r.experiment.get("reported") or {})) for r in results
    ]


def table(rows: list[Row], keys: tuple[str, ...] = METRIC_KEYS) -> tuple[list[str], list[list]]:
    """Header and rows: experiment, network, status, t_end, each metric; for metrics with a
    reported value in any experiment, also `<metric> (reported)` and `<metric> rel. diff`."""
    with_reported = [k for k in keys if any(k in r.reported for r in rows)]
    header = ["experiment", "network", "status", "t_end", *keys]
    for k in with_reported:
        header += [f"{k} (reported)", f"{k} rel. diff"]
    body = []
    for r in rows:
        line = [r.name, r.network, r.metrics["status"], r.metrics["t_end"]]
        line += [r.metrics.get(k) for k in keys]
        for k in with_reported:
            rep = r.reported.get(k)
            ours = r.metrics.get(k)
            rel = (ours - rep) / rep if rep not in (None, 0) and ours is not None else None
            line += [rep, rel]
        body.append(line)
    return header, body


def _fmt(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def to_csv(header: list[str], body: list[list]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for line in body:
        w.writerow(["" if v is None else (repr(v) if isinstance(v, float) else v) for v in line])
    return buf.getvalue()


def to_markdown(header: list[str], body: list[list]) -> str:
    cells = [[_fmt(v) for v in line] for line in body]
    for line, raw in zip(cells, body, strict=True):
        for i, h in enumerate(header):
            if h.endswith("rel. diff") and raw[i] is not None:
                line[i] = f"{raw[i]:+.1%}"
            elif h.endswith("(reported)") and raw[i] is not None:
                line[i] = str(raw[i])  # as published
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(line) + " |" for line in cells]
    return "\n".join(out) + "\n"


def to_terminal(header: list[str], body: list[list], width: int = 100) -> str:
    """The table turned for a terminal: one line per metric, one column per experiment, in
    blocks of as many experiments as fit in ``width`` columns (comparison.md keeps the
    whole table, one line per experiment)."""
    md = [line.strip("|").split(" | ") for line in to_markdown(header, body).splitlines()[2:]]
    cells = [[c.strip() for c in line] for line in md]
    label_w = max(len(h) for h in header[1:])
    cols = [[line[0], *line[1:]] for line in cells]  # per experiment: name, then the values
    widths = [max(len(c) for c in col) for col in cols]
    blocks: list[list[int]] = [[]]
    used = label_w
    for i, w in enumerate(widths):
        if blocks[-1] and used + 2 + w > width:
            blocks.append([])
            used = label_w
        blocks[-1].append(i)
        used += 2 + w
    out: list[str] = []
    for b in blocks:
        if out:
            out.append("")
        out.append(" " * label_w + "".join(f"  {cols[i][0]:>{widths[i]}}" for i in b))
        for r, h in enumerate(header[1:], start=1):
            out.append(f"{h:<{label_w}}" + "".join(f"  {cols[i][r]:>{widths[i]}}" for i in b))
    return "\n".join(line.rstrip() for line in out) + "\n"


def gate(rows: list[Row], metrics: list[str]) -> tuple[bool, list[str]]:
    """True when the first row is strictly lower than every other on each metric.

    A diverged first experiment fails; a diverged rival loses to a finished first one.
    """
    first, others = rows[0], rows[1:]
    reasons: list[str] = []
    if first.metrics["status"] != "ok":
        return False, [f"{first.name} did not finish ({first.metrics['status']})"]
    for m in metrics:
        mine = first.metrics[m]
        for o in others:
            theirs = o.metrics.get(m)
            if o.metrics["status"] != "ok" or theirs is None:
                continue
            if not mine < theirs:
                reasons.append(f"{m}: {first.name} {mine:.6g} is not below {o.name} {theirs:.6g}")
    return not reasons, reasons


def joint_table(
    rows: list[Row], keys: tuple[str, ...] = METRIC_KEYS
) -> tuple[list[str], list[list]]:
    """Header and rows, one per run and joint, of the runs with per-joint metrics (chains)."""
    header = ["experiment", "network", "joint", *keys]
    body = []
    for r in rows:
        per = r.metrics.get("per_joint")
        if r.metrics["status"] != "ok" or not per:
            continue
        for j in range(len(per[keys[0]])):
            body.append([r.name, r.network, j, *(per[k][j] for k in keys)])
    return header, body


def write_comparison(folder: Path, results: list[SimResult]) -> tuple[list[str], list[list]]:
    """comparison.csv and comparison.md (for chains each metric is the worst joint; the
    per-joint values follow in comparison.md and in comparison_joints.csv)."""
    header, body = table(rows_of(results))
    write_text(folder / "comparison.csv", to_csv(header, body))
    text = to_markdown(header, body)
    jh, jb = joint_table(rows_of(results))
    if jb:
        write_text(folder / "comparison_joints.csv", to_csv(jh, jb))
        text += "\nPer joint (the table above shows the worst joint of each metric):\n\n"
        text += to_markdown(jh, jb)
    write_text(folder / "comparison.md", text)
    for r in results:
        write_run_files(folder / "runs" / r.name, r)
    return header, body
