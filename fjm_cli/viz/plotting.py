"""Figures in the style of the paper's Fig. 1-4, plus torque, networks and adaptation.

Every function takes results and an output folder and returns the written paths. Each
controller keeps one colour across all figures (its position in the list).
"""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib.pyplot as plt  # the backend is the caller's: the CLI chooses Agg for itself
import numpy as np

from fjm_cli.io.atomic import atomic_path
from fjm_cli.io.result import SimResult

PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2")
REF_STYLE = {"color": "black", "linestyle": "--", "linewidth": 1.0}


def colour(i: int) -> str:
    return PALETTE[i % len(PALETTE)]


# how a figure's legend names each kind of controller (``SimResult.network``)
NETWORK_NAMES = {
    "chebyshev": "CNN", "rbf": "RBF", "model-chebyshev": "model + CNN",
    "model-rbf": "model + RBF", "pd": "PD", "exact": "exact model", "none": "tau = 0",
}  # fmt: skip


def legend_below(source, target) -> None:
    """``source``'s legend under ``target`` (the bottom axes), outside the data."""
    handles, labels = source.get_legend_handles_labels()
    target.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, -0.22),
                  ncol=min(3, len(labels)), fontsize=7, frameon=False)  # fmt: skip


def label(r: SimResult) -> str:
    return f"{r.name} ({NETWORK_NAMES.get(r.network, r.network)})"


_KEPT: dict[str, plt.Figure] | None = None  # set by ``figures``: keep figures, write nothing


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    if _KEPT is not None:
        _KEPT[path.stem] = fig
        return path
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=150, format=path.suffix.lstrip("."))
    plt.close(fig)
    return path


class FigureSet(dict):
    """Figures by name; a notebook shows each of them once (``_ipython_display_``)."""

    def _ipython_display_(self) -> None:
        from IPython.display import display

        for fig in self.values():
            display(fig)


def figures(results: list[SimResult], which: str | None = None) -> FigureSet:
    """The figures of ``all_figures`` as matplotlib Figure objects, by file stem, e.g.
    ``fig4_tracking_error``; with ``which``, only those whose stem contains it. Nothing is
    written, and pyplot no longer holds them (closed: a notebook shows each once, as the
    value of its cell; ``fig.savefig`` still works)."""
    import tempfile

    global _KEPT
    _KEPT = kept = {}
    try:
        with tempfile.TemporaryDirectory() as tmp:
            all_figures(results, tmp)
    finally:
        _KEPT = None
    for f in kept.values():
        plt.close(f)
    chosen = FigureSet((k, f) for k, f in kept.items() if which is None or which in k)
    if not chosen:
        raise ValueError(f"no figure named like {which!r}; there are {', '.join(kept)}")
    return chosen


def events(r: SimResult) -> list[tuple[float, str]]:
    """(time, label) of what happens during a run: parameter steps and ramps, torque steps,
    and the divergence."""
    unc = r.experiment.get("uncertainty") or {}
    out: list[tuple[float, str]] = []
    for name, var in (unc.get("parameters") or {}).items():
        for st in (var or {}).get("steps") or []:
            out.append((st["time"], f"{name} {st['change']:+.0%}"))
        for rp in (var or {}).get("ramps") or []:
            out.append((rp["start"], f"{name} ramp"))
    for ch, d in (unc.get("disturbances") or {}).items():
        for st in (d or {}).get("steps") or []:
            out.append((st["time"], f"{ch} torque step"))
    if r.diverged_at is not None:
        out.append((r.diverged_at, "diverged"))
    return out


