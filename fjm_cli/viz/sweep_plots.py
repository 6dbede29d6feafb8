"""Sweep figures. A grid: a metric against one parameter (one line per network and per value
of any further parameter), or a stability map (heatmap over two parameters, diverged cells
marked) per network, faceted by every further swept parameter. A random sweep: scatter plots
(a metric against one parameter, or every pair of parameters coloured by the metric)."""

from __future__ import annotations

import itertools
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from fjm_cli.io.atomic import atomic_path
from fjm_cli.studies.sweep import read_results
from fjm_cli.studies.sweep_summary import CONTROLLER_KIND, KIND, kind_of
from fjm_cli.viz.plotting import _save, colour, plt

MAX_PANELS = 36
MAX_LINES = 24


def _numeric(values: list[Any]) -> bool:
    return all(isinstance(v, int | float) for v in values if v is not None)


def axis_label(path: str, base: dict[str, Any] | None = None) -> str:
    """A swept parameter as an axis label: its field name and unit (from the experiment
    schema's descriptions), e.g. ``k1`` or ``amplitude [rad]``; a.b.* and a+b are named as
    such."""
    import re

    from fjm_cli.io.config import _model_at

    parts = []
    for one in path.split("+"):
        keys = one.strip().split(".")
        if keys[-1] == "*":
            parts.append("k1..k4 (together)" if keys[-2] == "gains" else f"{keys[-2]} (all)")
            continue
        model = _model_at(keys[:-1], base or {})
        field = model.model_fields.get(keys[-1]) if model is not None else None
        desc = (field.description or "") if field is not None else ""
        unit = re.search(r"\[([^\]]+)\]\s*$", desc)
        name = (
            keys[-1] if keys[-1] not in {"amplitude", "frequency", "phase"} else ".".join(keys[-2:])
        )
        parts.append(f"{name} [{unit[1]}]" if unit else name)
    return " + ".join(parts)


def _metric_label(metric: str) -> str:
    from fjm_cli.core.metric_names import METRIC_UNITS
    from fjm_cli.viz.plotting import pretty_unit

    unit = METRIC_UNITS.get(metric)
    return f"{metric} [{pretty_unit(unit)}]" if unit else metric


def _fmt(v: Any) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def sweep_figures(folder: Path, out: Path, fmt: str = "png", metric: str = "itae") -> list[Path]:
    manifest, rows = read_results(Path(folder))
    if not rows:
        raise ValueError(f"{folder}: the sweep has no finished points yet")
    if metric not in rows[0]:
        raise ValueError(f"--metric {metric!r}: not a column of {folder}/results.csv")
    labels = [p["path"] for p in manifest["spec"]["params"]]
    numeric = [
        lab
        for lab in labels
        if lab not in (KIND, CONTROLLER_KIND) and _numeric([r[lab] for r in rows])
    ]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    by_kind: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by_kind[kind_of(manifest, r)].append(r)
    if not numeric:
        raise ValueError(f"{folder}: no numeric swept parameter to plot against")
    base = manifest.get("base") or {}
    names = {lab: axis_label(lab, base) for lab in labels}
    if manifest["spec"].get("random") is not None:
        return [_scatter(by_kind, numeric, metric, out, fmt, names)]
    axes = numeric[:2]
    facets = [lab for lab in labels if lab not in (KIND, CONTROLLER_KIND) and lab not in axes]
    if len(axes) == 1:
        return [_lines(by_kind, axes[0], facets, metric, out, fmt, names)]
    return [_map(by_kind, axes, facets, metric, out, fmt, names)]


def _facet_values(by_kind, facets: list[str]) -> list[tuple]:
    combos = {tuple(r[f] for f in facets) for rs in by_kind.values() for r in rs}
    return sorted(combos, key=lambda c: tuple((str(type(v)), v) for v in c))


def _facet_title(facets: list[str], combo: tuple) -> str:
    return ", ".join(
        f"{f.rsplit('.', 1)[-1]}={_fmt(v)}" for f, v in zip(facets, combo, strict=True)
    )


