"""What a sweep shows: the fraction of the grid where each network stays bounded, and where it
beats the other on a metric at the same settings (the paper's "easier to tune" claim)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

from fjm_cli.io.atomic import write_text
from fjm_cli.studies.sweep import read_results

KIND = "controller.approximator.kind"
CONTROLLER_KIND = "controller.kind"


def kind_of(manifest: dict[str, Any], row: dict[str, Any]) -> str:
    """The controller of a sweep row as tables name it (chebyshev, rbf, model-rbf, pd, ...)."""
    from fjm_cli.io.result import controller_label

    controller = dict(manifest["base"].get("controller") or {})
    if row.get(CONTROLLER_KIND) is not None:
        controller = {"kind": row[CONTROLLER_KIND]}
    if row.get(KIND) is not None:
        controller["approximator"] = {"kind": row[KIND]}
    return controller_label({"controller": controller})


def summarize(folder: Path, metric: str = "itae") -> dict[str, Any]:
    manifest, rows = read_results(folder)
    labels = [p["path"] for p in manifest["spec"]["params"]]
    others = [lab for lab in labels if lab not in (KIND, CONTROLLER_KIND)]
    by_kind: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by_kind[kind_of(manifest, r)].append(r)
    out: dict[str, Any] = {"metric": metric, "points": len(rows), "kinds": {}}
    cells: dict[tuple, dict[str, dict[str, Any]]] = defaultdict(dict)
    for kind, rs in by_kind.items():
        for r in rs:
            cells[tuple(r[o] for o in others)][kind] = r
    kinds = sorted(by_kind)
    for kind in kinds:
        rs = by_kind[kind]
        bounded = sum(r["status"] == "ok" for r in rs)
        entry: dict[str, Any] = {
            "points": len(rs),
            "bounded": bounded,
            "bounded_fraction": bounded / len(rs) if rs else None,
            "errors": sum(r["status"] == "error" for r in rs),
        }
        ok = [r[metric] for r in rs if r["status"] == "ok" and r[metric] is not None]
        entry[f"best_{metric}"] = min(ok) if ok else None
        if len(kinds) == 2:
            rival = kinds[1 - kinds.index(kind)]
            wins = total = 0
            for cell in cells.values():
                if kind in cell and rival in cell:
                    total += 1
                    mine, theirs = cell[kind], cell[rival]
                    if mine["status"] == "ok" and (
                        theirs["status"] != "ok" or mine[metric] < theirs[metric]
                    ):
                        wins += 1
            entry["beats_other_fraction"] = wins / total if total else None
        out["kinds"][kind] = entry
    return out


def to_markdown(s: dict[str, Any]) -> str:
    metric = s["metric"]
    lines = [
        f"| network | points | bounded | bounded fraction | best {metric} | beats the other |",
        "|---|---|---|---|---|---|",
    ]
    for kind, e in s["kinds"].items():
        best = e[f"best_{metric}"]
        beats = e.get("beats_other_fraction")
        lines.append(
            f"| {kind} | {e['points']} | {e['bounded']} | {e['bounded_fraction']:.1%} | "
            f"{'-' if best is None else f'{best:.4g}'} | "
            f"{'-' if beats is None else f'{beats:.1%}'} |"
        )
    note = (
        f"\n'beats the other': share of the grid cells (same other parameters) where this "
        f"network stays bounded and has the lower {metric}, or the other diverged.\n"
    )
    return "\n".join(lines) + "\n" + note


def write_summary(folder: Path, metric: str = "itae") -> str:
    text = to_markdown(summarize(folder, metric))
    write_text(folder / "summary.md", text)
    return text
