"""``fjm collect``: the metrics and key settings of many runs in one table. No typer here.

Run folders (metrics.json + config.yaml, also those under a comparison's runs/) give one row
each; sweep and tune folders (sweep.yaml + results.csv) give one row per point, with the swept
values as the settings.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fjm_cli.core.metric_names import METRIC_KEYS

SETTINGS = {
    "controller": ("controller", "kind"),
    "network": ("controller", "approximator", "kind"),
    "order": ("controller", "approximator", "order"),
    "nodes": ("controller", "approximator", "nodes"),
    "k1": ("controller", "gains", "k1"),
    "k2": ("controller", "gains", "k2"),
    "k3": ("controller", "gains", "k3"),
    "k4": ("controller", "gains", "k4"),
    "leakage": ("controller", "adaptation", "leakage"),
    "sigma": ("controller", "adaptation", "sigma"),
    "kp": ("controller", "kp"),
    "kd": ("controller", "kd"),
    "amplitude": ("reference", "amplitude"),
    "frequency": ("reference", "frequency"),
    "dt": ("simulation", "dt"),
    "duration": ("simulation", "duration"),
}
COLUMNS = ("source", "point", "name", *SETTINGS, "uncertain", "status", "t_end", *METRIC_KEYS)


def _get(d: Any, keys: tuple[str, ...]) -> Any:
    for k in keys:
        d = d.get(k) if isinstance(d, dict) else None
    return d


def _settings(exp: dict[str, Any]) -> dict[str, Any]:
    row = {name: _get(exp, keys) for name, keys in SETTINGS.items()}
    row["controller"] = row["controller"] or "neural"
    row["uncertain"] = _any_leaf(exp.get("uncertainty"))
    return row


def _any_leaf(d: Any) -> bool:
    """Whether an uncertainty section sets anything (nulls and empty lists set nothing)."""
    if isinstance(d, dict):
        return any(_any_leaf(v) for v in d.values())
    if isinstance(d, list):
        return bool(d)
    return d is not None


def collect(paths: list[Path], warn: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    """Every run and sweep point found under ``paths``, as rows of COLUMNS. A folder whose
    files cannot be read as fjm's is skipped with one ``warn`` line naming the file."""
    rows: list[dict[str, Any]] = []
    folders: list[Path] = []
    for p in paths:
        if not p.exists():
            raise FileNotFoundError(2, "no such folder", str(p))
        if not p.is_dir():
            raise NotADirectoryError(20, "not a folder (collect searches folders)", str(p))
        candidates = [p, *sorted(q for q in p.rglob("*") if q.is_dir())]
        folders += [
            q for q in candidates if (q / "metrics.json").is_file() or (q / "sweep.yaml").is_file()
        ]
    for f in dict.fromkeys(folders):
        try:
            rows += _folder_rows(f)
        except _SkipError as err:
            if warn is not None:
                warn(f"skipped {err}")
    return rows


class _SkipError(Exception):
    """A folder that is not a readable fjm folder; the message names the file and why."""


def _folder_rows(f: Path) -> list[dict[str, Any]]:
    import yaml

    from fjm_cli.io.config import ExperimentError, load_yaml
    from fjm_cli.studies.sweep import SweepError, read_results, set_path

    rows: list[dict[str, Any]] = []
    if (f / "sweep.yaml").is_file() and (f / "results.csv").is_file():
        try:
            manifest, points = read_results(f)
        except (SweepError, OSError, UnicodeDecodeError, csv.Error) as err:
            raise _SkipError(
                str(err) if str(f) in str(err) else f"{f / 'results.csv'}: {err}"
            ) from None
        if not isinstance(manifest.get("base"), dict):
            raise _SkipError(f"{f / 'sweep.yaml'}: no base experiment (damaged?)")
        labels = [p["path"] for p in manifest["spec"]["params"]]
        for pt in points:
            if any(lab not in pt for lab in labels) or "point" not in pt:
                raise _SkipError(f"{f / 'results.csv'}: its columns are not those of the sweep")
            exp = json.loads(json.dumps(manifest["base"]))
            try:
                for lab in labels:
                    for path in _paths(str(lab), exp):
                        set_path(exp, path, pt[lab], str(f), str(lab))
                point = int(pt["point"])
            except (ExperimentError, SweepError, ValueError, TypeError) as err:
                raise _SkipError(f"{f / 'results.csv'}: {str(err).splitlines()[0][:200]}") from None
            rows.append(
                {
                    "source": str(f),
                    "point": point,
                    "name": exp.get("name"),
                    **_settings(exp),
                    **{k: pt.get(k) for k in ("status", "t_end", *METRIC_KEYS)},
                }
            )
    elif (f / "metrics.json").is_file() and (f / "config.yaml").is_file():
        try:
            metrics = json.loads((f / "metrics.json").read_text())
        except (OSError, ValueError) as err:
            raise _SkipError(
                f"{f / 'metrics.json'}: not readable JSON ({str(err)[:120]})"
            ) from None
        if not isinstance(metrics, dict):
            raise _SkipError(f"{f / 'metrics.json'}: not a metrics mapping")
        try:
            exp = load_yaml((f / "config.yaml").read_text()) or {}
        except (OSError, ValueError, yaml.YAMLError, RecursionError) as err:
            reason = str(err).splitlines()[0][:120] if str(err) else type(err).__name__
            raise _SkipError(f"{f / 'config.yaml'}: not readable YAML ({reason})") from None
        if not isinstance(exp, dict):
            raise _SkipError(f"{f / 'config.yaml'}: not an experiment mapping")
        rows.append(
            {
                "source": str(f),
                "point": None,
                "name": exp.get("name"),
                **_settings(exp),
                **{k: metrics.get(k) for k in ("status", "t_end", *METRIC_KEYS)},
            }
        )
    return rows


def is_collect_table(path: Path) -> bool:
    """Whether ``path`` is a table ``fjm collect`` wrote (its columns are collect's)."""
    try:
        if path.suffix.lower() == ".parquet":
            import pyarrow.parquet as pq

            return list(pq.read_schema(path).names[: len(COLUMNS)]) == list(COLUMNS)
        with open(path, newline="") as fh:
            return next(csv.reader(fh), None) == list(COLUMNS)
    except Exception:  # unreadable means not ours
        return False


def _paths(label: str, exp: dict[str, Any]) -> list[list[str]]:
    from fjm_cli.studies.sweep import _expand_paths

    return [list(p) for p in _expand_paths(label, exp)]


def to_csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in COLUMNS})
    return buf.getvalue()
