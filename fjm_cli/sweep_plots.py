"""Sweep figures: a metric against one parameter (one line per network), or a stability map
(heatmap of a metric over two parameters, diverged cells marked) per network."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from fjm_cli.plotting import _save, colour, plt
from fjm_cli.sweep import read_results
from fjm_cli.sweep_summary import KIND, kind_of


def _numeric(values: list[Any]) -> bool:
    return all(isinstance(v, int | float) for v in values if v is not None)


def sweep_figures(folder: Path, out: Path, fmt: str = "png", metric: str = "itae") -> list[Path]:
    manifest, rows = read_results(Path(folder))
    if not rows:
        raise ValueError(f"{folder}: the sweep has no finished points yet")
    if metric not in rows[0]:
        raise ValueError(f"--metric {metric!r}: not a column of {folder}/results.csv")
    labels = [p["path"] for p in manifest["spec"]["params"]]
    axes_params = [lab for lab in labels if lab != KIND and _numeric([r[lab] for r in rows])]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    by_kind: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by_kind[kind_of(manifest, r)].append(r)
    if len(axes_params) == 1:
        return [_lines(by_kind, axes_params[0], metric, out, fmt)]
    if len(axes_params) >= 2:
        return [_map(by_kind, axes_params[:2], metric, out, fmt)]
    raise ValueError(f"{folder}: no numeric swept parameter to plot against")


def _lines(by_kind, param: str, metric: str, out: Path, fmt: str) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, (kind, rs) in enumerate(sorted(by_kind.items())):
        rs = sorted(rs, key=lambda r: r[param])
        x = [r[param] for r in rs]
        y = [r[metric] if r["status"] == "ok" else math.nan for r in rs]
        ax.plot(x, y, "o-", color=colour(i), label=kind)
        dx = [r[param] for r in rs if r["status"] == "diverged"]
        if dx:
            ax.plot(
                dx,
                [ax.get_ylim()[1]] * len(dx),
                "x",
                color=colour(i),
                ms=9,
                label=f"{kind} diverged",
            )
    ax.set_xlabel(param)
    ax.set_ylabel(metric)
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    ax.set_title(f"{metric} against {param}")
    return _save(fig, out / f"sweep_{metric}.{fmt}")


def _map(by_kind, params: list[str], metric: str, out: Path, fmt: str) -> Path:
    px, py = params
    kinds = sorted(by_kind)
    xs = sorted({r[px] for rs in by_kind.values() for r in rs})
    ys = sorted({r[py] for rs in by_kind.values() for r in rs})
    grids = {}
    vals = []
    for kind in kinds:
        z = np.full((len(ys), len(xs)), np.nan)
        status = np.full((len(ys), len(xs)), "", dtype=object)
        for r in by_kind[kind]:
            i, j = ys.index(r[py]), xs.index(r[px])
            status[i, j] = r["status"]
            if r["status"] == "ok" and r[metric] is not None:
                z[i, j] = r[metric]
                vals.append(r[metric])
        grids[kind] = (z, status)
    vmin, vmax = (min(vals), max(vals)) if vals else (1.0, 10.0)
    fig, axes = plt.subplots(1, len(kinds), figsize=(5.2 * len(kinds), 4.4), squeeze=False)
    from matplotlib.colors import LogNorm

    norm = LogNorm(vmin=vmin, vmax=vmax) if vmin > 0 else None
    im = None
    for ax, kind in zip(axes[0], kinds, strict=True):
        z, status = grids[kind]
        ax.set_facecolor("#d9d9d9")  # cells without a value: diverged or failed
        im = ax.pcolormesh(
            np.arange(len(xs) + 1),
            np.arange(len(ys) + 1),
            z,
            norm=norm,
            cmap="viridis",
            shading="flat",
        )
        for i in range(len(ys)):
            for j in range(len(xs)):
                if status[i, j] == "diverged":
                    ax.text(
                        j + 0.5,
                        i + 0.5,
                        "x",
                        ha="center",
                        va="center",
                        color="red",
                        fontsize=12,
                        fontweight="bold",
                    )
                elif status[i, j] == "error":
                    ax.text(j + 0.5, i + 0.5, "!", ha="center", va="center", color="orange")
        ax.set_xticks(np.arange(len(xs)) + 0.5, [f"{v:.3g}" for v in xs], rotation=45, fontsize=7)
        ax.set_yticks(np.arange(len(ys)) + 0.5, [f"{v:.3g}" for v in ys], fontsize=7)
        ax.set_xlabel(px)
        ax.set_ylabel(py)
        n_ok = int(np.sum(status == "ok"))
        ax.set_title(f"{kind}: bounded {n_ok}/{status.size} (x = diverged)", fontsize=10)
    if im is not None:
        fig.colorbar(im, ax=axes[0].tolist(), label=metric)
    fig.suptitle(f"Stability map: {metric}")
    path = out / f"stability_map_{metric}.{fmt}"
    from fjm_cli.atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=150, format=fmt, bbox_inches="tight")
    plt.close(fig)
    return path
