"""Python API: ``simulate(experiment) -> SimResult``. Converts the validated experiment into the
core's plain tuples and arrays, runs the compiled loop in chunks (for progress) and collects the
result."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from fjm_cli import approximators as ap
from fjm_cli import metrics as mt
from fjm_cli import reference as rf
from fjm_cli import uncertainty as unc
from fjm_cli.closed_loop import DIVERGED, N_SIGNALS, SIGNALS, LoopModel, LoopSystem, state_size
from fjm_cli.config import (
    Experiment,
    ExperimentError,
    RBFConfig,
    SineReference,
    load_experiment,
    validate,
)
from fjm_cli.controller import Adaptation, Gains
from fjm_cli.plant import PlantParams
from fjm_cli.result import SimResult

ProgressFn = Callable[[int, int], None]  # (steps done, steps total)
CHUNK_STEPS = 25_000


def as_experiment(experiment: Experiment | dict[str, Any] | str | Path) -> Experiment:
    if isinstance(experiment, Experiment):
        return experiment
    if isinstance(experiment, dict):
        return validate(experiment)
    return load_experiment(experiment)


def build(exp: Experiment) -> LoopSystem:
    """The core closed loop of an experiment, with z(0): plant x(0), zero weights, alpha_hat(0)."""
    p = exp.plant
    plant = PlantParams(
        p.link_inertia, p.motor_inertia, p.mass, p.com_distance, p.gravity, p.stiffness
    )
    r = exp.reference
    if isinstance(r, SineReference):
        ref = rf.sine(r.amplitude, r.frequency, r.phase, r.offset)
    else:
        terms = r.terms
        ref = rf.multisine(
            [t.amplitude for t in terms],
            [t.frequency for t in terms],
            [t.phase for t in terms],
            r.offset,
        )
    c = exp.controller
    gains = Gains(c.gains.k1, c.gains.k2, c.gains.k3, c.gains.k4)
    a = c.approximator
    if isinstance(a, RBFConfig):
        centers = np.asarray(a.centers, dtype=np.float64)
        if centers.ndim == 0:
            centers = np.full((a.nodes, ap.N_INPUTS), float(centers))
        net = ap.rbf(centers, a.width)
    else:
        net = ap.chebyshev(a.order)
    ad = c.adaptation
    floor = 1.0 / ad.eta if ad.floor_rate is None else ad.floor_rate
    g1, g2, g3 = ad.gamma
    adapt = Adaptation(g1, g2, g3, ad.leakage, ad.eta, ad.alpha_min, floor)
    nb = ap.n_basis(net)
    act = exp.uncertainty.actuator
    max_torque = act.max_torque if act and act.max_torque else np.inf
    max_rate = act.max_rate if act and act.max_rate else np.inf
    model = LoopModel(
        plant, gains, adapt, net.kind, net.order, net.width, nb, ref.kind, ref.offset,
        max_torque, max_rate,
    )  # fmt: skip
    z0 = np.zeros(state_size(nb))
    z0[:4] = p.initial_state
    z0[-1] = ad.alpha_init
    return LoopSystem(
        model,
        net,
        ref,
        z0,
        unc.param_terms(exp.uncertainty.parameters),
        unc.torque_terms(exp),
        unc.held_signals(exp),
    )


class RowSink(Protocol):
    """Receives the recorded rows of a run, block by block, in SIGNALS column order."""

    def append(self, rows: np.ndarray) -> None: ...


class _ArraySink:
    def __init__(self, n_rows: int) -> None:
        self.rows = np.full((n_rows, N_SIGNALS), np.nan)
        self.n = 0

    def append(self, rows: np.ndarray) -> None:
        self.rows[self.n : self.n + rows.shape[0]] = rows
        self.n += rows.shape[0]


MEMORY_BUDGET = 4 << 30  # in-memory traces above this (or a quarter of free RAM) are refused


def _available_memory() -> int:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return MEMORY_BUDGET * 4


def record_rows(exp: Experiment, record: bool = True) -> int:
    """Rows of the recorded trace of ``exp``."""
    n = exp.simulation.n_steps
    return n // (exp.simulation.record_every if record else n) + 1


def check_memory(exp: Experiment, trace_in_memory: bool) -> None:
    """ExperimentError before allocating when the run would not fit in memory: the per-step
    random signals (noise, random torques) and, unless streamed, the recorded trace."""
    s = exp.simulation
    need = 0
    if unc.has_held_signals(exp):
        need += (s.n_steps + 1) * 6 * 8
    rows = record_rows(exp)
    if trace_in_memory:
        need += rows * N_SIGNALS * 8
    budget = min(MEMORY_BUDGET, _available_memory() // 4)
    if need > budget:
        hint = (
            f"record fewer rows (now {rows}) with a larger simulation.record_every, or use "
            "fjm run, which streams the trace to disk"
            if trace_in_memory
            else "shorten simulation.duration or enlarge simulation.dt"
        )
        raise ExperimentError(
            f"{exp.name}: the run needs {need / 2**30:.2f} GiB of memory, more than the "
            f"{budget / 2**30:.2f} GiB allowed; {hint}"
        )


def simulate(
    experiment: Experiment | dict[str, Any] | str | Path,
    progress: ProgressFn | None = None,
    record: bool = True,
    sink: RowSink | None = None,
) -> SimResult:
    """Run one closed loop (fixed-step RK4, compiled) and return its result.

    With ``record=False`` only the first and last samples are kept (sweeps): the metrics, which
    are accumulated over every step, are the same. With a ``sink`` the recorded rows go to it
    chunk by chunk (memory bounded whatever the duration) and the result holds no signals.
    """
    exp = as_experiment(experiment)
    check_memory(exp, trace_in_memory=sink is None and record)
    loop = build(exp)
    z = loop.z0.copy()
    s = exp.simulation
    n_steps = s.n_steps
    every = s.record_every if record else n_steps
    memory = _ArraySink(n_steps // every + 1) if sink is None else None
    out_rows: RowSink = memory if memory is not None else sink  # type: ignore[assignment]
    buf = np.full((min(n_steps, CHUNK_STEPS) // every + 2, N_SIGNALS), np.nan)
    acc = mt.new_accumulator()
    status, k, row0 = 0, 0, 0
    while k < n_steps and status == 0:
        stop = min(n_steps, k + CHUNK_STEPS)
        status, k = loop.run(
            z, k, stop, s.dt, every, s.steady_state_from, s.divergence_bound, buf, acc, row0=row0
        )
        rows_end = (k - 1) // every + 1  # rows of the steps observed so far
        out_rows.append(buf[: rows_end - row0])
        row0 = rows_end
        if progress is not None:
            progress(k, n_steps)
    if status == DIVERGED:
        t_end = round(k * s.dt, 12)
        metrics: dict[str, Any] = dict.fromkeys(mt.METRIC_KEYS)
        state = "diverged"
        diverged_at: float | None = t_end
    else:
        loop.observe(n_steps, n_steps * s.dt, s.dt, z, every, s.steady_state_from, buf, acc, row0)
        if n_steps % every == 0:
            out_rows.append(buf[:1])
        t_end = round(n_steps * s.dt, 12)
        metrics = mt.finalize(acc)
        state = "ok"
        diverged_at = None
    out = {"status": state, "t_end": t_end, "diverged_at": diverged_at, **metrics}
    signals: dict[str, np.ndarray] = {}
    if memory is not None:
        signals = {name: memory.rows[: memory.n, i].copy() for i, (name, _) in enumerate(SIGNALS)}
    units = dict(SIGNALS)
    return SimResult(exp.name, signals, units, state, t_end, diverged_at, out, exp.to_dict())
