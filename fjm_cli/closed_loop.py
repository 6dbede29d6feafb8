"""The adaptive closed loop as one dynamical system, integrated by fixed-step RK4.

Closed-loop state z = [x (4), W1_hat (nb), W2_hat (nb), W3_hat (nb), alpha_hat]: the plant state,
the weights of the networks for E1, Delta2 and E2bar (eq. 30-31), and alpha_hat. All are advanced
by the same RK4 step; nothing is mutated outside it. The plant may carry time-varying parameters,
disturbance torques, sensor noise and actuator limits (``fjm_cli.uncertainty``) that the
controller does not know.

``run_steps`` is compiled without reference counting (``fjm_cli._jit.jit_loop``), so nothing it
calls may allocate: scratch arrays come from ``LoopSystem``. The small laws (``backstepping``,
``plant_rhs``, ``weight_rate``, ``alpha_rate``) are scalar functions; the loops over the weights
live here. ``LoopSystem`` is the convenient Python face.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from fjm_cli import metrics as mt
from fjm_cli._jit import jit, jit_inline, jit_loop
from fjm_cli.approximators import (
    N_INPUTS,
    Network,
    basis,
    basis_jacobian,
    n_basis,
)
from fjm_cli.controller import Adaptation, Gains, actuator, alpha_rate, backstepping, weight_rate
from fjm_cli.integrator import N_STAGES, RK4_A, RK4_B, RK4_C
from fjm_cli.plant import E1, E2, PlantParams, plant_rhs
from fjm_cli.reference import (
    Reference,
    half_step_rotations,
    reference_derivatives,
    reference_stages,
)
from fjm_cli.uncertainty import plant_at, torques_at

OK = 0
DIVERGED = 1


class LoopModel(NamedTuple):
    """The scalar part of the closed loop (arrays travel separately, see module doc)."""

    plant: PlantParams  # nominal
    gains: Gains
    adapt: Adaptation
    net_kind: int
    order: int
    width: float
    nb: int  # basis length per network
    ref_kind: int
    ref_offset: float
    max_torque: float  # inf: no saturation
    max_rate: float  # inf: no rate limit [N m/s]


# Recorded signals: (name, unit), in the column order of the record buffer.
SIGNALS: tuple[tuple[str, str], ...] = (
    ("time", "s"),
    ("q_l", "rad"),
    ("dq_l", "rad/s"),
    ("q_r", "rad"),
    ("dq_r", "rad/s"),
    ("q_ld", "rad"),
    ("e1", "rad"),
    ("e2", "rad/s"),
    ("e3", "rad"),
    ("e4", "rad/s"),
    ("x2d", "rad/s"),
    ("x3d", "rad"),
    ("x4d", "rad/s"),
    ("Delta1", "rad/s^2"),
    ("eps1", "rad/s^3"),
    ("tau", "N m"),
    ("tau_cmd", "N m"),
    ("alpha_hat", "1/(kg m^2)"),
    ("E1_hat", "rad/s^2"),
    ("Delta2_hat", "rad/s^2"),
    ("E2bar_hat", "rad/s^3"),
    ("E1_true", "rad/s^2"),
    ("Delta2_true", "rad/s^2"),
    ("E2bar_true", "rad/s^3"),
    ("eps2_true", "rad/s^3"),
    ("W1_norm", "1"),
    ("W2_norm", "1"),
    ("W3_norm", "1"),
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
N_SIGNALS = len(SIGNALS)
# the rhs returns these named intermediates, in this order
OUTPUTS = (
    "tau", "tau_cmd", "e1", "e1_ctl", "e2", "e3", "e4", "x2d", "x3d", "x4d", "Delta1", "eps1",
    "q_ld", "E1_hat", "Delta2_hat", "E2bar_hat", "d_link", "d_motor", "leak",
)  # fmt: skip


def state_size(nb: int) -> int:
    return N_INPUTS + 3 * nb + 1


@jit_inline
def measure(
    k: int,
    t: float,
    t_step: float,
    z: np.ndarray,
    torque_terms: np.ndarray,
    held: np.ndarray,
    xm: np.ndarray,
) -> tuple[float, float]:
    """xm = the state the controller sees (z[0:4] plus the noise held over step k); returns
    the disturbance torques (d_link, d_motor) at stage time t."""
    if held.shape[0] > 0:
        for i in range(4):
            xm[i] = z[i] + held[k, i]
        d_link, d_motor = held[k, 4], held[k, 5]
    else:
        for i in range(4):
            xm[i] = z[i]
        d_link, d_motor = 0.0, 0.0
    if torque_terms.shape[0] > 0:  # (checked here: a call costs even when it returns at once)
        dl, dm = torques_at(t, t_step, torque_terms)
        d_link += dl
        d_motor += dm
    return d_link, d_motor


@jit_inline
def control_and_plant(
    t: float,
    t_step: float,
    z: np.ndarray,
    xm: np.ndarray,
    r: tuple,
    E1_hat: float,
    Delta2_hat: float,
    E2bar_hat: float,
    m: LoopModel,
    param_terms: np.ndarray,
    tau_hold: float,
    d_link: float,
    d_motor: float,
    dz: np.ndarray,
) -> tuple:
    """Given the network outputs: the control law (6)-(26), the actuator, the plant (1) and
    alpha_hat (39). Writes dz[0:4] and dz[alpha_hat]; returns OUTPUTS."""
    oa = 4 + 3 * m.nb
    alpha_hat = z[oa]
    e1, e2, e3, e4, x2d, _, x3d, x4d, Delta1, eps1, tau_cmd = backstepping(
        xm[0], xm[1], xm[2], xm[3], r, E1_hat, Delta2_hat, E2bar_hat, alpha_hat, m.gains
    )
    if tau_hold == tau_hold:  # not NaN: held over the step by the rate limiter
        tau = tau_hold
    elif m.max_torque < np.inf:
        tau = min(m.max_torque, max(-m.max_torque, tau_cmd))
    else:
        tau = tau_cmd
    p = plant_at(t, t_step, m.plant, param_terms) if param_terms.shape[0] > 0 else m.plant
    dz[0], dz[1], dz[2], dz[3] = plant_rhs(z[0], z[1], z[2], z[3], tau, p, d_link, d_motor)
    a = m.adapt
    dz[oa] = alpha_rate(e4, tau_cmd, alpha_hat, a)  # (39), with the controller's own tau
    leak = a.leakage * np.sqrt(e1 * e1 + e2 * e2 + e3 * e3 + e4 * e4)  # n ||xi||, eq. (33)
    e1_true = z[0] - r[0]
    return (
        tau, tau_cmd, e1_true, e1, e2, e3, e4, x2d, x3d, x4d, Delta1, eps1, r[0],
        E1_hat, Delta2_hat, E2bar_hat, d_link, d_motor, leak,
    )  # fmt: skip


@jit_inline
def closed_loop_rhs(
    t: float,
    t_step: float,
    k: int,
    z: np.ndarray,
    r: tuple,
    m: LoopModel,
    centers: np.ndarray,
    param_terms: np.ndarray,
    torque_terms: np.ndarray,
    held: np.ndarray,
    tau_hold: float,
    phi: np.ndarray,
    xm: np.ndarray,
    dz: np.ndarray,
) -> tuple:
    """dz/dt at stage time t of step k (started at t_step) into dz; phi gets phi(x_meas).
    r = the reference derivatives 0..4 at t.

    ``tau_hold`` (not NaN) is the rate-limited torque held over the step. Returns OUTPUTS."""
    nb = m.nb
    o1, o2, o3 = 4, 4 + nb, 4 + 2 * nb
    d_link, d_motor = measure(k, t, t_step, z, torque_terms, held, xm)
    basis(xm, m.net_kind, m.order, centers, m.width, phi)  # phi_1 = phi_2 = phi_3 (31)
    E1_hat = Delta2_hat = E2bar_hat = 0.0  # (31)
    for j in range(nb):
        E1_hat += z[o1 + j] * phi[j]
        Delta2_hat += z[o2 + j] * phi[j]
        E2bar_hat += z[o3 + j] * phi[j]
    out = control_and_plant(
        t, t_step, z, xm, r, E1_hat, Delta2_hat, E2bar_hat, m, param_terms, tau_hold, d_link,
        d_motor, dz,
    )  # fmt: skip
    e2, e3, e4, leak = out[4], out[5], out[6], out[18]
    a = m.adapt
    for j in range(nb):  # (33)
        dz[o1 + j] = weight_rate(phi[j], e2, z[o1 + j], a.gamma1, leak)
        dz[o2 + j] = weight_rate(phi[j], e3, z[o2 + j], a.gamma2, leak)
        dz[o3 + j] = weight_rate(phi[j], e4, z[o3 + j], a.gamma3, leak)
    return out


@jit
def lumped_unknowns(
    z: np.ndarray,
    dz: np.ndarray,
    p: PlantParams,
    m: LoopModel,
    centers: np.ndarray,
    xm: np.ndarray,
    phi: np.ndarray,
    dphi: np.ndarray,
) -> tuple[float, float, float, float]:
    """True values of what the networks learn, given dz = dz/dt at z and phi = phi(xm).

    Returns (E1, Delta2, eps2, E2bar): Delta2 = dE1_hat/dt + (k1 + k2) E1 (eq. 18),
    eps2 = -(k1 k2 + 2) E1 - dDelta2_hat/dt - k3 Delta2 (eq. 24), E2bar = E2 - eps2 (eq. 25).
    Network outputs are differentiated exactly: d(W^T phi)/dt = dW^T phi + W^T (dphi/dx) dx/dt.
    """
    nb = m.nb
    k1, k2, k3 = m.gains.k1, m.gains.k2, m.gains.k3
    basis_jacobian(xm, m.net_kind, m.order, centers, m.width, dphi)
    dE1_hat = 0.0
    dD2_hat = 0.0
    for i in range(nb):
        dphi_i = 0.0
        for j in range(N_INPUTS):
            dphi_i += dphi[i, j] * dz[j]
        dE1_hat += dz[4 + i] * phi[i] + z[4 + i] * dphi_i
        dD2_hat += dz[4 + nb + i] * phi[i] + z[4 + nb + i] * dphi_i
    E1_true = E1(z[0], z[2], p)
    Delta2 = dE1_hat + (k1 + k2) * E1_true
    eps2 = -(k1 * k2 + 2.0) * E1_true - dD2_hat - k3 * Delta2
    return E1_true, Delta2, eps2, E2(z[0], z[2], p) - eps2


@jit
def _norm_at(z: np.ndarray, offset: int, n: int) -> float:
    s = 0.0
    for i in range(n):
        s += z[offset + i] * z[offset + i]
    return np.sqrt(s)


@jit
def record_row(
    i: int,
    t: float,
    z: np.ndarray,
    dz: np.ndarray,
    out: tuple,
    m: LoopModel,
    centers: np.ndarray,
    param_terms: np.ndarray,
    phi: np.ndarray,
    dphi: np.ndarray,
    xm: np.ndarray,
    rec: np.ndarray,
) -> None:
    """Row i of the record buffer (SIGNALS order) from stage 1 of a step at time t."""
    p = plant_at(t, t, m.plant, param_terms)
    E1_true, Delta2, eps2, E2bar = lumped_unknowns(z, dz, p, m, centers, xm, phi, dphi)
    nb = m.nb
    vals = (
        t, z[0], z[1], z[2], z[3], out[12], out[2], out[4], out[5], out[6],
        out[7], out[8], out[9], out[10], out[11], out[0], out[1], z[4 + 3 * nb],
        out[13], out[14], out[15], E1_true, Delta2, E2bar, eps2,
        _norm_at(z, 4, nb), _norm_at(z, 4 + nb, nb), _norm_at(z, 4 + 2 * nb, nb),
        xm[0], xm[1], xm[2], xm[3], out[16], out[17],
        p.link_inertia, p.motor_inertia, p.mass, p.com_distance, p.stiffness,
    )  # fmt: skip
    for j in range(len(vals)):
        rec[i, j] = vals[j]


@jit_inline
def observe(
    k: int,
    t: float,
    dt: float,
    z: np.ndarray,
    r: tuple,
    m: LoopModel,
    centers: np.ndarray,
    param_terms: np.ndarray,
    torque_terms: np.ndarray,
    held: np.ndarray,
    act: np.ndarray,
    phi: np.ndarray,
    dphi: np.ndarray,
    xm: np.ndarray,
    dz: np.ndarray,
    row: int,
    ss_from: float,
    rec: np.ndarray,
    acc: np.ndarray,
) -> tuple:
    """Stage 1 of step k: dz = f(t_k, z_k) (r: the reference at t_k), the actuator state (rate
    limit), the metrics, and row ``row`` of the record buffer (none if negative). Returns the
    torque held over the step (NaN: none) and the OUTPUTS of the stage."""
    tau_hold = np.nan
    if m.max_rate < np.inf:  # the rate limiter acts once per step, on the commanded torque
        out = closed_loop_rhs(
            t, t, k, z, r, m, centers, param_terms, torque_terms, held, np.nan, phi, xm, dz
        )
        tau_hold = actuator(out[1], act[0], m.max_rate * dt, m.max_torque)
        act[0] = tau_hold
    out = closed_loop_rhs(
        t, t, k, z, r, m, centers, param_terms, torque_terms, held, tau_hold, phi, xm, dz
    )
    mt.accumulate(acc, t, out[2], out[0], ss_from)
    if row >= 0:
        record_row(row, t, z, dz, out, m, centers, param_terms, phi, dphi, xm, rec)
    return tau_hold, out


@jit_loop
def run_steps(
    z: np.ndarray,
    k_start: int,
    k_stop: int,
    dt: float,
    m: LoopModel,
    centers: np.ndarray,
    ref_terms: np.ndarray,
    param_terms: np.ndarray,
    torque_terms: np.ndarray,
    held: np.ndarray,
    act: np.ndarray,
    phi: np.ndarray,
    dphi: np.ndarray,
    xm: np.ndarray,
    K: np.ndarray,
    zs: np.ndarray,
    record_every: int,
    row0: int,
    ss_from: float,
    bound: float,
    rec: np.ndarray,
    acc: np.ndarray,
    rot: np.ndarray,
) -> tuple[int, int]:
    """Advance z in place over steps k_start..k_stop-1 (t_k = k dt). Step k = i record_every
    is recorded in row i - row0 of ``rec`` (a buffer for one chunk of the run).

    ``rot = half_step_rotations(ref_terms, dt)``; ``K`` (3, nz) and ``zs`` are scratch.

    Returns (status, k): k is the number of completed steps. On divergence (a non-finite
    component, or one beyond ``bound``) z holds the offending state, reached at t = k dt.
    """
    # The RK4 stages are written out here with the tableau of fjm_cli.integrator (whose
    # stage_state/combine are the generic loops). Classical RK4 has only A[s, s-1] non-zero
    # (checked on import there), so each stage argument needs the previous stage alone; the
    # weighted sum of the stages is accumulated in zn as they come.
    nz = z.shape[0]
    # reference_stages gives the reference at t, t + dt/2 and t + dt: the stage times of RK4_C
    assert RK4_C[1] == RK4_C[2] == 0.5 and RK4_C[3] == 1.0
    K0, Ks, zn = K[0], K[1], K[2]
    next_row = (k_start + record_every - 1) // record_every  # a countdown, not k % N per step
    next_k = next_row * record_every
    for k in range(k_start, k_stop):
        t = k * dt
        row = -1
        if k == next_k:
            row = next_row - row0
            next_row += 1
            next_k += record_every
        r0, r_half, r1 = reference_stages(t, m.ref_kind, ref_terms, m.ref_offset, rot)
        tau_hold, _ = observe(
            k, t, dt, z, r0, m, centers, param_terms, torque_terms, held, act, phi, dphi,
            xm, K0, row, ss_from, rec, acc,
        )  # fmt: skip
        prev = K0
        for i in range(nz):
            zn[i] = z[i]
        for s in range(1, N_STAGES):
            h_a, h_b = RK4_A[s, s - 1] * dt, RK4_B[s - 1] * dt
            for i in range(nz):
                zn[i] += h_b * prev[i]
                zs[i] = z[i] + h_a * prev[i]
            closed_loop_rhs(
                t + RK4_C[s] * dt, t, k, zs, r_half if s < 3 else r1, m, centers, param_terms,
                torque_terms, held, tau_hold, phi, xm, Ks,
            )  # fmt: skip
            prev = Ks
        h_b = RK4_B[N_STAGES - 1] * dt
        diverged = False
        for i in range(nz):
            z[i] = zn[i] + h_b * Ks[i]
            diverged |= not (abs(z[i]) <= bound)  # also catches NaN
        if diverged:
            return DIVERGED, k + 1
    return OK, k_stop


@dataclass
class LoopSystem:
    """The closed loop with its arrays and scratch space: ``rhs`` for any integrator, ``run``."""

    model: LoopModel
    net: Network
    ref: Reference
    z0: np.ndarray
    param_terms: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    torque_terms: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    held: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    phi: np.ndarray = field(init=False)
    dphi: np.ndarray = field(init=False)
    K: np.ndarray = field(init=False)
    zs: np.ndarray = field(init=False)
    xm: np.ndarray = field(init=False)
    act: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        nb = n_basis(self.net)
        nz = state_size(nb)
        self.phi, self.dphi = np.zeros(nb), np.zeros((nb, N_INPUTS))
        self.K, self.zs = np.zeros((3, nz)), np.zeros(nz)
        self.xm, self.act = np.zeros(N_INPUTS), np.zeros(1)

    def _arrays(self) -> tuple:
        return self.net.centers, self.param_terms, self.torque_terms, self.held

    def reference(self, t: float) -> tuple[float, float, float, float, float]:
        return reference_derivatives(float(t), self.ref.kind, self.ref.terms, self.ref.offset)

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        """dz/dt as a new array (for solve_ivp and tests; nominal step index 0)."""
        dz = np.empty_like(self.z0)
        z = np.ascontiguousarray(z, dtype=np.float64)
        t = float(t)
        closed_loop_rhs(
            t, t, 0, z, self.reference(t), self.model, *self._arrays(), np.nan, self.phi, self.xm,
            dz,
        )  # fmt: skip
        return dz

    def observe(self, k, t, dt, z, every, ss_from, rec, acc, row0=0) -> None:
        row = k // every - row0 if k % every == 0 else -1
        observe(
            k, t, dt, z, self.reference(t), self.model, *self._arrays(), self.act, self.phi,
            self.dphi, self.xm, self.K[0], row, ss_from, rec, acc,
        )  # fmt: skip

    def run(
        self, z, k_start, k_stop, dt, every, ss_from, bound, rec, acc, steps=None, row0=0
    ) -> tuple[int, int]:
        """``run_steps`` on this system (``steps``: another compilation of it, for tests)."""
        c, p, d, h = self._arrays()
        return (steps or run_steps)(
            z, k_start, k_stop, dt, self.model, c, self.ref.terms, p, d, h, self.act, self.phi,
            self.dphi, self.xm, self.K, self.zs, every, row0, ss_from, bound, rec, acc,
            half_step_rotations(self.ref.terms, dt),
        )  # fmt: skip
