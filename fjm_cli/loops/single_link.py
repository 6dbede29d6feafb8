"""The closed loop as one dynamical system, integrated by fixed-step RK4.

Closed-loop state z = [x (4), the controller's states]: the plant state and whatever the
controller integrates (the paper's controller: W1_hat, W2_hat, W3_hat and alpha_hat, eq. 30-39).
All are advanced by the same RK4 step; nothing is mutated outside it. The controller is a part
(``fjm_cli.controllers``) chosen at compile time by its parameter type, and so is the plant: this
module registers the single link's parts with the one RK4 loop (``fjm_cli.loops.rk4``), which
numba compiles once per (plant, controller) kind. The plant may carry time-varying parameters,
disturbance torques, sensor noise and actuator limits (``fjm_cli.plants.uncertainty``) that the
controller does not know.

``run_steps`` is compiled without reference counting (``fjm_cli.core.jit.jit_loop``), so nothing
it calls may allocate: scratch arrays come from ``LoopSystem`` and the controller's NamedTuple.
``LoopSystem`` is the convenient Python face.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from fjm_cli import controllers as ctl
from fjm_cli.controllers.backstepping import actuator
from fjm_cli.core import metrics as mt
from fjm_cli.core.jit import jit, jit_inline
from fjm_cli.core.reference import (
    Reference,
    reference_derivatives,
    reference_stages,
    stage_data,
)
from fjm_cli.loops import rk4
from fjm_cli.loops.rk4 import Stepping
from fjm_cli.plants.single_link import PlantParams, plant_rhs
from fjm_cli.plants.uncertainty import friction_at, plant_at, torques_at


class LoopModel(NamedTuple):
    """The scalar part of the closed loop that is not the controller's."""

    plant: PlantParams  # nominal
    ref_kind: int
    ref_offset: float
    max_torque: float  # inf: no saturation
    max_rate: float  # inf: no rate limit [N m/s]
    ref_terms: np.ndarray  # the reference's sine terms (fjm_cli.core.reference)
    rot: np.ndarray  # half_step_rotations(ref_terms, dt)


class Uncertain(NamedTuple):
    """What acts on the plant that the controller does not know (``fjm_cli.plants.uncertainty``)."""

    param_terms: np.ndarray  # (n, 5) time-varying parameters
    torque_terms: np.ndarray  # (n, 5) disturbance torques
    held: np.ndarray  # (rows, 6) or (0, 6): per-step noise and random torques, from step k0
    held_k0: int  # the step of held[0] (the loop gets the rows of its chunk)
    friction: np.ndarray  # (n, 5) friction terms, or (0, 5)


class Scratch(NamedTuple):
    """Work arrays of the loop (nothing under it may allocate)."""

    act: np.ndarray  # (1,) the rate limiter's torque
    xm: np.ndarray  # (4,) the measured state
    K: np.ndarray  # (3, nz) RK4 stages
    zs: np.ndarray  # (nz,) a stage argument


# Signals every run records: (name, unit), in the column order of the record buffer; the
# controller's own signals (controllers.signals) follow them.
COMMON_SIGNALS: tuple[tuple[str, str], ...] = (
    ("time", "s"),
    ("q_l", "rad"),
    ("dq_l", "rad/s"),
    ("q_r", "rad"),
    ("dq_r", "rad/s"),
    ("q_ld", "rad"),
    ("e1", "rad"),
    ("tau", "N m"),
    ("tau_cmd", "N m"),
    ("q_l_meas", "rad"),
    ("dq_l_meas", "rad/s"),
    ("q_r_meas", "rad"),
    ("dq_r_meas", "rad/s"),
    ("d_link", "N m"),
    ("d_motor", "N m"),
    ("link_inertia", "kg m^2"),
    ("motor_inertia", "kg m^2"),
    ("mass", "kg"),
    ("com_distance", "m"),
    ("stiffness", "N m/rad"),
)
N_COMMON = len(COMMON_SIGNALS)


def signals_of(c: NamedTuple) -> tuple[tuple[str, str], ...]:
    """Every recorded signal of a loop with controller ``c``, in record order."""
    return COMMON_SIGNALS + ctl.signals(c)


def state_size(c: NamedTuple) -> int:
    return 4 + ctl.state_size(c)


