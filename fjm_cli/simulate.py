"""Python API: ``simulate(experiment) -> SimResult``. Converts the validated experiment into the
core's plain tuples and arrays, runs the compiled loop in chunks (for progress) and collects the
result."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from fjm_cli import approximators as ap
from fjm_cli import metrics as mt
from fjm_cli import reference as rf
from fjm_cli import uncertainty as unc
from fjm_cli.closed_loop import DIVERGED, N_SIGNALS, SIGNALS, LoopModel, LoopSystem, state_size
from fjm_cli.config import Experiment, RBFConfig, SineReference, load_experiment, validate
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


def simulate(
    experiment: Experiment | dict[str, Any] | str | Path,
    progress: ProgressFn | None = None,
    record: bool = True,
) -> SimResult:
    """Run one closed loop (fixed-step RK4, compiled) and return its result.

    With ``record=False`` only the first and last samples are kept (sweeps): the metrics, which
    are accumulated over every step, are the same.
    """
    exp = as_experiment(experiment)
    loop = build(exp)
    z = loop.z0.copy()
    s = exp.simulation
    n_steps = s.n_steps
    every = s.record_every if record else n_steps
    rec = np.full((n_steps // every + 1, N_SIGNALS), np.nan)
    acc = mt.new_accumulator()
    status, k = 0, 0
    while k < n_steps and status == 0:
        stop = min(n_steps, k + CHUNK_STEPS)
        status, k = loop.run(
            z, k, stop, s.dt, every, s.steady_state_from, s.divergence_bound, rec, acc
        )
        if progress is not None:
            progress(k, n_steps)
    if status == DIVERGED:
        n_rec = (k - 1) // every + 1  # rows observed before the state blew up
        t_end = round(k * s.dt, 12)
        metrics: dict[str, Any] = dict.fromkeys(mt.METRIC_KEYS)
        state = "diverged"
        diverged_at: float | None = t_end
    else:
        loop.observe(n_steps, n_steps * s.dt, s.dt, z, every, s.steady_state_from, rec, acc)
        n_rec = n_steps // every + 1
        t_end = round(n_steps * s.dt, 12)
        metrics = mt.finalize(acc)
        state = "ok"
        diverged_at = None
    out = {"status": state, "t_end": t_end, "diverged_at": diverged_at, **metrics}
    signals = {name: rec[:n_rec, i].copy() for i, (name, _) in enumerate(SIGNALS)}
    units = dict(SIGNALS)
    return SimResult(exp.name, signals, units, state, t_end, diverged_at, out, exp.to_dict())