def mark_events(ax, results: list[SimResult], text: bool = True) -> None:
    """Vertical lines at each run's events (red for a divergence), labelled on top."""
    seen = set()
    for i, r in enumerate(results):
        for t, what in events(r):
            bad = what == "diverged"
            ax.axvline(t, color=colour(i) if bad else "grey", lw=0.9, ls="-." if bad else ":")
            if text and (t, what) not in seen:
                seen.add((t, what))
                ax.annotate(
                    f"{r.name}: {what}" if bad else what,
                    (t, 1.0),
                    xycoords=("data", "axes fraction"),
                    fontsize=6,
                    rotation=90,
                    ha="right",
                    va="top",
                    color="dimgrey",
                )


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
        mark_events(ax, results, text=sig in {"q_l", "q_r"})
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
    fig, axes = plt.subplots(2, 1, figsize=(7, 6.2))
    for i, r in enumerate(results):
        axes[0].plot(r.time, r["e1"], color=colour(i), zorder=3 - 0.1 * i, lw=1.0, label=label(r))
        axes[1].semilogy(
            r.time,
            abs(r["e1"]) + 1e-16,
            color=colour(i),
            zorder=3 - 0.1 * i,
            lw=0.8,
            label=label(r),
        )
    # the log panel starts at the errors' own scale: 1e-3 of the smallest run's steady error,
    # not at the numerical floor a nominal model-based run reaches
    peaks = [float(np.abs(r["e1"]).max()) for r in results if np.isfinite(r["e1"]).all()]
    lates = []
    for r in results:
        late = np.abs(r["e1"][r.time >= r.time[-1] / 2])
        if late.size and np.isfinite(late).all() and late.max() > 0:
            lates.append(float(late.max()))
    if peaks and max(peaks) > 0:
        low = max(min(lates, default=max(peaks)) * 1e-3, max(peaks) * 1e-9)
        axes[1].set_ylim(low, max(peaks) * 3)
    ss = results[0].experiment.get("simulation", {}).get("steady_state_from")
    mark_events(axes[0], results)
    mark_events(axes[1], results, text=False)
    for ax in axes:
        if ss is not None:
            ax.axvline(ss, color="grey", lw=0.8, ls=":", label="steady state from")
        ax.grid(alpha=0.3)
        ax.set_xlabel("time [s]")
    axes[0].set_ylabel("$e_1 = q_l - q_{ld}$ [rad]")
    axes[1].set_ylabel("$|e_1|$ [rad]")
    legend_below(axes[0], axes[1])
    axes[0].set_title("Fig. 4: tracking error")
    return _save(fig, out / f"fig4_tracking_error.{fmt}")


def _zoom_span(results: list[SimResult], t_end: float) -> float:
    """Two periods of the slowest reference sine, at most 5 s."""
    refs = results[0].experiment.get("reference") or {}
    refs = refs if isinstance(refs, list) else [refs]
    freqs = [
        t.get("frequency", 1.0) for r in refs for t in (r.get("terms") or [r]) if t.get("frequency")
    ]
    return min(t_end, 2 * 2 * np.pi / min(freqs, default=1.0), 5.0)


def torque(results: list[SimResult], out: Path, fmt: str = "png") -> Path:
    """The applied torque over the run and, below, a zoom on the last two reference periods
    (a chattering torque fills the whole-run panel); the commanded torque dashed where an
    actuator limit makes them differ."""
    fig, axes = plt.subplots(2, 1, figsize=(7, 6.2))
    t_end = max(float(r.time[-1]) for r in results)
    span = _zoom_span(results, t_end)
    for ax, zoom in zip(axes, (False, True), strict=True):
        for i, r in enumerate(results):
            t = r.time
            sel = t >= t_end - span if zoom else slice(None)
            ax.plot(
                t[sel], r["tau"][sel], color=colour(i), zorder=3 - 0.1 * i, lw=0.9, label=label(r)
            )
            if "tau_cmd" in r.signals and abs(r["tau_cmd"] - r["tau"]).max() > 1e-12:
                ax.plot(
                    t[sel],
                    r["tau_cmd"][sel],
                    color=colour(i),
                    lw=0.7,
                    ls="--",
                    alpha=0.7,
                    label=f"{r.name}: commanded",
                )
        ax.set_ylabel(r"torque $\tau$ [N m]")
        ax.grid(alpha=0.3)
    mark_events(axes[0], results)
    axes[0].set_title("applied torque over the run")
    axes[1].set_title(f"zoom: the last {span:.3g} s")
    axes[1].set_xlabel("time [s]")
    legend_below(axes[0], axes[1])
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


def explained_share(true: np.ndarray, est: np.ndarray) -> float:
    """1 - RMS(true - est) / RMS(true) (NaN without a residual), as the robust study and the
    ablation report it."""
    rms = float(np.sqrt(np.mean(true**2))) if true.size else 0.0
    return 1.0 - float(np.sqrt(np.mean((true - est) ** 2))) / rms if rms > 1e-9 else np.nan


