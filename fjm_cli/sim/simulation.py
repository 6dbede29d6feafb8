"""Python API: ``simulate(experiment) -> SimResult``. Converts the validated experiment into the
core's plain tuples and arrays, runs the compiled loop in chunks (for progress) and collects the
result."""

from __future__ import annotations

import types
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numpy as np

from fjm_cli import controllers as ctl
from fjm_cli.controllers import chain as cc
from fjm_cli.controllers import model_neural as mn
from fjm_cli.controllers.backstepping import Adaptation, Gains
from fjm_cli.core import approximators as ap
from fjm_cli.core import metrics as mt
from fjm_cli.core import reference as rf
from fjm_cli.io.config import (
    ChebyshevConfig,
    ExactController,
    Experiment,
    ExperimentError,
    ModelNeuralController,
    NeuralController,
    NoController,
    PDController,
    PluginController,
    PointToPointReference,
    RBFConfig,
    SineReference,
    TrajectoryReference,
    load_experiment,
    validate,
)
from fjm_cli.io.result import SimResult
from fjm_cli.loops.chain import ChainSystem
from fjm_cli.loops.rk4 import DIVERGED, ERROR_BOUND
from fjm_cli.loops.single_link import LoopModel, LoopSystem, signals_of
from fjm_cli.plants import chain
from fjm_cli.plants.single_link import PlantParams
from fjm_cli.sim import uncertainty as unc

REASONS = {DIVERGED: "state bound", ERROR_BOUND: "error bound"}  # a diverged run's reason

ProgressFn = Callable[[int, int], None]  # (steps done, steps total)
CHUNK_STEPS = 25_000


def as_experiment(
    experiment: Experiment | dict[str, Any] | str | Path,
    sets: list[str] | None = None,
    overlays: list[str | Path] | None = None,
) -> Experiment:
    """An Experiment from a file, a shipped name (``paper/cnn``), a dict or an Experiment,
    with ``--overlay`` files and ``--set`` overrides applied as the CLI applies them."""
    from fjm_cli.io.config import apply_overrides, deep_merge, read_raw

    if isinstance(experiment, str | Path):
        return load_experiment(experiment, sets or [], overlays)
    if not (sets or overlays):
        return experiment if isinstance(experiment, Experiment) else validate(experiment)
    data = experiment.to_dict() if isinstance(experiment, Experiment) else dict(experiment)
    for ov in overlays or []:
        data = deep_merge(data, read_raw(ov, "overlay"))
    return validate(apply_overrides(data, sets or [], "<experiment>"))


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


def neural_part_of(c: NeuralController, plant: PlantParams) -> tuple[ctl.NeuralCtl, np.ndarray]:
    """The registry's builder of the paper's controller (it does not use the plant)."""
    return neural_part(c)


def neural_part(c: NeuralController) -> tuple[ctl.NeuralCtl, np.ndarray]:
    """The paper's controller (one joint) and its initial state."""
    net = _network(c.approximator)
    nb = ap.n_basis(net)
    ad = c.adaptation
    floor = 1.0 / ad.eta if ad.floor_rate is None else ad.floor_rate
    g1, g2, g3 = ad.gamma
    adapt = Adaptation(g1, g2, g3, ad.leakage, ad.eta, ad.alpha_min, floor)
    ctrl = ctl.NeuralCtl(
        gains=_gains(c.gains), adapt=adapt, net_kind=net.kind, order=net.order,
        width=net.width, nb=nb, centers=net.centers, phi=np.zeros(nb),
        dphi=np.zeros((nb, ap.N_INPUTS)), frozen=ad.frozen,
    )  # fmt: skip
    z0 = np.zeros(3 * nb + 1)
    z0[-1] = ad.alpha_init
    return ctrl, z0


