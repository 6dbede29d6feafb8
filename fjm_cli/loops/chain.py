"""The n-link chain's parts of the one RK4 loop (``fjm_cli.loops.rk4``).

The loop, its tableau, stage reference, divergence test and record countdown are shared with
the single link; here every per-joint quantity is an array over the joints:
z = [joint 0 (q, q', theta, theta'), ..., joint n-1, the controller's states]. The
controller is a part of ``fjm_cli.controllers.chain`` chosen at compile time by its type.
The single link keeps its own parts (scalars, not arrays of one), so that its results stay
what they were to the last bit; ``tests/test_chain.py`` checks that a chain of one link gives
them to 1e-12.

What the controller does not know (``fjm_cli.plants.uncertainty``) acts per link and per joint:
parameter terms with the link they act on, torque terms with their joint, per-step noise on
the 4n states and random torques on the 2n torque channels.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from fjm_cli.controllers import chain as cc
from fjm_cli.controllers.backstepping import actuator
from fjm_cli.core import metrics as mt
from fjm_cli.core.jit import jit, jit_inline
from fjm_cli.core.reference import (
    PIECEWISE,
    SINE,
    half_step_rotations,
    reference_derivatives,
    reference_stages,
)
from fjm_cli.loops import rk4
from fjm_cli.loops.rk4 import Stepping
from fjm_cli.plants import chain as ch
from fjm_cli.plants.uncertainty import _term, friction_torque


class ChainModel(NamedTuple):
    plant: ch.ChainParams  # nominal
    ref_kind: np.ndarray  # (n,) each joint's reference kind (SINE or PIECEWISE)
    all_sine: bool  # every joint's is SINE: the sine path alone (as fast as before the kinds)
    ref_terms: np.ndarray  # (m, w) every joint's sine terms or polynomial rows, zero-padded
    ref_start: np.ndarray  # (n + 1,) joint i's terms are ref_terms[ref_start[i]:ref_start[i+1]]
    ref_offset: np.ndarray  # (n,)
    rot: np.ndarray  # (m, 2) each joint's ``stage_data`` rows, as its terms
    max_torque: np.ndarray  # (n,) inf: no saturation
    max_rate: np.ndarray  # (n,) inf: no rate limit [N m/s]
    rate_limited: bool


class ChainUncertain(NamedTuple):
    param_terms: np.ndarray  # (m, 5) as uncertainty.param_terms, parameter = chain.LINK_FIELDS
    param_link: np.ndarray  # (m,) the link of each term
    torque_terms: np.ndarray  # (m, 5) as uncertainty.torque_terms
    torque_joint: np.ndarray  # (m,) the joint of each term
    held: np.ndarray  # (rows, 6n) or (0, 6n): noise on the 4n states, then (link, motor) per joint
    held_k0: int
    friction: np.ndarray  # (m, 5) friction terms with their joint (``plants.uncertainty``)


class ChainScratch(NamedTuple):
    act: np.ndarray  # (n,) the rate limiters' torques
    xm: np.ndarray  # (4n,)
    K: np.ndarray  # (3, nz)
    zs: np.ndarray  # (nz,)
    R: np.ndarray  # (3, n, 5) the reference derivatives at t, t + dt/2, t + dt
    tau: np.ndarray  # (n,) applied
    tau_cmd: np.ndarray  # (n,)
    tau_hold: np.ndarray  # (n,)
    d_link: np.ndarray  # (n,)
    d_motor: np.ndarray  # (n,)
    work: ch.ChainWork


# Per-joint signals every chain run records, after "time" (the single link's names, so that
# a single link is the n = 1 case of the trace layout); the controller's follow.
CHAIN_SIGNALS: tuple[tuple[str, str], ...] = (
    ("q_l", "rad"), ("dq_l", "rad/s"), ("q_r", "rad"), ("dq_r", "rad/s"), ("q_ld", "rad"),
    ("e1", "rad"), ("tau", "N m"), ("tau_cmd", "N m"), ("q_l_meas", "rad"),
    ("dq_l_meas", "rad/s"), ("q_r_meas", "rad"), ("dq_r_meas", "rad/s"), ("d_link", "N m"),
    ("d_motor", "N m"), ("mass", "kg"), ("length", "m"), ("com_distance", "m"),
    ("inertia", "kg m^2"), ("stiffness", "N m/rad"), ("motor_inertia", "kg m^2"),
)  # fmt: skip
N_CHAIN_SIGNALS = len(CHAIN_SIGNALS)


@jit
def stage_references(t: float, m: ChainModel, R: np.ndarray) -> None:
    """R[s, i] = joint i's reference derivatives 0..4 at t + RK4_C stage times (0, h/2, h)."""
    for i in range(R.shape[1]):
        a, b = m.ref_start[i], m.ref_start[i + 1]
        terms, rot = m.ref_terms[a:b], m.rot[a:b]
        if m.all_sine:  # a constant kind: the compiler drops the other kinds' code
            r0, r1, r2 = reference_stages(t, SINE, terms, m.ref_offset[i], rot)
        else:
            r0, r1, r2 = reference_stages(t, m.ref_kind[i], terms, m.ref_offset[i], rot)
        for d in range(5):
            R[0, i, d] = r0[d]
            R[1, i, d] = r1[d]
            R[2, i, d] = r2[d]


