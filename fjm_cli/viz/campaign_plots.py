"""Campaign figures: the empirical CDF of max_ss_error per controller, and paired scatter of the
first controller against each other one (a point per draw, failures at the edge)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from fjm_cli.viz.plotting import _save, colour

METRIC = "max_ss_error"


def _arrays(rows: list[dict[str, Any]], names: list[str]) -> dict[str, tuple[np.ndarray, ...]]:
    from fjm_cli.studies.campaign import metric_array

    out = {}
    for n in names:
        rs = sorted((r for r in rows if r["controller"] == n and r["status"] != "error"),
                    key=lambda r: r["draw"])  # fmt: skip
        out[n] = (np.array([r["draw"] for r in rs]), metric_array(rs, METRIC))
    return out


def _limits(arrays) -> tuple[float, float]:
    finite = np.concatenate([x[np.isfinite(x)] for _, x in arrays.values()] or [np.ones(1)])
    finite = finite[finite > 0]
    if not finite.size:
        return 1e-6, 1.0
    return float(finite.min()) / 2, float(finite.max()) * 4


def ecdf(rows, names, tolerance: float, out: Path, fmt: str = "png") -> Path:
    """P(max_ss_error <= x) per controller on a log x axis; failures sit at the right edge
    (the curve ends below 1 by their share) and the legend counts them."""
    arrays = _arrays(rows, names)
    lo, hi = _limits(arrays)
    fig, ax = plt.subplots(figsize=(9.5, 4.6))
    for i, (n, (_, x)) in enumerate(arrays.items()):
        fails = int(np.sum(~np.isfinite(x)))
        v = np.sort(np.clip(x[np.isfinite(x)], lo, None))
        y = np.arange(1, v.size + 1) / max(x.size, 1)
        top = y[-1] if y.size else 0.0  # below 1 by the share of failures
        ax.step(np.r_[lo, v, hi], np.r_[0.0, y, top], where="post", color=colour(i), lw=1.6,
                label=f"{n} ({fails} of {x.size} failed)")  # fmt: skip
    ax.axvline(tolerance, color="0.4", ls=":", lw=1.0, label=f"tolerance {tolerance:g} rad")
    ax.set_xscale("log")
    ax.set_xlim(lo, hi)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("max steady-state error max |e1| [rad]")
    ax.set_ylabel("share of draws at or below")
    ax.set_title(f"Empirical CDF over {max(x.size for _, x in arrays.values())} paired draws")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside the curves
    return _save(fig, out / f"campaign_ecdf.{fmt}")


def scatter(rows, names, out: Path, fmt: str = "png") -> Path | None:
    """The first controller against each other one, draw by draw, log-log, with y = x;
    a failure is drawn at the axis edge as a cross."""
    if len(names) < 2:
        return None
    arrays = _arrays(rows, names)
    lo, hi = _limits(arrays)
    first, others = names[0], names[1:]
    cols = min(3, len(others))
    nrows = -(-len(others) // cols)
    fig, axes = plt.subplots(
        nrows, cols, figsize=(max(5.0, 4.0 * cols), 0.6 + 3.8 * nrows), squeeze=False
    )
    da, xa = arrays[first]
    for k, other in enumerate(others):
        ax = axes[k // cols][k % cols]
        db, xb = arrays[other]
        common, ia, ib = np.intersect1d(da, db, return_indices=True)
        a, b = xa[ia], xb[ib]
        fail = ~np.isfinite(a) | ~np.isfinite(b)
        edge = hi / 1.5
        ax.scatter(np.where(np.isfinite(b), b, edge)[~fail], a[~fail], s=8, alpha=0.6,
                   color=colour(k + 1))  # fmt: skip
        if fail.any():
            fx, fy = np.where(np.isfinite(b), b, edge)[fail], np.where(np.isfinite(a), a, edge)
            ax.scatter(fx, fy[fail], s=14, marker="x", color="k", label=f"{int(fail.sum())} failed")
            ax.legend(fontsize=7, loc="lower right")
        ax.plot([lo, hi], [lo, hi], color="0.5", lw=0.8, ls="--")
        wins = float(np.mean(np.where(np.isinf(a) & np.isinf(b), 0.5, (a < b) + 0.5 * (a == b))))
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        ax.set_xlabel(f"{other} [rad]", fontsize=8)
        ax.set_ylabel(f"{first} [rad]", fontsize=8)
        ax.set_title(f"{first} lower on {100 * wins:.0f} % of {common.size}", fontsize=9)
        ax.grid(alpha=0.3, which="both")
    for k in range(len(others), nrows * cols):
        axes[k // cols][k % cols].set_visible(False)
    fig.suptitle(f"max steady-state error per draw\nbelow the dashed line {first} is lower; "
                 "a failure sits at the edge", fontsize=9)  # fmt: skip
    return _save(fig, out / f"campaign_pairs.{fmt}")


def campaign_figures(folder: Path, out: Path, fmt: str = "png") -> list[Path]:
    import json

    from fjm_cli.studies.campaign import collect_rows

    summary = json.loads((folder / "campaign.json").read_text())
    names = list(summary["controllers"])
    rows = collect_rows(folder, names)
    written = [ecdf(rows, names, summary["tolerance"], out, fmt), scatter(rows, names, out, fmt)]
    return [w for w in written if w is not None]