def model_neural_part(c: ModelNeuralController, plant: PlantParams):
    """The model-neural controller (one joint) and its initial state: W = 0, the filters
    at 0, J_hat(0), and with the prediction-error law P(0) = p0 I (``mn.attach`` starts the
    filters of x at x(0) and gives the controller the drive's limit)."""
    net = _network(c.approximator)
    reference = c.network_inputs == "reference"
    nb = ap.n_reference_basis(net, c.coulomb_terms) if reference else ap.n_basis(net)
    D, J, k = plant.link_inertia, plant.motor_inertia, plant.stiffness
    mgl = plant.mass * plant.gravity * plant.com_distance
    ai = c.adaptive_inertia
    ad = c.adaptation
    g1, g2 = ad.gamma
    pe = ad.law == "prediction-error"
    o_pe = 4 + 2 * nb + 4 if pe else 0
    o_dob = 4 + 2 * nb + 4 + (4 + nb + 2 * nb * nb if pe else 0) if c.observer else 0
    ctrl = ctl.ModelNeuralCtl(
        gains=_gains(c.gains), b0=k / D, c0=mgl / D, k0=k, J0=J, net_kind=net.kind,
        order=net.order, width=net.width, nb=nb, centers=net.centers,
        scales=np.asarray(c.input_scales, dtype=np.float64), gamma1=g1, gamma2=g2,
        sigma=ad.sigma, tf=c.filter_time, adapt_J=ai is not None,
        J_gain=ai.gain if ai else 0.0, J_min=ai.lower if ai else 0.0,
        J_max=ai.upper if ai else 0.0, u=np.zeros(ap.N_INPUTS), phi=np.zeros(nb),
        learning=mn.PREDICTION_ERROR if pe else mn.TRACKING, frozen=ad.frozen,
        inputs=mn.REFERENCE_INPUTS if reference else mn.STATE_INPUTS,
        n_coulomb=c.coulomb_terms, v0=c.coulomb_velocity, ratio=2.5, lam=ad.bandwidth,
        beta=ad.beta, p0=ad.p0, o_pe=o_pe, observer=c.observer is not None,
        lo=c.observer.bandwidth if c.observer else 0.0, o_dob=o_dob, max_torque=np.inf,
        g=np.zeros(nb), row=np.zeros(nb),
    )  # fmt: skip
    z0 = np.zeros(mn.model_neural_state_size(ctrl))
    z0[2 * nb + 3] = (ai.initial or 2.0 * J) if ai else J
    if pe:
        for i in range(2):
            start = o_pe - 4 + 4 + nb + i * nb * nb
            z0[start : start + nb * nb] = (ad.p0 * np.eye(nb)).ravel()
    return ctrl, z0


def exact_part(c: ExactController, plant: PlantParams):
    return ctl.ExactCtl(_gains(c.gains), plant), np.zeros(0)


def pd_part(c: PDController, plant: PlantParams):
    return ctl.PDCtl(c.kp, c.kd, plant), np.zeros(0)


def plugin_part(c: PluginController, plant: PlantParams):
    from fjm_cli.controllers import plugin

    return plugin.load(c.module).build(c.params, plant)


def none_part(c: NoController, plant: PlantParams):
    return ctl.NoCtl(), np.zeros(0)


def build_controller(exp: Experiment, plant: PlantParams) -> tuple[NamedTuple, np.ndarray]:
    """The controller part of an experiment (``fjm_cli.controllers``) and its initial state,
    from the kind's builder in the registry (``fjm_cli.io.kinds``); never tau = 0 by default."""
    from fjm_cli.io import kinds

    return kinds.get(exp.controller.kind).build(exp.controller, plant)


def _reference(r: Any) -> rf.Reference:
    """The compiled form of a reference section (``fjm_cli.core.reference``)."""
    from fjm_cli.io import trajectory as tj

    if isinstance(r, SineReference):
        return rf.sine(r.amplitude, r.frequency, r.phase, r.offset)
    if isinstance(r, PointToPointReference):
        return rf.piecewise(
            tj.move_rows(r.start, r.target, r.move_time, r.dwell, r.start_time, r.repeat)
        )
    if isinstance(r, TrajectoryReference):
        t, q, _ = tj.read_samples(r.file, r.column)
        return rf.piecewise(tj.spline_rows(t, q, r.smoothing))
    terms = r.terms
    return rf.multisine(
        [t.amplitude for t in terms], [t.frequency for t in terms], [t.phase for t in terms],
        r.offset,
    )  # fmt: skip