@jit_inline
def measure(
    k: int,
    t: float,
    t_step: float,
    z: np.ndarray,
    torque_terms: np.ndarray,
    held: np.ndarray,
    k0: int,
    friction: np.ndarray,
    xm: np.ndarray,
) -> tuple[float, float]:
    """xm = the state the controller sees (z[0:4] plus the noise held over step k, row k - k0
    of ``held``); returns the torques (d_link, d_motor) at stage time t that act on the plant
    besides the spring, gravity and the motor's torque: disturbances and friction."""
    if held.shape[0] > 0:
        for i in range(4):
            xm[i] = z[i] + held[k - k0, i]
        d_link, d_motor = held[k - k0, 4], held[k - k0, 5]
    else:
        for i in range(4):
            xm[i] = z[i]
        d_link, d_motor = 0.0, 0.0
    if torque_terms.shape[0] > 0:  # (checked here: a call costs even when it returns at once)
        dl, dm = torques_at(t, t_step, torque_terms)
        d_link += dl
        d_motor += dm
    if friction.shape[0] > 0:  # of the true speeds
        fl, fm = friction_at(friction, z[1], z[3])
        d_link += fl
        d_motor += fm
    return d_link, d_motor


@jit_inline
def closed_loop_rhs(
    t: float,
    t_step: float,
    k: int,
    z: np.ndarray,
    r: tuple,
    m: LoopModel,
    c: NamedTuple,
    u: Uncertain,
    w: Scratch,
    first: bool,
    dt: float,
    hold: bool,
    dz: np.ndarray,
) -> tuple[tuple[float, float, float, float], bool]:
    """dz/dt at stage time t of step k (started at t_step) into dz; r = the reference
    derivatives 0..4 at t. The controller ``c`` sees the measured state and writes its own
    rates; the actuator limits its torque; the plant (1) gets the applied torque.

    At the ``first`` stage of a step of ``dt`` a rate limiter (if any) moves its torque w.act[0]
    towards the command and holds it over the step; with ``hold`` (the later stages) w.act[0] is
    the applied torque. Returns ((tau, tau_cmd, d_link, d_motor), hold)."""
    d_link, d_motor = measure(k, t, t_step, z, u.torque_terms, u.held, u.held_k0, u.friction, w.xm)
    tau_cmd = ctl.control(c, t, z, w.xm, r, dz)
    if first and m.max_rate < np.inf:  # the rate limiter acts once per step, on the command
        w.act[0] = actuator(tau_cmd, w.act[0], m.max_rate * dt, m.max_torque)
        hold = True
    if hold:
        tau = w.act[0]
    elif m.max_torque < np.inf:
        tau = min(m.max_torque, max(-m.max_torque, tau_cmd))
    else:
        tau = tau_cmd
    plant_rates(t, t_step, z, m, u, tau, d_link, d_motor, dz)
    return (tau, tau_cmd, d_link, d_motor), hold


@jit_inline
def plant_rates(t, t_step, z, m: LoopModel, u: Uncertain, tau, d_link, d_motor, dz) -> None:
    """dz[0:4]: the plant (1) with its parameters at t under the applied torque ``tau``."""
    p = plant_at(t, t_step, m.plant, u.param_terms) if u.param_terms.shape[0] > 0 else m.plant
    dz[0], dz[1], dz[2], dz[3] = plant_rhs(z[0], z[1], z[2], z[3], tau, p, d_link, d_motor)


@jit
def record_row(
    i: int,
    t: float,
    z: np.ndarray,
    dz: np.ndarray,
    out: tuple,
    r: tuple,
    m: LoopModel,
    c: NamedTuple,
    param_terms: np.ndarray,
    xm: np.ndarray,
    rec: np.ndarray,
) -> None:
    """Row i of the record buffer (COMMON_SIGNALS, then the controller's) from stage 1 of a
    step at time t; out = (tau, tau_cmd, d_link, d_motor)."""
    p = plant_at(t, t, m.plant, param_terms)
    vals = (
        t, z[0], z[1], z[2], z[3], r[0], z[0] - r[0], out[0], out[1], xm[0], xm[1], xm[2],
        xm[3], out[2], out[3], p.link_inertia, p.motor_inertia, p.mass, p.com_distance,
        p.stiffness,
    )  # fmt: skip
    for j in range(len(vals)):
        rec[i, j] = vals[j]
    ctl.record(c, t, z, dz, xm, r, p, out[0], out[2], out[3], rec, i, len(vals))


