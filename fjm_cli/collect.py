"""``fjm collect``: the metrics and key settings of many runs in one table. No typer here.

Run folders (metrics.json + config.yaml, also those under a comparison's runs/) give one row
each; sweep and tune folders (sweep.yaml + results.csv) give one row per point, with the swept
values as the settings.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from fjm_cli.metric_names import METRIC_KEYS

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


def collect(paths: list[Path]) -> list[dict[str, Any]]:
    """Every run and sweep point found under ``paths``, as rows of COLUMNS."""
    from fjm_cli.config import load_yaml
    from fjm_cli.sweep import read_results, set_path

    rows: list[dict[str, Any]] = []
    folders: list[Path] = []
    for p in paths:
        if not p.exists():
            raise FileNotFoundError(2, "no such folder", str(p))
        candidates = [p, *sorted(q for q in p.rglob("*") if q.is_dir())] if p.is_dir() else []
        folders += [
            q for q in candidates if (q / "metrics.json").is_file() or (q / "sweep.yaml").is_file()
        ]
    for f in dict.fromkeys(folders):
        if (f / "sweep.yaml").is_file() and (f / "results.csv").is_file():
            manifest, points = read_results(f)
            labels = [p["path"] for p in manifest["spec"]["params"]]
            for pt in points:
                exp = json.loads(json.dumps(manifest["base"]))
                for lab in labels:
                    for path in _paths(lab, exp):
                        set_path(exp, path, pt[lab], str(f), lab)
                rows.append(
                    {
                        "source": str(f),
                        "point": int(pt["point"]),
                        "name": exp.get("name"),
                        **_settings(exp),
                        **{k: pt.get(k) for k in ("status", "t_end", *METRIC_KEYS)},
                    }
                )
        elif (f / "metrics.json").is_file() and (f / "config.yaml").is_file():
            metrics = json.loads((f / "metrics.json").read_text())
            exp = load_yaml((f / "config.yaml").read_text()) or {}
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


def _paths(label: str, exp: dict[str, Any]) -> list[list[str]]:
    from fjm_cli.sweep import _expand_paths

    return [list(p) for p in _expand_paths(label, exp)]


def to_csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in COLUMNS})
    return buf.getvalue()