def _per_joint_limit(value: float | list[float] | None, n: int) -> np.ndarray:
    if value is None:
        return np.full(n, np.inf)
    return np.asarray(value if isinstance(value, list) else [value] * n, dtype=np.float64)


def neural_chain_part(c: NeuralController, exp: Experiment, plant: chain.ChainParams):
    base, z0 = neural_part(c)
    n = exp.n_joints
    return cc.NeuralChainCtl(base=base, n=n, xj=np.zeros(ap.N_INPUTS)), np.tile(z0, n)


def pd_chain_part(c: PDController, exp: Experiment, plant: chain.ChainParams):
    n, links = exp.n_joints, plant.links
    mu, beta = np.zeros((n, n)), np.zeros(n)
    chain.coefficients(links, mu, beta)
    ctrl = cc.PDChainCtl(
        kp=c.kp, kd=c.kd, n=n, links=links, gravity=plant.gravity, mu=mu, beta=beta,
        jets=np.zeros((4, n, 3)), out=np.zeros((n, 3)), tau=np.zeros(n),
    )  # fmt: skip
    return ctrl, np.zeros(0)


def model_neural_chain_part(c: ModelNeuralController, exp: Experiment, plant: chain.ChainParams):
    single = {
        "controller.adaptation.law": c.adaptation.law != "tracking",
        "controller.network_inputs": c.network_inputs != "state",
        "controller.observer": c.observer is not None,
    }
    for path, used in single.items():
        if used:
            raise ExperimentError(f"{path}: runs on the single link only, not on a chain")
    n, links = exp.n_joints, plant.links
    net = _network(c.approximator)
    nb = ap.n_basis(net)
    M0, _, _ = chain.matrices(plant, np.zeros(n), np.zeros(n))
    mu, beta = np.zeros((n, n)), np.zeros(n)
    chain.coefficients(links, mu, beta)
    work = chain.new_work(n)
    work.links[:] = links
    chain.coefficients(links, work.mu, work.beta)
    ai = c.adaptive_inertia
    g1, g2 = c.adaptation.gamma
    ctrl = cc.ModelNeuralChainCtl(
        gains=_gains(c.gains), n=n, nominal=plant, work=work,
        D0=np.ascontiguousarray(np.diag(M0)), gb=plant.gravity * beta, net_kind=net.kind,
        order=net.order, width=net.width, nb=nb, centers=net.centers,
        scales=np.asarray(c.input_scales, dtype=np.float64), gamma1=g1, gamma2=g2,
        sigma=c.adaptation.sigma, tf=c.filter_time, adapt_J=ai is not None,
        J_gain=ai.gain if ai else 0.0, J_min=ai.lower if ai else 0.0,
        J_max=ai.upper if ai else 0.0, u=np.zeros(ap.N_INPUTS), phi=np.zeros((n, nb)),
        zero=np.zeros(n), a0=np.zeros(4 * n), law=cc.JointLaw.zeros(n),
        frozen=c.adaptation.frozen,
    )  # fmt: skip
    z0 = np.zeros((n, 2 * nb + 4))
    J = links[chain.MOTOR_INERTIA]
    z0[:, -1] = [(ai.initial or 2.0 * Ji) if ai else Ji for Ji in J]
    return ctrl, z0.ravel()


def none_chain_part(c: NoController, exp: Experiment, plant: chain.ChainParams):
    return cc.NoChainCtl(exp.n_joints), np.zeros(0)