@jit_inline
def chain_measure(k: int, t: float, t_step: float, z, u: ChainUncertain, w: ChainScratch) -> None:
    """w.xm = the measured state, w.d_link and w.d_motor = the torques at t besides the
    springs, gravity and the motors' (disturbances and friction)."""
    n = w.act.shape[0]
    held = u.held
    if held.shape[0] > 0:
        row = k - u.held_k0
        for j in range(4 * n):
            w.xm[j] = z[j] + held[row, j]
        for i in range(n):
            w.d_link[i] = held[row, 4 * n + 2 * i]
            w.d_motor[i] = held[row, 4 * n + 2 * i + 1]
    else:
        for j in range(4 * n):
            w.xm[j] = z[j]
        for i in range(n):
            w.d_link[i] = 0.0
            w.d_motor[i] = 0.0
    for r in range(u.torque_terms.shape[0]):
        channel, d = _term(u.torque_terms, r, t, t_step)
        if channel == 0:
            w.d_link[u.torque_joint[r]] += d
        else:
            w.d_motor[u.torque_joint[r]] += d
    for r in range(u.friction.shape[0]):  # of the true speeds
        j = int(u.friction[r, 0])
        if u.friction[r, 1] == 0.0:
            w.d_link[j] += friction_torque(u.friction, r, z[4 * j + 1])
        else:
            w.d_motor[j] += friction_torque(u.friction, r, z[4 * j + 3])


@jit_inline
def chain_params_at(t: float, t_step: float, nominal: np.ndarray, u: ChainUncertain, out) -> None:
    """out = the true link parameters at t: nominal (1 + the sum of the link's terms)."""
    if u.param_terms.shape[0] == 0:
        return  # out holds the nominal values (set once)
    for p in range(6):
        for i in range(nominal.shape[1]):
            out[p, i] = 1.0
    for r in range(u.param_terms.shape[0]):
        which, d = _term(u.param_terms, r, t, t_step)
        out[which, u.param_link[r]] += d
    for p in range(6):
        for i in range(nominal.shape[1]):
            out[p, i] *= nominal[p, i]


@jit_inline
def chain_loop_rhs(
    t: float, t_step: float, k: int, z, Rs, m: ChainModel, c, u: ChainUncertain,
    w: ChainScratch, first: bool, dt: float, hold: bool, dz,
) -> bool:  # fmt: skip
    """dz/dt at stage time t of step k into dz (Rs: the reference at t). At the ``first``
    stage of a step of ``dt`` the rate limiters (if any) move their torques w.tau_hold towards
    the commands and hold them over the step; with ``hold`` (the later stages) those are
    applied, else the saturated commands. Returns ``hold``."""
    chain_measure(k, t, t_step, z, u, w)
    cc.chain_control(c, z, w.xm, Rs, dz, w.tau_cmd)
    if first and m.rate_limited:  # the limiters act once per step, on the commanded torques
        for i in range(w.act.shape[0]):
            w.tau_hold[i] = actuator(w.tau_cmd[i], w.act[i], m.max_rate[i] * dt, m.max_torque[i])
            w.act[i] = w.tau_hold[i]
        hold = True
    for i in range(w.tau.shape[0]):
        if hold:
            w.tau[i] = w.tau_hold[i]
        else:
            w.tau[i] = min(m.max_torque[i], max(-m.max_torque[i], w.tau_cmd[i]))
    chain_params_at(t, t_step, m.plant.links, u, w.work.links)
    varying = u.param_terms.shape[0] > 0
    ch.chain_rhs(z, w.tau, w.d_link, w.d_motor, m.plant, w.work, dz, varying)
    return hold