def networks(results: list[SimResult], out: Path, fmt: str = "png") -> Path | None:
    """One column per run with networks: each estimate over the function it approximates,
    on the last reference periods (a whole run of a fast signal is a solid band), each panel
    scaled to what it shows, its title the share of the function the estimate explains in
    the steady state."""
    runs = [r for r in results if _pairs(r)]
    if not runs:
        return None
    n, rows = len(runs), max(len(_pairs(r)) for r in runs)
    t_end = max(float(r.time[-1]) for r in runs)
    span = _zoom_span(runs, t_end)
    fig, axes = plt.subplots(rows, n, figsize=(4.2 * n, 2.6 * rows + 0.6), squeeze=False)
    for c, r in enumerate(runs):
        i = results.index(r)
        pairs = _pairs(r)
        ss = (r.experiment.get("simulation") or {}).get("steady_state_from", 0.0)
        late = r.time >= ss
        sel = r.time >= r.time[-1] - span
        for ax, (true, hat, tex, unit) in zip(axes[:, c], pairs, strict=False):
            ax.plot(r.time[sel], r[true][sel], color="grey", lw=1.6, alpha=0.6, label="true")
            ax.plot(r.time[sel], r[hat][sel], color=colour(i), lw=0.9, label="estimate")
            shown = np.concatenate([r[true][sel], r[hat][sel]])
            shown = shown[np.isfinite(shown)]
            if shown.size:
                lo, hi = float(shown.min()), float(shown.max())
                pad = 0.1 * (hi - lo) or 0.1 * max(abs(hi), 1e-12)
                ax.set_ylim(lo - pad, hi + pad)
            ex = explained_share(r[true][late], r[hat][late])
            what = "no residual" if np.isnan(ex) else f"explained {ex:.0%} (t >= {ss:g} s)"
            ax.set_title(f"{tex}: {what}", fontsize=8)
            ax.set_ylabel(f"[{unit}]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="upper right")
        for ax in axes[len(pairs) :, c]:
            ax.set_visible(False)
        axes[len(pairs) - 1, c].set_xlabel("time [s]")
        fig.text((c + 0.5) / n, 0.955, label(r), ha="center", fontsize=10)
    fig.suptitle(f"Network estimates against what they approximate, the last {span:.3g} s",
                 y=0.995)  # fmt: skip
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    return _save(fig, out / f"networks.{fmt}")


def adaptation(results: list[SimResult], out: Path, fmt: str = "png") -> Path | None:
    """The adapted gain (alpha_hat, or 1/J_hat) on a log axis with the true 1/J marked, then
    one panel per network with its weight norm, for every run that has them."""
    runs = [r for r in results if any(k in r.signals for k in ("alpha_hat", "J_hat", "W1_norm"))]
    if not runs:
        return None
    nets = [j for j in (1, 2, 3) if any(f"W{j}_norm" in r.signals for r in runs)]
    fig, axes = plt.subplots(
        1 + len(nets), 1, figsize=(7, 2.3 * (1 + len(nets)) + 0.6), sharex=True, squeeze=False
    )
    axes = axes[:, 0]
    for k, r in enumerate(runs):
        i = results.index(r)
        # lines that coincide stay visible: wider and lighter underneath, dashed on top
        style = {"lw": 2.6 - 0.8 * min(k, 2), "alpha": 0.55 if k == 0 else 1.0,
                 "ls": ("-", "--", ":")[k % 3], "zorder": 2 + k}  # fmt: skip
        if "alpha_hat" in r.signals:
            axes[0].plot(
                r.time, r["alpha_hat"], color=colour(i), label=rf"$\hat\alpha$ {r.name}", **style
            )
        if "J_hat" in r.signals:
            axes[0].plot(
                r.time,
                1.0 / r["J_hat"],
                color=colour(i),
                lw=1.2,
                ls="--",
                label=rf"$1/\hat J$ {r.name}",
            )
        for ax, j in zip(axes[1:], nets, strict=True):
            if f"W{j}_norm" in r.signals:  # floored: a norm of exactly 0 has no log
                ax.plot(
                    r.time, np.maximum(r[f"W{j}_norm"], 1e-6), color=colour(i), lw=1.0, label=r.name
                )
    alpha_true = 1.0 / results[0].experiment.get("plant", {}).get("motor_inertia", float("nan"))
    axes[0].axhline(alpha_true, label=rf"true $\alpha = 1/J$ = {alpha_true:.3g}", **REF_STYLE)
    ends = []
    for r in runs:  # say where the estimate ends, against the truth
        if "alpha_hat" in r.signals:
            end = float(r["alpha_hat"][-1])
            ends.append(f"{r.name}: alpha_hat ends at {end:.3g}, {end / alpha_true:.3g}x the true")
        elif "J_hat" in r.signals:
            end = 1.0 / float(r["J_hat"][-1])
            ends.append(f"{r.name}: 1/J_hat ends at {end:.3g}, {end / alpha_true:.3g}x the true")
    if ends:
        axes[0].set_title("\n".join(ends), fontsize=7)
    axes[0].set_yscale("log")
    axes[0].set_ylabel(r"$\hat\alpha$, $1/\hat J$ [1/(kg m$^2$)]", fontsize=8)
    names = {
        1: "network 1 (E1, or the link residual)",
        2: "network 2 (Delta2, or the motor residual)",
        3: "network 3 (E2bar)",
    }
    for ax, j in zip(axes[1:], nets, strict=True):
        ax.set_ylabel(rf"$\|\hat W_{j}\|$", fontsize=8)
        ax.set_title(names[j], fontsize=8)
        ax.set_yscale("log")
    axes[-1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2, loc="upper right")
    return _save(fig, out / f"adaptation.{fmt}")


def pretty_unit(unit: str) -> str:
    """'N^2 m^2 s' as 'N² m² s' (superscript powers) for figure labels."""
    sup = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")
    return re.sub(r"\^(-?\d+)", lambda m: m.group(1).translate(sup), unit)


def comparison_bars(results: list[SimResult], out: Path, fmt: str = "png") -> Path:
    """The comparison table drawn: one panel per key metric, a bar per run with its value
    printed on it, diverged runs marked. Every panel has the same kind of axis: log when
    any panel's values span more than 20x, so that no metric alone is on a log axis."""
    keys = ("itae", "max_ss_error", "tau_variation", "control_energy")
    fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 3.6))

    def finite_of(k: str) -> list[float]:
        return [v for r in results if (v := r.metrics.get(k)) is not None and v > 0]

    log = any(f and max(f) > 20 * min(f) for f in map(finite_of, keys))
    for ax, k in zip(axes, keys, strict=True):
        vals = [r.metrics.get(k) for r in results]
        for i, (r, v) in enumerate(zip(results, vals, strict=True)):
            if v is None or not v > 0:
                ax.text(
                    i,
                    0.5,
                    "diverged" if r.status != "ok" else "0",
                    rotation=90,
                    ha="center",
                    va="center",
                    transform=ax.get_xaxis_transform(),
                    color="red" if r.status != "ok" else "black",
                    fontsize=8,
                )
            else:
                ax.bar(i, v, color=colour(i))
                ax.annotate(f"{v:.3g}", (i, v), xytext=(0, 2), textcoords="offset points",
                            ha="center", va="bottom", fontsize=7)  # fmt: skip
        finite = finite_of(k)
        if log:  # the bars start at the axis; room above for the values
            ax.set_yscale("log")
            if finite:
                ax.set_ylim(min(finite) / 3, max(finite) * 4)
        else:
            ax.set_ylim(0, 1.2 * max(finite, default=1.0))
        ax.set_xlim(-0.6, len(results) - 0.4)
        ax.set_xticks(
            range(len(results)), [r.name for r in results], rotation=35, ha="right", fontsize=7
        )
        from fjm_cli.core.metric_names import METRIC_UNITS

        ax.set_title(f"{k} [{pretty_unit(METRIC_UNITS.get(k, ''))}]", fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    return _save(fig, out / f"comparison_bars.{fmt}")


def is_chain(r: SimResult) -> bool:
    return r.signals["q_l"].ndim == 2


def joint_signal(r: SimResult, name: str, j: int) -> np.ndarray | None:
    """Joint j's samples of a signal (a single link is joint 0), or None if it has none."""
    v = r.signals[name]
    if v.ndim == 1:
        return v if j == 0 else None
    return v[:, j] if j < v.shape[1] else None


def n_joints(results: list[SimResult]) -> int:
    return max(r.signals["q_l"].shape[1] if is_chain(r) else 1 for r in results)


def chain_tracking(results: list[SimResult], out: Path, fmt: str = "png") -> Path:
    """One row per joint: its link angle against its reference, and |e1| on a log axis."""
    n = n_joints(results)
    fig, axes = plt.subplots(n, 2, figsize=(11, 2.6 * n + 0.6), sharex=True, squeeze=False)
    for j in range(n):
        ax, ax_e = axes[j]
        ref = next(
            joint_signal(r, "q_ld", j) for r in results if joint_signal(r, "q_l", j) is not None
        )
        ax.plot(results[0].time, ref, label=f"$q_{{ld,{j}}}$", **REF_STYLE)
        for i, r in enumerate(results):
            q, e = joint_signal(r, "q_l", j), joint_signal(r, "e1", j)
            if q is None:
                continue
            ax.plot(r.time, q, color=colour(i), lw=1.1, zorder=3 - 0.1 * i, label=label(r))
            ax_e.semilogy(r.time, np.abs(e) + 1e-12, color=colour(i), lw=0.8, label=label(r))
        for a in (ax, ax_e):
            mark_events(a, results, text=a is ax and j == 0)
            a.grid(alpha=0.3)
        ax.set_ylabel(f"joint {j}: $q_l$ [rad]")
        ax_e.set_ylabel(f"joint {j}: $|e_1|$ [rad]")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    axes[0, 0].set_title("link angles against their references")
    axes[0, 1].set_title("tracking error (log)")
    for a in axes[-1]:
        a.set_xlabel("time [s]")
    fig.suptitle("Per-joint tracking")
    return _save(fig, out / f"chain_tracking.{fmt}")


def chain_torques(results: list[SimResult], out: Path, fmt: str = "png") -> Path:
    """One row per joint: the applied torque over the run, and a zoom on its end."""
    n = n_joints(results)
    t_end = max(float(r.time[-1]) for r in results)
    span = _zoom_span(results, t_end)
    fig, axes = plt.subplots(n, 2, figsize=(11, 2.6 * n + 0.6), squeeze=False)
    for j in range(n):
        for ax, zoom in zip(axes[j], (False, True), strict=True):
            for i, r in enumerate(results):
                tau = joint_signal(r, "tau", j)
                if tau is None:
                    continue
                sel = r.time >= t_end - span if zoom else slice(None)
                ax.plot(r.time[sel], tau[sel], color=colour(i), lw=0.9, label=label(r))
            ax.grid(alpha=0.3)
            ax.set_ylabel(f"joint {j}: $\\tau$ [N m]")
        mark_events(axes[j, 0], results, text=j == 0)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    axes[0, 0].set_title("applied torque over the run")
    axes[0, 1].set_title(f"zoom: the last {span:.3g} s")
    for a in axes[-1]:
        a.set_xlabel("time [s]")
    fig.suptitle("Per-joint torques")
    return _save(fig, out / f"chain_torques.{fmt}")


def all_figures(results: list[SimResult], out: str | Path, fmt: str = "png") -> list[Path]:
    """Fig. 1-4 of the paper, torque, networks and adaptation, for one or several runs; for
    chains, per-joint tracking and torques instead."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results = [r for r in results if r.time.size > 1]
    if not results:
        return []
    if any(is_chain(r) for r in results):
        written = [
            chain_tracking(results, out, fmt),
            chain_torques(results, out, fmt),
            comparison_bars(results, out, fmt) if len(results) > 1 else None,
        ]
        return [w for w in written if w is not None]
    written = [
        _states(results, out, fmt, "link"),
        _states(results, out, fmt, "motor"),
        tracking(results, out, fmt),
        tracking_error(results, out, fmt),
        torque(results, out, fmt),
        networks(results, out, fmt),
        adaptation(results, out, fmt),
        comparison_bars(results, out, fmt) if len(results) > 1 else None,
    ]
    return [w for w in written if w is not None]