@jit_inline
def references(t: float, m: LoopModel, w: Scratch) -> tuple:
    """The reference derivatives 0..4 at t, t + dt/2 and t + dt (the RK4 stage times)."""
    return reference_stages(t, m.ref_kind, m.ref_terms, m.ref_offset, m.rot)


@jit_inline
def stage(
    s: int,
    k: int,
    t: float,
    t_step: float,
    z: np.ndarray,
    r: tuple,
    m: LoopModel,
    c: NamedTuple,
    u: Uncertain,
    w: Scratch,
    st: Stepping,
    dz: np.ndarray,
    row: int,
    rec: np.ndarray,
    acc: np.ndarray,
    hold: bool,
) -> bool:
    """RK4 stage s of step k: ``closed_loop_rhs``; at stage 0 (t = t_step) also the rate
    limiter, the metrics, and row ``row`` of the record buffer (none if negative). Returns
    whether the rate limiter holds its torque w.act[0] over the step."""
    out, hold = closed_loop_rhs(t, t_step, k, z, r, m, c, u, w, s == 0, st.dt, hold, dz)
    if s == 0:
        mt.accumulate(acc, t, z[0] - r[0], out[0], st.ss_from)
        if row >= 0:
            record_row(row, t, z, dz, out, r, m, c, u.param_terms, w.xm, rec)
    return hold


run_steps = rk4.loop(references, stage)  # the single link's RK4 loop


@dataclass
class LoopSystem:
    """The closed loop with its arrays and scratch space: ``rhs`` for any integrator, ``run``."""

    model: LoopModel
    ctrl: NamedTuple
    ref: Reference
    z0: np.ndarray
    param_terms: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    torque_terms: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    held: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    held_k0: int = 0  # the step of held[0]
    friction: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    K: np.ndarray = field(init=False)
    zs: np.ndarray = field(init=False)
    xm: np.ndarray = field(init=False)
    act: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        nz = state_size(self.ctrl)
        self.K, self.zs = np.zeros((3, nz)), np.zeros(nz)
        self.xm, self.act = np.zeros(4), np.zeros(1)

    @property
    def signals(self) -> tuple[tuple[str, str], ...]:
        return signals_of(self.ctrl)

    @property
    def uncertain(self) -> Uncertain:
        return Uncertain(
            self.param_terms, self.torque_terms, self.held, self.held_k0, self.friction
        )

    @property
    def scratch(self) -> Scratch:
        return Scratch(self.act, self.xm, self.K, self.zs)

    def reference(self, t: float) -> tuple[float, float, float, float, float]:
        return reference_derivatives(float(t), self.ref.kind, self.ref.terms, self.ref.offset)

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        """dz/dt as a new array (for solve_ivp and tests; nominal step index 0)."""
        dz = np.empty_like(self.z0)
        z = np.ascontiguousarray(z, dtype=np.float64)
        t = float(t)
        r = self.reference(t)
        closed_loop_rhs(
            t, t, 0, z, r, self.model, self.ctrl, self.uncertain, self.scratch, False, 0.0, False,
            dz,
        )  # fmt: skip
        return dz

    def stepping_model(self, dt: float) -> LoopModel:
        """The loop model with the reference's terms for step dt."""
        return self.model._replace(ref_terms=self.ref.terms, rot=stage_data(self.ref, dt))

    def observe(self, k, t, dt, z, every, ss_from, rec, acc, row0=0) -> None:
        """Observe step k at t = k dt (metrics, and its record row if k is a multiple of
        ``every``) without advancing: ``run_steps`` itself, so nothing compiles twice."""
        st = Stepping(dt, every, row0, ss_from, np.inf, np.inf, observe_only=True)
        run_steps(z, k, k + 1, self.stepping_model(dt), self.ctrl, self.uncertain, self.scratch,
                  st, rec, acc)  # fmt: skip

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
        steps=None,
        row0=0,
        error_bound=np.inf,
    ) -> tuple[int, int]:
        """``run_steps`` on this system (``steps``: another compilation of it, for tests)."""
        st = Stepping(dt, every, row0, ss_from, bound, error_bound)
        return (steps or run_steps)(
            z,
            k_start,
            k_stop,
            self.stepping_model(dt),
            self.ctrl,
            self.uncertain,
            self.scratch,
            st,
            rec,
            acc,
        )
