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


# what each controller's networks estimate: (true signal, estimate, label, unit)
NETWORK_PAIRS = (
    ("E1_true", "E1_hat", r"$E_1(x)$", "rad/s$^2$"),
    ("Delta2_true", "Delta2_hat", r"$\Delta_2$", "rad/s$^2$"),
    ("E2bar_true", "E2bar_hat", r"$\bar E_2(x)$", "rad/s$^3$"),
    ("f1_true", "f1_hat", r"link residual $f_1$", "rad/s$^2$"),
    ("f2_true", "f2_hat", r"motor residual $f_2$", "rad/s$^4$"),
)


def _pairs(r: SimResult) -> list[tuple[str, str, str, str]]:
    return [p for p in NETWORK_PAIRS if p[0] in r.signals and p[1] in r.signals]


def networks(results: list[SimResult], out: Path, fmt: str = "png") -> Path | None:
    """One column per run with networks: each estimate over the function it approximates."""
    runs = [r for r in results if _pairs(r)]
    if not runs:
        return None
    n, rows = len(runs), max(len(_pairs(r)) for r in runs)
    fig, axes = plt.subplots(rows, n, figsize=(4.2 * n, 2.5 * rows + 0.5), squeeze=False)
    for c, r in enumerate(runs):
        i = results.index(r)
        pairs = _pairs(r)
        for ax, (true, hat, tex, unit) in zip(axes[:, c], pairs, strict=False):
            ax.plot(r.time, r[true], color="grey", lw=1.4, alpha=0.6, label=f"{tex}")
            ax.plot(r.time, r[hat], color=colour(i), lw=0.8, label="network estimate")
            ax.set_ylabel(f"{tex} [{unit}]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="upper right")
        for ax in axes[len(pairs) :, c]:
            ax.set_visible(False)
        axes[0, c].set_title(label(r), fontsize=10)
        axes[len(pairs) - 1, c].set_xlabel("time [s]")
    fig.suptitle("Network outputs against the functions they approximate")
    return _save(fig, out / f"networks.{fmt}")


def adaptation(results: list[SimResult], out: Path, fmt: str = "png") -> Path | None:
    """The adapted parameters (alpha_hat, J_hat) and the weight norms of every run that has
    them."""
    runs = [r for r in results if any(k in r.signals for k in ("alpha_hat", "J_hat", "W1_norm"))]
    if not runs:
        return None
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for r in runs:
        i = results.index(r)
        if "alpha_hat" in r.signals:
            axes[0].plot(r.time, r["alpha_hat"], color=colour(i), lw=1.2,
                         label=rf"$\hat\alpha$ {r.name}")  # fmt: skip
        if "J_hat" in r.signals:
            axes[0].plot(r.time, 1.0 / r["J_hat"], color=colour(i), lw=1.2, ls="--",
                         label=rf"$1/\hat J$ {r.name}")  # fmt: skip
        for j, ls in zip((1, 2, 3), ("-", "--", ":"), strict=True):
            if f"W{j}_norm" in r.signals:
                axes[1].plot(r.time, r[f"W{j}_norm"], color=colour(i), ls=ls, lw=1.0,
                             label=f"$\\|\\hat W_{j}\\|$ {r.name}")  # fmt: skip
    alpha_true = 1.0 / results[0].experiment.get("plant", {}).get("motor_inertia", float("nan"))
    axes[0].axhline(alpha_true, label=r"true $\alpha = 1/J$", **REF_STYLE)
    axes[0].set_yscale("log")
    axes[0].set_ylabel(r"$\hat\alpha$, $1/\hat J$ [1/(kg m$^2$)]")
    axes[1].set_yscale("symlog", linthresh=1e-3)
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
    written = [
        _states(results, out, fmt, "link"),
        _states(results, out, fmt, "motor"),
        tracking(results, out, fmt),
        tracking_error(results, out, fmt),
        torque(results, out, fmt),
        networks(results, out, fmt),
        adaptation(results, out, fmt),
    ]
    return [w for w in written if w is not None]
