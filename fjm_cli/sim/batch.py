"""Run many experiments through the batched loop (``fjm_cli.loops.batched``) when they share its
structure, and through ``simulate`` otherwise; the metrics are the same either way."""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np

from fjm_cli.controllers.chain import ModelNeuralChainCtl, NeuralChainCtl, PDChainCtl
from fjm_cli.controllers.exact import ExactCtl
from fjm_cli.controllers.model_neural import PREDICTION_ERROR, REFERENCE_INPUTS, ModelNeuralCtl
from fjm_cli.controllers.none import NoCtl
from fjm_cli.controllers.pd import PDCtl
from fjm_cli.core import metrics as mt
from fjm_cli.io.config import (
    ExactController,
    Experiment,
    ModelNeuralController,
    MultisineReference,
    NeuralController,
    NoController,
    PDController,
    PlantConfig,
    SineReference,
)
from fjm_cli.loops import batched as bl
from fjm_cli.loops import batched_chain as bc
from fjm_cli.loops.batched import (
    EXACT,
    MODEL_NEURAL,
    NEURAL,
    NONE,
    PD,
    BatchParams,
    batch_runs,
    compact,
    new_work,
)
from fjm_cli.loops.batched_chain import ChainBatchParams
from fjm_cli.plants.chain import LINK_FIELDS
from fjm_cli.sim import notice
from fjm_cli.sim.simulation import REASONS, build, build_chain, chain_metrics, simulate
from fjm_cli.sim.uncertainty import (
    HeldStream,
    disturbance_terms,
    has_held_signals,
    param_terms,
    per_joint,
    torque_terms,
)

# points per unit of work, a sweep's default. 64 lanes ran a 1000-point paper-CNN sweep 1.45x,
# PD 1.2x and model-neural 1.2x faster than 16 (docs/speed.md); an interrupted unit loses seconds
MAX_BATCH = 64
# the most points in one batched loop, whatever --batch says: memory stays bounded (a lane
# holds its noise and torques for COMPACT_EVERY steps, 197 kB), and wider was slower (256)
MAX_LANES = 128
# Steps between checks for diverged lanes: once half the lanes are done, the batch goes on
# with the others only (a diverged lane would otherwise compute to the end, unread)
COMPACT_EVERY = 4096
# The start of every array of a batch, in bytes: a 512-bit vector's width, and a cache line's.
# numpy starts an array on a 16-byte boundary, and a 512-bit load from it then straddles two
# cache lines; aligned, a 64-point paper-CNN batch ran 1.3x faster (docs/speed.md "Aligned
# lanes")
ALIGN = 64
# Lanes come in multiples of LANE_STEP (a batch of PAD_FROM or more points gets copies of its
# last point, whose results are dropped): each row of a lane array then starts aligned too. 50
# paper-CNN points took 131 ns a point and step unpadded, 109 on 56 lanes
LANE_STEP = 8
PAD_FROM = 16


# What the batched loop reads (``_params`` and ``batch_runs``), by path prefix. A point is batched
# only if every field it sets (every leaf that differs from the defaults of its kinds) is one
# of these; anything else, including fields added to the experiment file later, runs scalar.
BATCH_READS = (
    "name", "description", "reported", "plant.kind", "plant.links", "plant.link_inertia",
    "plant.motor_inertia", "plant.mass", "plant.com_distance", "plant.gravity",
    "plant.stiffness", "plant.initial_state", "reference", "controller.kind",
    "controller.gains", "controller.kp", "controller.kd", "controller.approximator",
    "controller.adaptation.gamma",
    "controller.adaptation.leakage", "controller.adaptation.eta",
    "controller.adaptation.alpha_init", "controller.adaptation.alpha_min",
    "controller.adaptation.floor_rate", "controller.adaptation.sigma",
    "controller.input_scales", "controller.filter_time", "controller.adaptive_inertia",
    "controller.adaptation.law", "controller.adaptation.bandwidth", "controller.adaptation.beta",
    "controller.adaptation.p0", "controller.network_inputs", "controller.coulomb_terms",
    "controller.coulomb_velocity", "controller.observer",
    "simulation.dt",
    "simulation.duration", "simulation.steady_state_from", "simulation.record_every",
    "simulation.divergence_bound", "simulation.error_bound", "uncertainty.parameters",
    "uncertainty.disturbances", "uncertainty.actuator", "uncertainty.noise",
    "uncertainty.links",
)  # fmt: skip
# ``uncertainty.actuator`` holds a rate limit too, which the batched loop does not apply:
# batch_key refuses it, and friction in ``uncertainty.links`` (a chain's per-link terms; the
# single link has none). Frozen weights (``controller.adaptation.frozen``) are not read: such a
# point runs scalar.


