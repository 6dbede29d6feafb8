"""Python API: ``simulate(experiment) -> SimResult``. Converts the validated experiment into the
core's plain tuples and arrays, runs the compiled loop in chunks (for progress) and collects the
result."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numpy as np

from fjm_cli import approximators as ap
from fjm_cli import controllers as ctl
from fjm_cli import metrics as mt
from fjm_cli import reference as rf
from fjm_cli import uncertainty as unc
from fjm_cli.closed_loop import DIVERGED, LoopModel, LoopSystem, signals_of
from fjm_cli.config import (
    ChebyshevConfig,
    ExactController,
    Experiment,
    ExperimentError,
    ModelNeuralController,
    NeuralController,
    PDController,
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


def _network(a: ChebyshevConfig | RBFConfig) -> ap.Network:
    if isinstance(a, RBFConfig):
        if a.centers == "spread":
            line = np.linspace(-1.0, 1.0, a.nodes) if a.nodes > 1 else np.zeros(1)
            centers = np.repeat(line[:, None], ap.N_INPUTS, axis=1)
        else:
            centers = np.asarray(a.centers, dtype=np.float64)
            if centers.ndim == 0:
                centers = np.full((a.nodes, ap.N_INPUTS), float(centers))
        return ap.rbf(centers, a.width)
    return ap.chebyshev(a.order)


def _gains(g) -> Gains:
    return Gains(g.k1, g.k2, g.k3, g.k4)


def build_controller(exp: Experiment, plant: PlantParams) -> tuple[NamedTuple, np.ndarray]:
    """The controller part of an experiment (``fjm_cli.controllers``) and its initial state."""
    c = exp.controller
    if isinstance(c, NeuralController):
        net = _network(c.approximator)
        nb = ap.n_basis(net)
        ad = c.adaptation
        floor = 1.0 / ad.eta if ad.floor_rate is None else ad.floor_rate
        g1, g2, g3 = ad.gamma
        adapt = Adaptation(g1, g2, g3, ad.leakage, ad.eta, ad.alpha_min, floor)
        ctrl = ctl.NeuralCtl(
            _gains(c.gains), adapt, net.kind, net.order, net.width, nb, net.centers,
            np.zeros(nb), np.zeros((nb, ap.N_INPUTS)),
        )  # fmt: skip
        z0 = np.zeros(3 * nb + 1)
        z0[-1] = ad.alpha_init
        return ctrl, z0
    if isinstance(c, ModelNeuralController):
        net = _network(c.approximator)
        nb = ap.n_basis(net)
        D, J, k = plant.link_inertia, plant.motor_inertia, plant.stiffness
        mgl = plant.mass * plant.gravity * plant.com_distance
        ai = c.adaptive_inertia
        g1, g2 = c.adaptation.gamma
        ctrl = ctl.ModelNeuralCtl(
            _gains(c.gains), k / D, mgl / D, k, J, net.kind, net.order, net.width, nb,
            net.centers, np.asarray(c.input_scales, dtype=np.float64), g1, g2,
            c.adaptation.sigma, c.filter_time, ai is not None, ai.gain if ai else 0.0,
            ai.lower if ai else 0.0, ai.upper if ai else 0.0, np.zeros(ap.N_INPUTS),
            np.zeros(nb),
        )  # fmt: skip
        z0 = np.zeros(2 * nb + 4)
        z0[-1] = (ai.initial or 2.0 * J) if ai else J
        return ctrl, z0
    if isinstance(c, ExactController):
        return ctl.ExactCtl(_gains(c.gains), plant), np.zeros(0)
    if isinstance(c, PDController):
        return ctl.PDCtl(c.kp, c.kd, plant), np.zeros(0)
    return ctl.NoCtl(), np.zeros(0)


def build(exp: Experiment, held: bool = True) -> LoopSystem:
    """The core closed loop of an experiment, with z(0) = [plant x(0), controller states].
    With ``held=False`` the per-step random signals are left for ``simulate`` to stream."""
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
    ctrl, zc = build_controller(exp, plant)
    act = exp.uncertainty.actuator
    max_torque = act.max_torque if act and act.max_torque else np.inf
    max_rate = act.max_rate if act and act.max_rate else np.inf
    model = LoopModel(plant, ref.kind, ref.offset, max_torque, max_rate)
    z0 = np.concatenate([np.asarray(p.initial_state, dtype=np.float64), zc])
    return LoopSystem(
        model,
        ctrl,
        ref,
        z0,
        unc.param_terms(exp.uncertainty.parameters),
        unc.torque_terms(exp),
        unc.held_signals(exp) if held else np.zeros((0, 6)),
    )


class RowSink(Protocol):
    """Receives the recorded rows of a run, block by block: ``start(columns)`` once with the
    (name, unit) of every column (optional), then ``append(rows)``."""

    def append(self, rows: np.ndarray) -> None: ...


class _ArraySink:
    def __init__(self, n_rows: int, n_cols: int) -> None:
        self.rows = np.full((n_rows, n_cols), np.nan)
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


def n_signals(exp: Experiment) -> int:
    """Columns of the record buffer of ``exp`` (an upper bound without building the loop)."""
    from fjm_cli.closed_loop import N_COMMON

    return N_COMMON + max(len(s) for s in (ctl.NEURAL_SIGNALS, ctl.MODEL_NEURAL_SIGNALS))


def record_rows(exp: Experiment, record: bool = True) -> int:
    """Rows of the recorded trace of ``exp``."""
    n = exp.simulation.n_steps
    return n // (exp.simulation.record_every if record else n) + 1


def check_memory(exp: Experiment, trace_in_memory: bool) -> None:
    """ExperimentError before allocating when the recorded trace, unless streamed, would not
    fit in memory."""
    need = 0  # the per-step random signals are streamed chunk by chunk (uncertainty.HeldStream)
    rows = record_rows(exp)
    if trace_in_memory:
        need += rows * n_signals(exp) * 8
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
    loop = build(exp, held=False)
    stream = unc.HeldStream(exp) if unc.has_held_signals(exp) else None
    z = loop.z0.copy()
    s = exp.simulation
    n_steps = s.n_steps
    every = s.record_every if record else n_steps
    columns = signals_of(loop.ctrl)
    memory = _ArraySink(n_steps // every + 1, len(columns)) if sink is None else None
    out_rows: RowSink = memory if memory is not None else sink  # type: ignore[assignment]
    if sink is not None and hasattr(sink, "start"):
        sink.start(columns)
    buf = np.full((min(n_steps, CHUNK_STEPS) // every + 2, len(columns)), np.nan)
    acc = mt.new_accumulator()
    status, k, row0 = 0, 0, 0
    while k < n_steps and status == 0:
        stop = min(n_steps, k + CHUNK_STEPS)
        if stream is not None:  # the random signals of steps k..stop-1
            loop.held, loop.held_k0 = stream.rows(k, stop - 1), k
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
        if stream is not None:
            loop.held, loop.held_k0 = stream.rows(n_steps, n_steps), n_steps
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
        signals = {name: memory.rows[: memory.n, i].copy() for i, (name, _) in enumerate(columns)}
    units = dict(columns)
    return SimResult(exp.name, signals, units, state, t_end, diverged_at, out, exp.to_dict())