@jit
def chain_record_row(row: int, t: float, z, dz, Rs, c, w: ChainScratch, rec) -> None:
    """Row ``row``: time, CHAIN_SIGNALS per joint (signal s of joint i in column
    1 + s n + i), then the controller's, from the stage-1 evaluation just made."""
    n = w.act.shape[0]
    rec[row, 0] = t
    L = w.work.links
    for i in range(n):
        q, r0 = z[4 * i], Rs[i, 0]
        vals = (
            q, z[4 * i + 1], z[4 * i + 2], z[4 * i + 3], r0, q - r0, w.tau[i], w.tau_cmd[i],
            w.xm[4 * i], w.xm[4 * i + 1], w.xm[4 * i + 2], w.xm[4 * i + 3], w.d_link[i],
            w.d_motor[i], L[0, i], L[1, i], L[2, i], L[3, i], L[4, i], L[5, i],
        )  # fmt: skip
        for s in range(len(vals)):
            rec[row, 1 + s * n + i] = vals[s]
    col = 1 + N_CHAIN_SIGNALS * n
    cc.chain_record(c, z, dz, w.xm, Rs, L, w.tau, w.d_link, w.d_motor, rec, row, col)


@jit_inline
def chain_references(t: float, m: ChainModel, w: ChainScratch) -> tuple[int, int, int]:
    """w.R = every joint's reference at the RK4 stage times t, t + dt/2, t + dt; returns the
    rows of w.R that hold them (the loop hands one to each stage: an array cannot be returned
    from code compiled without NRT)."""
    stage_references(t, m, w.R)
    return 0, 1, 2


@jit_inline
def chain_stage(
    s: int, k: int, t: float, t_step: float, z, r: int, m: ChainModel, c, u: ChainUncertain,
    w: ChainScratch, st: Stepping, dz, row: int, rec, acc, hold: bool,
) -> bool:  # fmt: skip
    """RK4 stage s of step k (the reference in row r of w.R): ``chain_loop_rhs``; at stage 0
    (t = t_step) also the rate limiters, the metrics per joint, and record row ``row`` (none
    if negative). Returns whether the rate limiters' torques are held over the step."""
    Rs = w.R[r]
    hold = chain_loop_rhs(t, t_step, k, z, Rs, m, c, u, w, s == 0, st.dt, hold, dz)
    if s == 0:
        for i in range(w.act.shape[0]):
            mt.accumulate(acc[i], t, z[4 * i] - Rs[i, 0], w.tau[i], st.ss_from)
        if row >= 0:
            chain_record_row(row, t, z, dz, Rs, c, w, rec)
    return hold


run_steps = rk4.loop(chain_references, chain_stage)  # the chain's RK4 loop


def _no_terms() -> np.ndarray:
    return np.zeros((0, 5))


def _no_index() -> np.ndarray:
    return np.zeros(0, dtype=np.int64)


