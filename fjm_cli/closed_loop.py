"""The adaptive closed loop as one dynamical system, integrated by fixed-step RK4.

Closed-loop state z = [x (4), W1_hat (nb), W2_hat (nb), W3_hat (nb), alpha_hat]: the plant state,
the weights of the networks for E1, Delta2 and E2bar (eq. 30-31), and alpha_hat. All are advanced
by the same RK4 step; nothing is mutated outside it.

Hot-path functions take scalars, scalar-only named tuples and whole arrays with offsets: in numba,
every array slice or array pulled out of a tuple costs a reference-count update, which at ~10 ns
each dominated the right-hand side (measured). ``LoopSystem`` is the convenient Python face.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from fjm_cli import metrics as mt
from fjm_cli._jit import jit
from fjm_cli.approximators import N_INPUTS, Network, basis_jacobian, n_basis, network_outputs
from fjm_cli.controller import Adaptation, Gains, alpha_rate, backstepping, weight_rates
from fjm_cli.integrator import N_STAGES, RK4_C, combine, stage_state
from fjm_cli.plant import E1, E2, PlantParams, plant_rhs
from fjm_cli.reference import Reference, reference_derivatives

OK = 0
DIVERGED = 1


class LoopModel(NamedTuple):
    """The scalar part of the closed loop (arrays travel separately, see module doc)."""

    plant: PlantParams
    gains: Gains
    adapt: Adaptation
    net_kind: int
    order: int
    width: float
    nb: int  # basis length per network
    ref_kind: int
    ref_offset: float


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
)
SIGNAL_INDEX = {name: i for i, (name, _) in enumerate(SIGNALS)}
N_SIGNALS = len(SIGNALS)


def state_size(nb: int) -> int:
    return N_INPUTS + 3 * nb + 1


@jit
def _dot_at(z: np.ndarray, offset: int, phi: np.ndarray) -> float:
    """W^T phi with W = z[offset : offset + nb]."""
    s = 0.0
    for i in range(phi.shape[0]):
        s += z[offset + i] * phi[i]
    return s


@jit
def _norm_at(z: np.ndarray, offset: int, n: int) -> float:
    s = 0.0
    for i in range(n):
        s += z[offset + i] * z[offset + i]
    return np.sqrt(s)


@jit
def closed_loop_rhs(
    t: float,
    z: np.ndarray,
    m: LoopModel,
    centers: np.ndarray,
    terms: np.ndarray,
    phi: np.ndarray,
    dz: np.ndarray,
) -> tuple:
    """dz/dt at (t, z) into dz; phi gets phi(x). Returns the named intermediates:
    (tau, e1, e2, e3, e4, x2d, x3d, x4d, Delta1, eps1, q_ld, E1_hat, Delta2_hat, E2bar_hat)."""
    nb = m.nb
    oa = 4 + 3 * nb  # alpha_hat
    r = reference_derivatives(t, m.ref_kind, terms, m.ref_offset)
    # phi_1 = phi_2 = phi_3 = phi(x): the three networks share the input x
    E1_hat, Delta2_hat, E2bar_hat = network_outputs(
        z, nb, m.net_kind, m.order, centers, m.width, phi
    )
    alpha_hat = z[oa]
    e1, e2, e3, e4, x2d, _, x3d, x4d, Delta1, eps1, tau = backstepping(
        z[0], z[1], z[2], z[3], r, E1_hat, Delta2_hat, E2bar_hat, alpha_hat, m.gains
    )
    dz[0], dz[1], dz[2], dz[3] = plant_rhs(z[0], z[1], z[2], z[3], tau, m.plant, 0.0, 0.0)
    a = m.adapt
    leak = a.leakage * np.sqrt(e1 * e1 + e2 * e2 + e3 * e3 + e4 * e4)  # n ||xi||, eq. (33)
    weight_rates(phi, e2, e3, e4, z, a, leak, dz)
    dz[oa] = alpha_rate(e4, tau, alpha_hat, a)  # (39)
    return tau, e1, e2, e3, e4, x2d, x3d, x4d, Delta1, eps1, r[0], E1_hat, Delta2_hat, E2bar_hat


@jit
def lumped_unknowns(
    z: np.ndarray,
    dz: np.ndarray,
    m: LoopModel,
    centers: np.ndarray,
    phi: np.ndarray,
    dphi: np.ndarray,
) -> tuple[float, float, float, float]:
    """True values of what the networks learn, given dz = dz/dt at z and phi = phi(x).

    Returns (E1, Delta2, eps2, E2bar): Delta2 = dE1_hat/dt + (k1 + k2) E1 (eq. 18),
    eps2 = -(k1 k2 + 2) E1 - dDelta2_hat/dt - k3 Delta2 (eq. 24), E2bar = E2 - eps2 (eq. 25).
    Network outputs are differentiated exactly: d(W^T phi)/dt = dW^T phi + W^T (dphi/dx) dx/dt.
    """
    nb = m.nb
    k1, k2, k3 = m.gains.k1, m.gains.k2, m.gains.k3
    basis_jacobian(z, m.net_kind, m.order, centers, m.width, dphi)
    dE1_hat = 0.0
    dD2_hat = 0.0
    for i in range(nb):
        dphi_i = 0.0
        for j in range(N_INPUTS):
            dphi_i += dphi[i, j] * dz[j]
        dE1_hat += dz[4 + i] * phi[i] + z[4 + i] * dphi_i
        dD2_hat += dz[4 + nb + i] * phi[i] + z[4 + nb + i] * dphi_i
    E1_true = E1(z[0], z[2], m.plant)
    Delta2 = dE1_hat + (k1 + k2) * E1_true
    eps2 = -(k1 * k2 + 2.0) * E1_true - dD2_hat - k3 * Delta2
    return E1_true, Delta2, eps2, E2(z[0], z[2], m.plant) - eps2


@jit
def observe(
    k: int,
    t: float,
    z: np.ndarray,
    m: LoopModel,
    centers: np.ndarray,
    terms: np.ndarray,
    phi: np.ndarray,
    dphi: np.ndarray,
    K: np.ndarray,
    record_every: int,
    ss_from: float,
    rec: np.ndarray,
    acc: np.ndarray,
) -> None:
    """Stage 1 of the step at t_k: K[0] = f(t_k, z_k); feed the metrics; record every N-th."""
    dz = K[0]
    out = closed_loop_rhs(t, z, m, centers, terms, phi, dz)
    tau, e1 = out[0], out[1]
    mt.accumulate(acc, t, e1, tau, ss_from)
    if k % record_every != 0:
        return
    nb = m.nb
    i = k // record_every
    E1_true, Delta2, eps2, E2bar = lumped_unknowns(z, dz, m, centers, phi, dphi)
    head = (t, z[0], z[1], z[2], z[3], out[10], e1, out[2], out[3], out[4])
    mid = (out[5], out[6], out[7], out[8], out[9], tau, z[4 + 3 * nb])
    nets = (out[11], out[12], out[13], E1_true, Delta2, E2bar, eps2)
    norms = (_norm_at(z, 4, nb), _norm_at(z, 4 + nb, nb), _norm_at(z, 4 + 2 * nb, nb))
    vals = (*head, *mid, *nets, *norms)
    for j in range(len(vals)):
        rec[i, j] = vals[j]


@jit
def run_steps(
    z: np.ndarray,
    k_start: int,
    k_stop: int,
    dt: float,
    m: LoopModel,
    centers: np.ndarray,
    terms: np.ndarray,
    phi: np.ndarray,
    dphi: np.ndarray,
    K: np.ndarray,
    zs: np.ndarray,
    record_every: int,
    ss_from: float,
    bound: float,
    rec: np.ndarray,
    acc: np.ndarray,
) -> tuple[int, int]:
    """Advance z in place over steps k_start..k_stop-1 (t_k = k dt).

    Returns (status, k): k is the number of completed steps. On divergence (a non-finite
    component, or one beyond ``bound``) z holds the offending state, reached at t = k dt.
    """
    nz = z.shape[0]
    for k in range(k_start, k_stop):
        t = k * dt
        observe(k, t, z, m, centers, terms, phi, dphi, K, record_every, ss_from, rec, acc)
        for s in range(1, N_STAGES):
            stage_state(z, dt, K, s, zs)
            closed_loop_rhs(t + RK4_C[s] * dt, zs, m, centers, terms, phi, K[s])
        combine(z, dt, K, z)
        for i in range(nz):
            if not (abs(z[i]) <= bound):  # also catches NaN
                return DIVERGED, k + 1
    return OK, k_stop


@dataclass
class LoopSystem:
    """The closed loop with its arrays and scratch space: ``rhs`` for any integrator, ``run``."""

    model: LoopModel
    net: Network
    ref: Reference
    z0: np.ndarray
    phi: np.ndarray = field(init=False)
    dphi: np.ndarray = field(init=False)
    K: np.ndarray = field(init=False)
    zs: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        nb = n_basis(self.net)
        nz = state_size(nb)
        self.phi, self.dphi = np.zeros(nb), np.zeros((nb, N_INPUTS))
        self.K, self.zs = np.zeros((N_STAGES, nz)), np.zeros(nz)

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        """dz/dt as a new array (for solve_ivp and tests)."""
        dz = np.empty_like(self.z0)
        closed_loop_rhs(
            float(t),
            np.ascontiguousarray(z, dtype=np.float64),
            self.model,
            self.net.centers,
            self.ref.terms,
            self.phi,
            dz,
        )
        return dz

    def outputs(self, t: float, z: np.ndarray) -> dict[str, float]:
        """Named intermediates of the control law at (t, z)."""
        dz = np.empty_like(self.z0)
        z = np.ascontiguousarray(z, dtype=np.float64)
        out = closed_loop_rhs(
            float(t), z, self.model, self.net.centers, self.ref.terms, self.phi, dz
        )
        names = ("tau", "e1", "e2", "e3", "e4", "x2d", "x3d", "x4d", "Delta1", "eps1", "q_ld")
        d = dict(zip(names, out, strict=False))
        E1_true, Delta2, eps2, E2bar = lumped_unknowns(
            z, dz, self.model, self.net.centers, self.phi, self.dphi
        )
        d |= {"E1_hat": out[11], "Delta2_hat": out[12], "E2bar_hat": out[13]}
        d |= {"E1_true": E1_true, "Delta2_true": Delta2, "eps2_true": eps2, "E2bar_true": E2bar}
        return d

    def observe(self, k, t, z, every, ss_from, rec, acc) -> None:
        observe(
            k,
            t,
            z,
            self.model,
            self.net.centers,
            self.ref.terms,
            self.phi,
            self.dphi,
            self.K,
            every,
            ss_from,
            rec,
            acc,
        )

    def run(self, z, k_start, k_stop, dt, every, ss_from, bound, rec, acc) -> tuple[int, int]:
        return run_steps(
            z,
            k_start,
            k_stop,
            dt,
            self.model,
            self.net.centers,
            self.ref.terms,
            self.phi,
            self.dphi,
            self.K,
            self.zs,
            every,
            ss_from,
            bound,
            rec,
            acc,
        )