def _lines(by_kind, param, facets, metric, out: Path, fmt: str, names: dict[str, str]) -> Path:
    combos = _facet_values(by_kind, facets)
    if len(combos) * len(by_kind) > MAX_LINES:
        raise ValueError(
            f"{len(combos) * len(by_kind)} lines ({', '.join(facets)} swept beside {param}) are "
            f"more than {MAX_LINES}; plot a sweep with fewer values"
        )
    fig, ax = plt.subplots(figsize=(7.5, 4.4))
    styles = ["o-", "s--", "^-.", "d:", "v-", "P--"]
    import matplotlib.transforms as mtransforms

    top_edge = mtransforms.blended_transform_factory(ax.transData, ax.transAxes)
    for i, (kind, rs) in enumerate(sorted(by_kind.items())):
        for c, combo in enumerate(combos):
            sel = [r for r in rs if tuple(r[f] for f in facets) == combo]
            sel = sorted(sel, key=lambda r: r[param])
            if not sel:
                continue
            name = kind + (f" ({_facet_title(facets, combo)})" if facets else "")
            x = [r[param] for r in sel]
            y = [r[metric] if r["status"] == "ok" else math.nan for r in sel]
            ax.plot(x, y, styles[c % len(styles)], color=colour(i), label=name, ms=4)
            dx = [r[param] for r in sel if r["status"] == "diverged"]
            if dx:  # no value to draw: marked on the top edge, outside the data
                ax.plot(
                    dx,
                    [0.97] * len(dx),
                    "x",
                    color=colour(i),
                    ms=9,
                    transform=top_edge,
                    clip_on=False,
                )
    ax.set_xlabel(names.get(param, param))
    ax.set_ylabel(_metric_label(metric))
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    ax.set_title(f"{metric} against {names.get(param, param)} (x on the top edge: diverged)")
    return _save(fig, out / f"sweep_{metric}.{fmt}")


def _cells(values: list[Any]) -> tuple[np.ndarray, np.ndarray, str]:
    """(cell centres, cell edges, axis scale) of one map axis. Numbers sit at their values
    (edges halfway between neighbours; on a log axis when they are positive and spread over
    more than 10x), so that uneven values are drawn unevenly; anything else is categorical."""
    if not _numeric(values) or len(values) < 2:
        idx = np.arange(len(values), dtype=float)
        return idx, np.arange(len(values) + 1) - 0.5, "linear"
    v = np.asarray(values, dtype=float)
    log = bool(v.min() > 0 and v.max() > 10 * v.min())
    w = np.log10(v) if log else v
    mid = (w[1:] + w[:-1]) / 2
    edges = np.concatenate([[w[0] - (mid[0] - w[0])], mid, [w[-1] + (w[-1] - mid[-1])]])
    return v, (10**edges if log else edges), "log" if log else "linear"


def _map(by_kind, params, facets, metric, out: Path, fmt: str, names: dict[str, str]):
    px, py = params
    kinds = sorted(by_kind)
    combos = _facet_values(by_kind, facets)
    n_panels = len(kinds) * len(combos)
    if n_panels > MAX_PANELS:
        raise ValueError(
            f"a stability map of {n_panels} panels (faceted by {', '.join(facets)}) is more than "
            f"{MAX_PANELS}; sweep fewer values of the extra parameters"
        )
    xs = sorted({r[px] for rs in by_kind.values() for r in rs})
    ys = sorted({r[py] for rs in by_kind.values() for r in rs})
    vals = [
        r[metric]
        for rs in by_kind.values()
        for r in rs
        if r["status"] == "ok" and r[metric] is not None
    ]
    vmin, vmax = (min(vals), max(vals)) if vals else (1.0, 10.0)
    from matplotlib.colors import LogNorm

    norm = LogNorm(vmin=vmin, vmax=max(vmax, vmin * 1.0001)) if vmin > 0 else None
    nr, nc = len(combos), len(kinds)
    fig, axes = plt.subplots(
        nr, nc, figsize=(5.2 * nc, 4.6 * nr), squeeze=False, layout="constrained"
    )
    im = None
    for ci, combo in enumerate(combos):
        for ki, kind in enumerate(kinds):
            ax = axes[ci, ki]
            z = np.full((len(ys), len(xs)), np.nan)
            status = np.full((len(ys), len(xs)), "", dtype=object)
            for r in by_kind[kind]:
                if tuple(r[f] for f in facets) != combo:
                    continue
                i, j = ys.index(r[py]), xs.index(r[px])
                status[i, j] = r["status"]
                if r["status"] == "ok" and r[metric] is not None:
                    z[i, j] = r[metric]
            ax.set_facecolor("#d9d9d9")  # cells without a value: diverged, failed or not run
            cx, ex, sx = _cells(xs)
            cy, ey, sy = _cells(ys)
            im = ax.pcolormesh(ex, ey, z, norm=norm, cmap="viridis")
            ax.set_xscale(sx)
            ax.set_yscale(sy)
            for i, j in itertools.product(range(len(ys)), range(len(xs))):
                mark = {"diverged": ("x", "red"), "error": ("!", "orange")}.get(status[i, j])
                if mark:
                    ax.text(
                        cx[j],
                        cy[i],
                        mark[0],
                        ha="center",
                        va="center",
                        color=mark[1],
                        fontsize=12,
                        fontweight="bold",
                    )
            ax.set_xticks(cx, [_fmt(v) for v in xs], rotation=45, fontsize=7)
            ax.set_yticks(cy, [_fmt(v) for v in ys], fontsize=7)
            ax.minorticks_off()
            ax.set_xlabel(names.get(px, px))
            ax.set_ylabel(names.get(py, py))
            n_ok, n_run = int(np.sum(status == "ok")), int(np.sum(status != ""))
            where = f"\n{_facet_title(facets, combo)}" if facets else ""
            ax.set_title(f"{kind}: bounded {n_ok}/{n_run} (x = diverged){where}", fontsize=10)
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), label=_metric_label(metric))
    fig.suptitle(f"Stability map: {metric}")
    path = out / f"stability_map_{metric}.{fmt}"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=150, format=fmt, bbox_inches="tight")
    plt.close(fig)
    return path


