"""Figures in the style of the paper's Fig. 1-4, plus torque, networks and adaptation.

Every function takes results and an output folder and returns the written paths. Each
controller keeps one colour across all figures (its position in the list).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from fjm_cli.atomic import atomic_path
from fjm_cli.result import SimResult

PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2")
REF_STYLE = {"color": "black", "linestyle": "--", "linewidth": 1.0}


def colour(i: int) -> str:
    return PALETTE[i % len(PALETTE)]


def label(r: SimResult) -> str:
    return f"{r.name} ({r.network.upper() if r.network == 'rbf' else r.network.capitalize()})"


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=150, format=path.suffix.lstrip("."))
    plt.close(fig)
    return path


def _states(results: list[SimResult], out: Path, fmt: str, which: str) -> Path:
    names = {"link": ("q_l", "dq_l"), "motor": ("q_r", "dq_r")}[which]
    titles = {
        "q_l": ("link position $q_l$", "rad"),
        "dq_l": (r"link velocity $\dot q_l$", "rad/s"),
        "q_r": ("motor position $q_r$", "rad"),
        "dq_r": (r"motor velocity $\dot q_r$", "rad/s"),
    }
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for ax, sig in zip(axes, names, strict=True):
        for i, r in enumerate(results):
            ax.plot(r.time, r[sig], color=colour(i), zorder=3 - 0.1 * i, lw=1.2, label=label(r))
        if sig == "q_l":
            ax.plot(results[0].time, results[0]["q_ld"], label="$q_{ld}$", **REF_STYLE)
        title, unit = titles[sig]
        ax.set_ylabel(f"{title} [{unit}]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    n = 1 if which == "link" else 2
    fig.suptitle(f"Fig. {n}: responses of the {which} states")
    return _save(fig, out / f"fig{n}_{which}_states.{fmt}")


def tracking(results: list[SimResult], out: Path, fmt: str = "png") -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(results[0].time, results[0]["q_ld"], label="$q_{ld}$ (desired)", **REF_STYLE)
    for i, r in enumerate(results):
        ax.plot(
            r.time, r["q_l"], color=colour(i), zorder=3 - 0.1 * i, lw=1.2, label=f"$q_l$ {label(r)}"
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("link position [rad]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Fig. 3: trajectory tracking")
    return _save(fig, out / f"fig3_tracking.{fmt}")


def tracking_error(results: list[SimResult], out: Path, fmt: str = "png") -> Path:
    fig, axes = plt.subplots(2, 1, figsize=(7, 5.5))
    for i, r in enumerate(results):
        axes[0].plot(r.time, r["e1"], color=colour(i), zorder=3 - 0.1 * i, lw=1.0, label=label(r))
        axes[1].semilogy(
            r.time,
            abs(r["e1"]) + 1e-12,
            color=colour(i),
            zorder=3 - 0.1 * i,
            lw=0.8,
            label=label(r),
        )
    ss = results[0].experiment.get("simulation", {}).get("steady_state_from")
    for ax in axes:
        if ss is not None:
            ax.axvline(ss, color="grey", lw=0.8, ls=":", label="steady state from")
        ax.grid(alpha=0.3)
        ax.set_xlabel("time [s]")
    axes[0].set_ylabel("$e_1 = q_l - q_{ld}$ [rad]")
    axes[1].set_ylabel("$|e_1|$ [rad]")
    axes[0].legend(fontsize=8)
    axes[0].set_title("Fig. 4: tracking error")
    return _save(fig, out / f"fig4_tracking_error.{fmt}")


def torque(results: list[SimResult], out: Path, fmt: str = "png") -> Path:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i, r in enumerate(results):
        ax.plot(r.time, r["tau"], color=colour(i), zorder=3 - 0.1 * i, lw=1.0, label=label(r))
    ax.set_xlabel("time [s]")
    ax.set_ylabel(r"control torque $\tau$ [N m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, out / f"torque.{fmt}")


def networks(results: list[SimResult], out: Path, fmt: str = "png") -> Path:
    """One column per run: each network's estimate over the function it approximates."""
    rows = (
        ("E1", r"$E_1(x)$", "rad/s$^2$"),
        ("Delta2", r"$\Delta_2$", "rad/s$^2$"),
        ("E2bar", r"$\bar E_2(x)$", "rad/s$^3$"),
    )
    n = len(results)
    fig, axes = plt.subplots(3, n, figsize=(4.2 * n, 7.5), sharex=True, squeeze=False)
    for c, r in enumerate(results):
        for ax, (sig, tex, unit) in zip(axes[:, c], rows, strict=True):
            ax.plot(r.time, r[f"{sig}_true"], color="grey", lw=1.4, alpha=0.6, label=f"{tex}")
            ax.plot(r.time, r[f"{sig}_hat"], color=colour(c), lw=0.8, label="network estimate")
            ax.set_ylabel(f"{tex} [{unit}]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="upper right")
        axes[0, c].set_title(label(r), fontsize=10)
        axes[-1, c].set_xlabel("time [s]")
    fig.suptitle("Network outputs against the functions they approximate (eq. 30-31)")
    return _save(fig, out / f"networks.{fmt}")


def adaptation(results: list[SimResult], out: Path, fmt: str = "png") -> Path:
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for i, r in enumerate(results):
        axes[0].plot(
            r.time, r["alpha_hat"], color=colour(i), zorder=3 - 0.1 * i, lw=1.2, label=label(r)
        )
        for j, ls in zip((1, 2, 3), ("-", "--", ":"), strict=True):
            axes[1].plot(
                r.time,
                r[f"W{j}_norm"],
                color=colour(i),
                ls=ls,
                lw=1.0,
                label=f"$\\|\\hat W_{j}\\|$ {r.name}",
            )
    alpha_true = 1.0 / results[0].experiment.get("plant", {}).get("motor_inertia", float("nan"))
    axes[0].axhline(alpha_true, label=r"true $\alpha = 1/J$", **REF_STYLE)
    axes[0].set_ylabel(r"$\hat\alpha$ [1/(kg m$^2$)]")
    axes[1].set_ylabel("weight norms [-]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    return _save(fig, out / f"adaptation.{fmt}")


def all_figures(results: list[SimResult], out: str | Path, fmt: str = "png") -> list[Path]:
    """Fig. 1-4 of the paper, torque, networks and adaptation, for one or several runs."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results = [r for r in results if r.time.size > 1]
    if not results:
        return []
    return [
        _states(results, out, fmt, "link"),
        _states(results, out, fmt, "motor"),
        tracking(results, out, fmt),
        tracking_error(results, out, fmt),
        torque(results, out, fmt),
        networks(results, out, fmt),
        adaptation(results, out, fmt),
    ]