def build_chain_controller(
    exp: Experiment, plant: chain.ChainParams
) -> tuple[NamedTuple, np.ndarray]:
    """The chain's controller part (``fjm_cli.controllers.chain``) and its initial state,
    from the kind's chain builder in the registry."""
    from fjm_cli.io import kinds

    kind = kinds.get(exp.controller.kind)
    if kind.build_chain is None:
        raise ExperimentError(f"controller.kind {kind.name!r} does not run on a chain")
    return kind.build_chain(exp.controller, exp, plant)


def build_chain(exp: Experiment, held: bool = True) -> ChainSystem:
    """The chain's closed loop (``fjm_cli.loops.chain``), z(0) = [joints' x(0), controller]."""
    p = exp.plant
    n = exp.n_joints
    links = np.array([[getattr(lk, f) for lk in p.links] for f in chain.LINK_FIELDS])
    plant = chain.chain_params(links, p.gravity)
    refs = [_reference(r) for r in exp.references()]
    start = np.cumsum([0] + [r.terms.shape[0] for r in refs]).astype(np.int64)
    width = max(r.terms.shape[1] for r in refs)  # zero-padded: a padded power adds 0 exactly
    terms = np.zeros((int(start[-1]), width))
    for i, r in enumerate(refs):
        terms[start[i] : start[i + 1], : r.terms.shape[1]] = r.terms
    ctrl, zc = build_chain_controller(exp, plant)
    u = exp.uncertainty
    lus = u.links or []
    params, param_link = unc.per_joint(
        exp,
        unc.param_terms(u.parameters, chain.LINK_FIELDS),
        [unc.param_terms(lu.parameters, chain.LINK_FIELDS) for lu in lus],
    )
    torques, torque_joint = unc.per_joint(
        exp,
        unc.disturbance_terms(u.disturbances),
        [unc.disturbance_terms(lu.disturbances) for lu in lus],
    )
    act = u.actuator
    z0 = np.concatenate([np.asarray(lk.initial_state, dtype=np.float64) for lk in p.links] + [zc])
    return ChainSystem(
        plant,
        ctrl,
        terms,
        start,
        np.array([r.offset for r in refs], dtype=np.float64),
        _per_joint_limit(act.max_torque if act else None, n),
        _per_joint_limit(act.max_rate if act else None, n),
        z0,
        params,
        param_link,
        torques,
        torque_joint,
        unc.held_signals(exp) if held else np.zeros((0, 6 * n)),
        friction=unc.friction_terms(exp),
        ref_kind=np.array([r.kind for r in refs], dtype=np.int64),
    )


def build(exp: Experiment, held: bool = True) -> LoopSystem | ChainSystem:
    """The core closed loop of an experiment, with z(0) = [plant x(0), controller states].
    With ``held=False`` the per-step random signals are left for ``simulate`` to stream."""
    if exp.is_chain:
        return build_chain(exp, held)
    p = exp.plant
    plant = PlantParams(
        p.link_inertia, p.motor_inertia, p.mass, p.com_distance, p.gravity, p.stiffness
    )
    ref = _reference(exp.reference)
    ctrl, zc = build_controller(exp, plant)
    act = exp.uncertainty.actuator
    max_torque = act.max_torque if act and act.max_torque else np.inf
    max_rate = act.max_rate if act and act.max_rate else np.inf
    model = LoopModel(
        plant=plant, ref_kind=ref.kind, ref_offset=ref.offset, max_torque=max_torque,
        max_rate=max_rate, ref_terms=ref.terms,
        rot=rf.stage_data(ref, exp.simulation.dt),
    )  # fmt: skip
    x0 = np.asarray(p.initial_state, dtype=np.float64)
    z0 = np.concatenate([x0, zc])
    if isinstance(ctrl, ctl.ModelNeuralCtl):
        ctrl = mn.attach(ctrl, x0, z0, max_torque)
    return LoopSystem(
        model,
        ctrl,
        ref,
        z0,
        unc.param_terms(exp.uncertainty.parameters),
        unc.torque_terms(exp),
        unc.held_signals(exp) if held else np.zeros((0, 6)),
        friction=unc.friction_terms(exp),
    )