def _scatter(by_kind, params, metric, out: Path, fmt: str, names: dict[str, str]) -> Path:
    """Random sweeps: points where they were drawn, never a grid."""
    kinds = sorted(by_kind)
    pairs = list(itertools.combinations(params, 2)) or [(params[0], metric)]
    if len(pairs) * len(kinds) > MAX_PANELS:
        raise ValueError(f"{len(params)} random parameters give too many scatter panels")
    vals = [r[metric] for rs in by_kind.values() for r in rs if r["status"] == "ok" and r[metric]]
    from matplotlib.colors import LogNorm

    norm = LogNorm(vmin=min(vals), vmax=max(max(vals), min(vals) * 1.0001)) if vals else None
    nr, nc = len(kinds), len(pairs)
    fig, axes = plt.subplots(
        nr, nc, figsize=(5.0 * nc, 4.4 * nr), squeeze=False, layout="constrained"
    )
    sc = None
    for ki, kind in enumerate(kinds):
        rs = by_kind[kind]
        ok = [r for r in rs if r["status"] == "ok" and r[metric] is not None]
        bad = {s: [r for r in rs if r["status"] == s] for s in ("diverged", "error")}
        for pi, (px, py) in enumerate(pairs):
            ax = axes[ki, pi]
            if py == metric:  # one parameter: the metric against it
                ax.scatter([r[px] for r in ok], [r[metric] for r in ok], s=14, color=colour(ki))
                ax.set_yscale("log")
                top = max([r[metric] for r in ok], default=1.0) * 2
                for s, (m, c) in {"diverged": ("x", "red"), "error": ("!", "orange")}.items():
                    if bad[s]:
                        ax.scatter(
                            [r[px] for r in bad[s]],
                            [top] * len(bad[s]),
                            marker=m if m == "x" else "$!$",
                            color=c,
                            s=40,
                            label=s,
                        )
            else:
                sc = ax.scatter(
                    [r[px] for r in ok],
                    [r[py] for r in ok],
                    c=[r[metric] for r in ok],
                    norm=norm,
                    cmap="viridis",
                    s=18,
                )
                for s, (m, c) in {"diverged": ("x", "red"), "error": ("$!$", "orange")}.items():
                    if bad[s]:
                        ax.scatter(
                            [r[px] for r in bad[s]],
                            [r[py] for r in bad[s]],
                            marker=m,
                            color=c,
                            s=40,
                            label=s,
                        )
            if any(bad.values()):
                ax.legend(fontsize=7, loc="upper right")
            ax.set_xlabel(names.get(px, px))
            ax.set_ylabel(names.get(py, _metric_label(py)))
            ax.grid(alpha=0.3)
            ax.set_title(f"{kind}: {len(ok)}/{len(rs)} bounded", fontsize=10)
    if sc is not None:
        fig.colorbar(sc, ax=axes.ravel().tolist(), label=_metric_label(metric))
    fig.suptitle(f"Random sweep: {metric}")
    path = out / f"sweep_scatter_{metric}.{fmt}"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=150, format=fmt, bbox_inches="tight")
    plt.close(fig)
    return path