def _leaves(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_leaves(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: d}


def _defaults(exp: Experiment) -> dict[str, Any]:
    """The leaves of the experiment with the same kinds and nothing else set."""
    from fjm_cli.io.config import validate

    d = exp.to_dict()
    kinds = {  # a chain's plant section whole: its links have no defaults
        "plant": d["plant"] if d["plant"]["kind"] == "chain" else {"kind": d["plant"]["kind"]},
        "controller": {"kind": d["controller"]["kind"]},
    }
    # (not the reference's kind: the batched loop reads the whole section, and a multisine
    # has no default terms, so naming its kind alone would not validate)
    a = d["controller"].get("approximator")
    if isinstance(a, dict):
        kinds["controller"]["approximator"] = {"kind": a["kind"]}
    try:
        return _leaves(validate(kinds).to_dict())
    except ValueError:
        return {}


def _read_by_batch(path: str) -> bool:
    return any(path == p or path.startswith(p + ".") for p in BATCH_READS)


def batch_key(exp: Experiment) -> tuple | None:
    """What a batch must share, or None when the batched loop does not cover ``exp``: another
    plant or controller kind, or any field set that the batched loop does not read."""
    from fjm_cli.io import kinds

    c = exp.controller
    if exp.is_chain:
        return _chain_key(exp)
    if not (isinstance(exp.plant, PlantConfig) and kinds.get(c.kind).batched):
        return None
    assert isinstance(
        c, NeuralController | PDController | ModelNeuralController | ExactController | NoController
    )
    if not _set_leaves_read(exp):
        return None
    unc = exp.uncertainty
    r = exp.reference
    if not isinstance(r, SineReference | MultisineReference):
        return None  # the batched loop evaluates sines only
    if unc.actuator is not None and unc.actuator.max_rate is not None:
        return None  # the rate limiter holds a torque per step: scalar only
    terms = 1 if isinstance(r, SineReference) else len(r.terms)
    if isinstance(c, PDController | ExactController | NoController):
        size: tuple = (c.kind, 0)
    else:
        a = c.approximator
        size = ("rbf", a.nodes) if a.kind == "rbf" else ("chebyshev", a.order)
        if isinstance(c, ModelNeuralController):  # what sets the law's code and its states
            size = ("model-neural", *size, c.adaptation.law, c.network_inputs,
                    c.coulomb_terms if c.network_inputs == "reference" else 0,
                    c.observer is not None)  # fmt: skip
    s = exp.simulation
    varying = tuple(map(tuple, param_terms(unc.parameters)[:, :2].astype(int).tolist()))
    torques = tuple(map(tuple, torque_terms(exp)[:, :2].astype(int).tolist()))
    saturated = bool(unc.actuator and unc.actuator.max_torque)
    return (*size, s.dt, s.n_steps, terms, varying, torques, saturated, has_held_signals(exp))


def _set_leaves_read(exp: Experiment) -> bool:
    """Whether every field ``exp`` sets is one the batched loop reads (``BATCH_READS``)."""
    default = _defaults(exp)
    return all(
        _read_by_batch(path) or (path in default and default[path] == value)
        for path, value in _leaves(exp.to_dict()).items()
    )


def _term_kinds(terms: np.ndarray, joints: np.ndarray) -> tuple:
    """(target, kind, joint) of each row of ``param_terms`` or ``torque_terms``."""
    return tuple(zip(*terms[:, :2].astype(int).T.tolist(), joints.tolist(), strict=True))


def _chain_key(exp: Experiment) -> tuple | None:
    """``batch_key`` of a chain (``loops.batched_chain``): no control, the paper's controller
    or model-neural per joint or the PD, sine references, time-varying link parameters,
    deterministic and random torques, noise and a torque limit."""
    c = exp.controller
    laws = NeuralController | NoController | PDController | ModelNeuralController
    if not isinstance(c, laws) or not _set_leaves_read(exp):
        return None
    if isinstance(c, NeuralController | ModelNeuralController) and c.adaptation.frozen:
        return None
    unc = exp.uncertainty
    refs = exp.references()
    if not all(isinstance(r, SineReference | MultisineReference) for r in refs):
        return None
    if unc.actuator is not None and unc.actuator.max_rate is not None:
        return None
    if isinstance(c, NeuralController | ModelNeuralController):
        a = c.approximator
        size: tuple = (c.kind, a.kind, a.nodes if a.kind == "rbf" else a.order)
    else:
        size = (c.kind,)
    lus = unc.links or []
    if any(lu.friction is not None for lu in lus):
        return None
    terms = tuple(1 if isinstance(r, SineReference) else len(r.terms) for r in refs)
    # the kinds of the terms on each link, as simulation.build_chain lays them out
    varying = _term_kinds(*per_joint(
        exp, param_terms(unc.parameters, LINK_FIELDS),
        [param_terms(lu.parameters, LINK_FIELDS) for lu in lus],
    ))  # fmt: skip
    torques = _term_kinds(*per_joint(
        exp, disturbance_terms(unc.disturbances), [disturbance_terms(lu.disturbances) for lu in lus]
    ))  # fmt: skip
    s = exp.simulation
    return ("chain", exp.n_joints, *size, s.dt, s.n_steps, terms, varying, torques,
            has_held_signals(exp))  # fmt: skip


def _law_columns(gain, gamma, adapt) -> list[np.ndarray]:
    """The per-point fields k1..floor_rate that ``BatchParams`` and ``ChainBatchParams`` share,
    in their order: ``gain(name)`` a gain, ``gamma(i)`` Gamma_i, ``adapt(name)`` the rest of the
    paper law's adaptation (zeros for a law without it)."""
    return [*map(gain, ("k1", "k2", "k3", "k4")), gamma(1), gamma(2),
            *map(adapt, ("gamma3", "leakage", "eta", "alpha_min", "floor_rate"))]  # fmt: skip


def _params(exps: list[Experiment]) -> tuple[BatchParams, np.ndarray]:
    """The batch's parameters and its initial state Z0 (nz, B), from the scalar builder."""
    loops = [build(e, held=False) for e in exps]
    dt = exps[0].simulation.dt

    def col(f) -> np.ndarray:
        return np.ascontiguousarray([f(e, lp) for e, lp in zip(exps, loops, strict=True)])

    c0 = loops[0].ctrl
    mn = isinstance(c0, ModelNeuralCtl)
    law = {PDCtl: PD, ModelNeuralCtl: MODEL_NEURAL, ExactCtl: EXACT, NoCtl: NONE}.get(
        type(c0), NEURAL
    )  # the kinds batch_key admits
    netless = law in (PD, EXACT, NONE)

    def ctrl(f, laws=(NEURAL, MODEL_NEURAL)) -> np.ndarray:
        """A controller parameter per point, for the laws that have it (zeros for the rest)."""
        return col(lambda e, lp: f(lp.ctrl)) if law in laws else np.zeros(len(exps))

    def adapt(name: str) -> np.ndarray:  # the paper controller's adaptation (eq. 33, 39)
        return ctrl(lambda c: getattr(c.adapt, name), (NEURAL,))

    def gamma(i: int) -> np.ndarray:
        if mn:
            return ctrl(lambda c: c.gamma1 if i == 1 else c.gamma2)
        return adapt(f"gamma{i}")

    def gain(name: str) -> np.ndarray:
        return ctrl(lambda c: getattr(c.gains, name), (NEURAL, MODEL_NEURAL, EXACT))

    shared_ref = all(
        np.array_equal(lp.ref.terms, loops[0].ref.terms) and lp.ref.offset == loops[0].ref.offset
        for lp in loops
    )
    mn_rows = (  # (N_MN, B), zeros for the other laws
        _model_neural_rows([lp.ctrl for lp in loops]) if mn else np.zeros((bl.N_MN, len(exps)))
    )
    mn_ref = bool(mn and c0.inputs == REFERENCE_INPUTS)
    ref_rows = mn_rows[[bl.MN_S0, bl.MN_S0 + 1, bl.MN_V0, bl.MN_RATIO]]  # reference_basis's
    terms = np.stack([lp.ref.terms for lp in loops], axis=-1)  # (T, 3, B)
    rot = np.stack([ap_rot(lp.ref.terms, dt) for lp in loops], axis=-1)  # (T, 2, B)
    centers = (
        np.zeros((0, 4, len(exps)))
        if netless
        else np.stack([lp.ctrl.centers for lp in loops], axis=-1)
    )  # (nb, 4, B) or (0, 4, B)
    P = BatchParams(
        col(lambda e, lp: lp.model.plant.link_inertia),
        col(lambda e, lp: lp.model.plant.motor_inertia),
        col(lambda e, lp: lp.model.plant.mass),
        col(lambda e, lp: lp.model.plant.com_distance),
        col(lambda e, lp: lp.model.plant.gravity),
        col(lambda e, lp: lp.model.plant.stiffness),
        *_law_columns(gain, gamma, adapt),
        np.ascontiguousarray(terms[:, 0]),
        np.ascontiguousarray(terms[:, 1]),
        np.ascontiguousarray(terms[:, 2]),
        col(lambda e, lp: lp.ref.offset),
        np.ascontiguousarray(rot[:, 0]),
        np.ascontiguousarray(rot[:, 1]),
        col(lambda e, lp: e.simulation.steady_state_from),
        col(lambda e, lp: e.simulation.divergence_bound),
        col(lambda e, lp: _error_bound(e)),
        shared_ref,
        0 if netless else int(c0.net_kind),
        0 if netless else int(c0.order),
        0 if netless else int(c0.nb),
        np.ascontiguousarray(centers),
        ctrl(lambda c: c.width),
        np.ascontiguousarray(loops[0].param_terms[:, 0], dtype=np.int64),
        np.ascontiguousarray(loops[0].param_terms[:, 1], dtype=np.int64),
        np.ascontiguousarray(np.stack([lp.param_terms[:, 2:] for lp in loops], axis=-1)),
        np.ascontiguousarray(loops[0].torque_terms[:, 0], dtype=np.int64),
        np.ascontiguousarray(loops[0].torque_terms[:, 1], dtype=np.int64),
        np.ascontiguousarray(np.stack([lp.torque_terms[:, 2:] for lp in loops], axis=-1)),
        bool(np.isfinite(loops[0].model.max_torque)),
        col(lambda e, lp: float(lp.model.max_torque)),
        law,
        has_held_signals(exps[0]),
        ctrl(lambda c: c.kp, (PD,)),
        ctrl(lambda c: c.kd, (PD,)),
        mn_rows,
        bool(mn and c0.learning == PREDICTION_ERROR),
        mn_ref,
        bool(mn and c0.observer),
        int(c0.n_coulomb) if mn_ref else 0,
        mn_ref and shared_ref and bool(np.all(ref_rows == ref_rows[:, :1])),
    )
    Z0 = np.ascontiguousarray(np.stack([lp.z0 for lp in loops], axis=-1))
    return P, Z0


def _model_neural_rows(ctrls: list[ModelNeuralCtl]) -> np.ndarray:
    """BatchParams.mn: each point's ``ModelNeuralCtl`` constants, rows MN_B0..MN_RATIO."""
    rows = [
        [c.b0, c.c0, c.k0, c.J0, c.sigma, c.tf, 1.0 if c.adapt_J else 0.0, c.J_gain, c.J_min,
         c.J_max, *c.scales, c.lam, c.beta, c.p0, c.lo, c.v0, c.ratio]
        for c in ctrls
    ]  # fmt: skip
    out = np.ascontiguousarray(np.array(rows, dtype=np.float64).T)
    assert out.shape[0] == bl.N_MN
    return out


def ap_rot(terms: np.ndarray, dt: float) -> np.ndarray:
    """``reference.half_step_rotations``, the same numbers."""
    from fjm_cli.core.reference import half_step_rotations

    return half_step_rotations(terms, dt)


def _chain_params(exps: list[Experiment]) -> tuple[ChainBatchParams, np.ndarray]:
    """The chain batch's parameters and its initial state Z0 (nz, B), from the scalar
    builder (``simulation.build_chain``)."""
    loops = [build_chain(e, held=False) for e in exps]
    dt = exps[0].simulation.dt
    B = len(exps)

    def stack(f) -> np.ndarray:
        return np.ascontiguousarray(np.stack([np.asarray(f(e, lp)) for e, lp in
                                              zip(exps, loops, strict=True)], axis=-1))  # fmt: skip

    c0 = loops[0].ctrl
    neural = isinstance(c0, NeuralChainCtl)
    pd = isinstance(c0, PDChainCtl)
    mn = isinstance(c0, ModelNeuralChainCtl)
    law = NEURAL if neural else PD if pd else MODEL_NEURAL if mn else NONE

    def net(c: Any) -> Any:  # what holds the gains and the network: the law's NamedTuple
        return c.base if neural else c

    def ctl(f, laws=(NEURAL, MODEL_NEURAL)) -> np.ndarray:
        """A controller parameter per point, for the laws that have it (zeros for the rest)."""
        return stack(lambda e, lp: f(net(lp.ctrl))) if law in laws else np.zeros(B)

    def adapt(name: str) -> np.ndarray:  # the paper's law's
        return ctl(lambda c: getattr(c.adapt, name), (NEURAL,))

    def own(name: str, laws: tuple) -> np.ndarray:
        return ctl(lambda c: getattr(c, name), laws)

    def gamma(i: int) -> np.ndarray:
        return own(f"gamma{i}", (MODEL_NEURAL,)) if mn else adapt(f"gamma{i}")

    def gain(name: str) -> np.ndarray:
        return ctl(lambda c: getattr(c.gains, name))

    terms = stack(lambda e, lp: lp.ref_terms[:, :3])  # (m, 3, B): a, w, phase
    rot = stack(lambda e, lp: lp.model(dt).rot)  # (m, 2, B)
    shared_ref = all(
        np.array_equal(lp.ref_terms, loops[0].ref_terms)
        and np.array_equal(lp.ref_offset, loops[0].ref_offset)
        for lp in loops
    )
    nb = int(net(c0).nb) if neural or mn else 0
    for lp in loops if pd or mn else ():  # the nominal model is the plant's: the same numbers
        nominal = lp.ctrl if pd else lp.ctrl.work
        assert np.array_equal(nominal.mu, lp.scratch.work.mu)
        assert np.array_equal(nominal.beta, lp.scratch.work.beta)
    same_links = all(np.array_equal(lp.plant.links, loops[0].plant.links)
                     and lp.plant.gravity == loops[0].plant.gravity for lp in loops)  # fmt: skip
    n = exps[0].n_joints

    def mn_rows(name: str, rows: int) -> np.ndarray:  # MODEL_NEURAL's arrays
        return stack(lambda e, lp: getattr(lp.ctrl, name)) if mn else np.zeros((rows, B))

    P = ChainBatchParams(
        stack(lambda e, lp: lp.plant.links),
        stack(lambda e, lp: lp.plant.gravity),
        stack(lambda e, lp: lp.scratch.work.mu),
        stack(lambda e, lp: lp.scratch.work.beta),
        *_law_columns(gain, gamma, adapt),
        law,
        own("kp", (PD,)),
        own("kd", (PD,)),
        pd and shared_ref and same_links,
        int(net(c0).net_kind) if nb else 0,
        int(net(c0).order) if nb else 0,
        nb,
        stack(lambda e, lp: net(lp.ctrl).centers) if nb else np.zeros((0, 4, B)),
        ctl(lambda c: c.width),
        np.ascontiguousarray(terms[:, 0]),
        np.ascontiguousarray(terms[:, 1]),
        np.ascontiguousarray(terms[:, 2]),
        np.ascontiguousarray(rot[:, 0]),
        np.ascontiguousarray(rot[:, 1]),
        np.ascontiguousarray(loops[0].ref_start, dtype=np.int64),
        stack(lambda e, lp: lp.ref_offset),
        shared_ref,
        np.ascontiguousarray(loops[0].torque_joint, dtype=np.int64),
        np.ascontiguousarray(loops[0].torque_terms[:, 0], dtype=np.int64),
        np.ascontiguousarray(loops[0].torque_terms[:, 1], dtype=np.int64),
        stack(lambda e, lp: lp.torque_terms[:, 2:]),
        mn_rows("D0", n),
        mn_rows("gb", n),
        mn_rows("scales", 4),
        own("sigma", (MODEL_NEURAL,)),
        own("tf", (MODEL_NEURAL,)),
        ctl(lambda c: 1.0 if c.adapt_J else 0.0, (MODEL_NEURAL,)),
        own("J_gain", (MODEL_NEURAL,)),
        own("J_min", (MODEL_NEURAL,)),
        own("J_max", (MODEL_NEURAL,)),
        np.ascontiguousarray(loops[0].param_terms[:, 0], dtype=np.int64),
        np.ascontiguousarray(loops[0].param_link, dtype=np.int64),
        np.ascontiguousarray(loops[0].param_terms[:, 1], dtype=np.int64),
        stack(lambda e, lp: lp.param_terms[:, 2:]),
        has_held_signals(exps[0]),
        stack(lambda e, lp: lp.max_torque),
        stack(lambda e, lp: e.simulation.steady_state_from),
        stack(lambda e, lp: e.simulation.divergence_bound),
        stack(lambda e, lp: _error_bound(e)),
    )  # fmt: skip
    return P, stack(lambda e, lp: lp.z0)


def _error_bound(e: Experiment) -> float:
    return np.inf if e.simulation.error_bound is None else e.simulation.error_bound


def padded(lanes: np.ndarray) -> np.ndarray:
    """``lanes`` (ascending) and, from PAD_FROM lanes, copies of its last up to a multiple of
    LANE_STEP: a copy computes what its original does, bit for bit, so its results are the
    original's and the lanes' arithmetic does not change."""
    n = lanes.size
    if n < PAD_FROM or n % LANE_STEP == 0:
        return lanes
    return np.concatenate([lanes, np.full(-n % LANE_STEP, lanes[-1])])


def aligned(a: np.ndarray) -> np.ndarray:
    """``a`` (C-contiguous) whose first element is at a multiple of ALIGN bytes: ``a`` itself,
    or a copy. The numbers are the same; only their addresses move."""
    if a.flags.c_contiguous and a.ctypes.data % ALIGN == 0:
        return a
    buf = np.empty(a.nbytes + ALIGN, dtype=np.uint8)
    start = -buf.ctypes.data % ALIGN
    out = buf[start : start + a.nbytes].view(a.dtype).reshape(a.shape)
    out[...] = a
    return out


def aligned_fields(t: Any) -> Any:
    """The NamedTuple ``t`` (a batch's parameters or work) with its arrays ``aligned``."""
    return type(t)(*(aligned(f) if isinstance(f, np.ndarray) else f for f in t))


def run_batch(exps: list[Experiment]) -> list[dict[str, Any]]:
    """The metrics (metrics.json content) of experiments sharing one ``batch_key``."""
    s = exps[0].simulation
    n_points = len(exps)
    lanes = padded(np.arange(n_points))  # the point of each lane
    B = lanes.size
    chain = exps[0].is_chain
    lane_exps = [exps[i] for i in lanes]
    P, Z = _chain_params(lane_exps) if chain else _params(lane_exps)
    P, Z = aligned_fields(P), aligned(Z)
    held = P.held
    rows = min(s.n_steps, COMPACT_EVERY) + 1 if held else 0  # of W.H: a chunk and the final row
    if chain:
        n, nz, nb = exps[0].n_joints, Z.shape[0], P.nb

        def work(P: Any) -> Any:
            return bc.new_chain_work(n, nz, nb, P, rows)

        W, run, shared, finish = work(P), bc.chain_batch_runs[P.law], bc.SHARED, chain_metrics
    else:
        W = new_work(Z.shape[0], P.nb, B, rows)
        run, shared, work, finish = batch_runs[P.law], bl.SHARED, None, mt.finalize
    W = aligned_fields(W)
    # each point's own random signals, drawn chunk by chunk as its scalar run draws them
    streams = [HeldStream(e) for e in exps] if held else []
    out: list[dict[str, Any] | None] = [None] * n_points
    k = 0
    while k < s.n_steps:
        stop = min(s.n_steps, k + COMPACT_EVERY)
        last = stop if stop < s.n_steps else stop + 1  # (+ the final sample's row)
        drawn = -1  # a point's copies are next to it: its rows are drawn once
        for b, point in enumerate(lanes if held else ()):
            if point != drawn:
                rows_k, drawn = streams[point].rows(k, last - 1), point
            W.H[: last - k, :, b] = rows_k
        live = run(Z, k, stop, s.n_steps, s.dt, P, W)
        if k == 0:  # compiled now (or loaded): no notice needs to say it again
            with contextlib.suppress(OSError):
                notice.batch_marker(notice.batch_name(exps[0])).touch()
        k = stop
        if k < s.n_steps and 0 < live <= lanes.size // 2:  # drop the diverged lanes
            done = np.flatnonzero(W.active == 0)
            for b in done:
                out[lanes[b]] = _metrics(W, b, s, finish)
            keep = padded(np.flatnonzero(W.active != 0))
            Z, P, W = compact(Z, P, W, keep, shared, work)
            Z, P, W = aligned(Z), aligned_fields(P), aligned_fields(W)
            lanes = lanes[keep]
        if live == 0:
            break
    for b, point in enumerate(lanes):
        out[point] = _metrics(W, b, s, finish)
    return out  # type: ignore[return-value]


def _metrics(W: Any, b: int, s: Any, finish: Any = mt.finalize) -> dict[str, Any]:
    """The metrics.json content of lane b (``simulation.simulate``'s, the same keys);
    ``finish``: the accumulator's metrics (``metrics.finalize``, or ``chain_metrics`` of one
    accumulator per joint)."""
    if W.status[b] in REASONS:
        t_end = round(int(W.steps[b]) * s.dt, 12)
        m = {"status": "diverged", "t_end": t_end, "diverged_at": t_end,
             "reason": REASONS[int(W.status[b])]}  # fmt: skip
        m.update(dict.fromkeys(mt.METRIC_KEYS))
        return m
    m = {"status": "ok", "t_end": round(s.n_steps * s.dt, 12), "diverged_at": None,
         "reason": None}  # fmt: skip
    m.update(finish(W.acc[..., b].copy()))
    return m


def run_many(exps: list[Experiment], max_batch: int = MAX_LANES) -> list[dict[str, Any]]:
    """The metrics of every experiment, in order: batched where their keys agree (and there are
    at least two), scalar otherwise."""
    out: list[dict[str, Any] | None] = [None] * len(exps)
    groups: dict[tuple, list[int]] = {}
    for i, e in enumerate(exps):
        key = batch_key(e)
        if key is None:
            out[i] = simulate(e, record=False).metrics
        else:
            groups.setdefault(key, []).append(i)
    for idx in groups.values():
        for start in range(0, len(idx), max_batch):
            part = idx[start : start + max_batch]
            if len(part) == 1:
                out[part[0]] = simulate(exps[part[0]], record=False).metrics
                continue
            for i, m in zip(part, run_batch([exps[i] for i in part]), strict=True):
                out[i] = m
    return out  # type: ignore[return-value]