def split_columns(
    rows: np.ndarray, columns: tuple[tuple[str, str], ...], joints: int | None
) -> dict[str, np.ndarray]:
    """The signals of record-buffer rows: 1-D arrays, or (rows, joints) for a chain."""
    if joints is None:
        return {name: rows[:, i].copy() for i, (name, _) in enumerate(columns)}
    out = {"time": rows[:, 0].copy()}
    for s, (name, _) in enumerate(columns[1:]):
        out[name] = rows[:, 1 + s * joints : 1 + (s + 1) * joints].copy()
    return out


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
    from fjm_cli.loops.chain import N_CHAIN_SIGNALS
    from fjm_cli.loops.single_link import N_COMMON

    most = max(len(s) for s in (ctl.NEURAL_SIGNALS, mn.MODEL_NEURAL_SIGNALS + mn.LEARNING_SIGNALS))
    if isinstance(exp.controller, PluginController):
        from fjm_cli.controllers import plugin

        most = max(most, len(plugin.load(exp.controller.module).signals))
    if exp.is_chain:
        return 1 + exp.n_joints * (N_CHAIN_SIGNALS + most)
    return N_COMMON + most


def columns_of(loop: LoopSystem | ChainSystem) -> tuple[tuple[str, str], ...]:
    """(name, unit) of every recorded signal, time first; in the record buffer each signal
    after time has one column per joint (``joints_of``), joint after joint."""
    if isinstance(loop, ChainSystem):
        return (("time", "s"), *loop.signals)
    return signals_of(loop.ctrl)


def joints_of(loop: LoopSystem | ChainSystem) -> int | None:
    """The chain's number of joints, or None for the single link (1-D signals)."""
    return loop.n_joints if isinstance(loop, ChainSystem) else None


def chain_metrics(acc: np.ndarray) -> dict[str, Any]:
    """Per-joint metrics: each scalar the worst joint (max over joints), and ``per_joint``."""
    per = [mt.finalize(a) for a in acc]
    out = _worst(per)
    out["per_joint"] = {key: [p[key] for p in per] for key in per[0]}
    return out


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


def _step_meters(
    exp: Experiment, columns: tuple[tuple[str, str], ...], joints: int | None
) -> dict[int, Any]:
    """A step meter (``io.trajectory.StepMeter``) per joint with a point-to-point reference,
    keyed by the record column of that joint's q_l."""
    from fjm_cli.io import trajectory as tj

    iq = [name for name, _ in columns].index("q_l")
    out = {}
    for i, r in enumerate(exp.references()):
        if isinstance(r, PointToPointReference):
            col = iq if joints is None else 1 + (iq - 1) * joints + i
            out[col] = tj.StepMeter(
                tj.moves(r.start, r.target, r.move_time, r.dwell, r.start_time, r.repeat)
            )
    return out


def _worst(per: list[dict[str, Any]]) -> dict[str, Any]:
    """Each key's largest value over ``per`` (None if any is None)."""
    out: dict[str, Any] = {}
    for key in per[0]:
        vals = [p[key] for p in per]
        out[key] = None if any(v is None for v in vals) else max(vals)
    return out


def _step_metrics(meters: list[Any], joints: int | None) -> dict[str, Any]:
    """The step metrics of the one meter, or on a chain those of the worst joint with moves."""
    per = [m.metrics() for m in meters]
    return per[0] if joints is None else _worst(per)