@dataclass
class ChainSystem:
    """The chain's closed loop with its arrays and scratch space (the face of ``LoopSystem``)."""

    plant: ch.ChainParams
    ctrl: NamedTuple
    ref_terms: np.ndarray
    ref_start: np.ndarray
    ref_offset: np.ndarray
    max_torque: np.ndarray
    max_rate: np.ndarray
    z0: np.ndarray
    param_terms: np.ndarray = field(default_factory=_no_terms)
    param_link: np.ndarray = field(default_factory=_no_index)
    torque_terms: np.ndarray = field(default_factory=_no_terms)
    torque_joint: np.ndarray = field(default_factory=_no_index)
    held: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    held_k0: int = 0
    friction: np.ndarray = field(default_factory=_no_terms)
    ref_kind: np.ndarray | None = None  # (n,) SINE or PIECEWISE per joint; None: all SINE
    scratch: ChainScratch = field(init=False)

    def __post_init__(self) -> None:
        n = self.n_joints
        nz = self.z0.shape[0]
        if self.held.shape[0] == 0:
            self.held = np.zeros((0, 6 * n))
        if self.ref_kind is None:
            self.ref_kind = np.full(n, SINE, dtype=np.int64)
        work = ch.new_work(n)
        work.links[:] = self.plant.links
        ch.coefficients(work.links, work.mu, work.beta)
        self.scratch = ChainScratch(
            np.zeros(n), np.zeros(4 * n), np.zeros((3, nz)), np.zeros(nz), np.zeros((3, n, 5)),
            np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), work,
        )  # fmt: skip

    @property
    def n_joints(self) -> int:
        return int(self.plant.links.shape[1])

    @property
    def signals(self) -> tuple[tuple[str, str], ...]:
        """Every recorded signal but time, in record order (each one column per joint)."""
        return CHAIN_SIGNALS + cc.signals(self.ctrl)

    def new_accumulator(self) -> np.ndarray:
        return np.stack([mt.new_accumulator() for _ in range(self.n_joints)])

    def model(self, dt: float) -> ChainModel:
        rot = half_step_rotations(self.ref_terms, dt)  # a PIECEWISE joint's rows: h / 2
        for i in range(self.n_joints):
            if self.ref_kind[i] == PIECEWISE:
                rot[self.ref_start[i] : self.ref_start[i + 1]] = (0.5 * dt, 0.0)
        limited = bool(np.isfinite(self.max_rate).any())
        return ChainModel(
            self.plant, self.ref_kind, bool(np.all(self.ref_kind == SINE)), self.ref_terms,
            self.ref_start, self.ref_offset, rot, self.max_torque, self.max_rate, limited,
        )  # fmt: skip

    @property
    def uncertain(self) -> ChainUncertain:
        return ChainUncertain(
            self.param_terms, self.param_link, self.torque_terms, self.torque_joint, self.held,
            self.held_k0, self.friction,
        )  # fmt: skip

    def reference(self, t: float) -> np.ndarray:
        """(n, 5): each joint's reference derivatives 0..4 at t."""
        out = np.zeros((self.n_joints, 5))
        for i in range(self.n_joints):
            a, b = self.ref_start[i], self.ref_start[i + 1]
            out[i] = reference_derivatives(
                float(t), int(self.ref_kind[i]), self.ref_terms[a:b], float(self.ref_offset[i])
            )
        return out

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        """dz/dt as a new array (for solve_ivp and tests; step index 0, no rate limit)."""
        dz = np.empty_like(self.z0)
        z = np.ascontiguousarray(z, dtype=np.float64)
        m = self.model(1.0)
        Rs = self.reference(t)
        chain_loop_rhs(float(t), float(t), 0, z, Rs, m, self.ctrl, self.uncertain, self.scratch,
                       False, 0.0, False, dz)  # fmt: skip
        return dz

    def observe(self, k, t, dt, z, every, ss_from, rec, acc, row0=0) -> None:
        """Observe step k at t = k dt without advancing: ``run_steps`` itself, so nothing
        compiles twice."""
        st = Stepping(dt, every, row0, ss_from, np.inf, np.inf, observe_only=True)
        run_steps(z, k, k + 1, self.model(dt), self.ctrl, self.uncertain, self.scratch, st,
                  rec, acc)  # fmt: skip

    def run(
        self,
        z,
        k_start,
        k_stop,
        dt,
        every,
        ss_from,
        bound,
        rec,
        acc,
        row0=0,
        error_bound=np.inf,
    ) -> tuple[int, int]:
        st = Stepping(dt, every, row0, ss_from, bound, error_bound)
        return run_steps(
            z, k_start, k_stop, self.model(dt), self.ctrl, self.uncertain, self.scratch, st,
            rec, acc,
        )  # fmt: skip