def simulate(
    experiment: Experiment | dict[str, Any] | str | Path,
    progress: ProgressFn | None = None,
    record: bool = True,
    sink: RowSink | None = None,
    *,
    sets: list[str] | None = None,
    overlays: list[str | Path] | None = None,
) -> SimResult:
    """Run one closed loop (fixed-step RK4, compiled) and return its result. ``sets`` and
    ``overlays`` are the CLI's ``--set PATH=VALUE`` and ``--overlay FILE``:
    ``simulate("paper/cnn", sets=["controller.gains.k1=2.0"])``.

    With ``record=False`` only the first and last samples are kept (sweeps): the metrics, which
    are accumulated over every step, are the same. With a ``sink`` the recorded rows go to it
    chunk by chunk (memory bounded whatever the duration) and the result holds no signals.
    """
    exp = as_experiment(experiment, sets, overlays)
    check_memory(exp, trace_in_memory=sink is None and record)
    loop = build(exp, held=False)
    stream = unc.HeldStream(exp) if unc.has_held_signals(exp) else None
    z = loop.z0.copy()
    s = exp.simulation
    n_steps = s.n_steps
    every = s.record_every if record else n_steps
    columns = columns_of(loop)
    joints = joints_of(loop)
    width = 1 + (len(columns) - 1) * (joints or 1)
    memory = _ArraySink(n_steps // every + 1, width) if sink is None else None
    out_rows: RowSink = memory if memory is not None else sink  # type: ignore[assignment]
    if sink is not None and hasattr(sink, "start"):
        sink.start(columns, joints)
    buf = np.full((min(n_steps, CHUNK_STEPS) // every + 2, width), np.nan)
    acc = loop.new_accumulator() if joints else mt.new_accumulator()
    meters = _step_meters(exp, columns, joints) if record else {}
    if meters:

        def tap(rows: np.ndarray) -> None:
            for col, meter in meters.items():
                meter.feed(rows[:, 0], rows[:, col])
            out_rows_.append(rows)

        out_rows_ = out_rows
        out_rows = types.SimpleNamespace(append=tap)  # type: ignore[assignment]
    status, k, row0 = 0, 0, 0
    error_bound = np.inf if s.error_bound is None else s.error_bound
    from contextlib import nullcontext

    from fjm_cli.sim.notice import compiling

    while k < n_steps and status == 0:
        stop = min(n_steps, k + CHUNK_STEPS)
        if stream is not None:  # the random signals of steps k..stop-1
            loop.held, loop.held_k0 = stream.rows(k, stop - 1), k
        with compiling(exp) if k == 0 else nullcontext():
            status, k = loop.run(
                z, k, stop, s.dt, every, s.steady_state_from, s.divergence_bound, buf, acc,
                row0=row0, error_bound=error_bound,
            )  # fmt: skip
        rows_end = (k - 1) // every + 1  # rows of the steps observed so far
        out_rows.append(buf[: rows_end - row0])
        row0 = rows_end
        if progress is not None:
            progress(k, n_steps)
    if status == 0:
        if stream is not None:
            loop.held, loop.held_k0 = stream.rows(n_steps, n_steps), n_steps
        loop.observe(n_steps, n_steps * s.dt, s.dt, z, every, s.steady_state_from, buf, acc, row0)
        if n_steps % every == 0:
            out_rows.append(buf[:1])
        k = n_steps
        status = ERROR_BOUND if mt.error_beyond(acc, error_bound) else 0
    t_end = round(k * s.dt, 12)
    if status in (DIVERGED, ERROR_BOUND):
        metrics: dict[str, Any] = dict.fromkeys(mt.METRIC_KEYS)
        state = "diverged"
        diverged_at: float | None = t_end
    else:
        metrics = chain_metrics(acc) if joints else mt.finalize(acc)
        if meters:
            metrics.update(_step_metrics(list(meters.values()), joints))
        state = "ok"
        diverged_at = None
    out = {"status": state, "t_end": t_end, "diverged_at": diverged_at,
           "reason": REASONS.get(status), **metrics}  # fmt: skip
    signals: dict[str, np.ndarray] = {}
    if memory is not None:
        signals = split_columns(memory.rows[: memory.n], columns, joints)
    units = dict(columns)
    return SimResult(exp.name, signals, units, state, t_end, diverged_at, out, exp.to_dict())
