"""Controllers of the n-link chain (``fjm_cli.plants.chain``), as parts of its loop.

The interface is that of ``fjm_cli.controllers`` with per-joint arrays:

- ``chain_control(c, z, xm, R, dz, tau_cmd)``: the commanded torques tau_cmd[i] from the
  measured state xm (4n,) and the reference derivatives R[i, 0:5] of each joint; writes the
  rates of the controller's states z[4n:] into dz[4n:].
- ``chain_record(c, z, dz, xm, R, links, tau, d_link, d_motor, rec, row, col)``: signal s of
  joint i into rec[row, col + s n + i]; ``links`` holds the true link parameters.

Kinds:

- ``NoChainCtl``: tau = 0.
- ``NeuralChainCtl``: the paper's design per joint, decentralised: joint i runs the
  single-link law (``controllers.neural_joint``) on its own four states, with its own
  networks, and the coupling is left to them.
- ``ModelNeuralChainCtl``: the single-link model-neural design per joint, whose known part
  is the nominal rigid-body model of the whole chain (docs/chain.md).
- ``PDChainCtl``: gravity-compensated motor PD with rigid-model feed-forward:
  theta_d = q_d + K^-1 (M(q_d) q_d'' + C(q_d, q_d') q_d' + g(q_d)),
  tau = J theta_d'' + K (theta_d - q_d) + kp (theta_d - theta) + kd (theta_d' - theta'),
  with theta_d' and theta_d'' exact (second-order jets of the inverse dynamics).

Nothing here may allocate (the loop is compiled without NRT).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba.extending import overload

from fjm_cli.controllers import (
    MODEL_NEURAL_SIGNALS,
    NEURAL_SIGNALS,
    PD_SIGNALS,
    NeuralCtl,
    model_neural_rates,
    model_neural_steps,
    neural_joint,
    neural_record_joint,
)
from fjm_cli.controllers.backstepping import Gains
from fjm_cli.controllers.common import dot_at, norm_at
from fjm_cli.core.approximators import N_INPUTS, basis
from fjm_cli.core.jit import jit, jit_inline, jit_loop
from fjm_cli.core.trig import fsin, fsin_ir, fsincos_ir
from fjm_cli.plants import chain as ch


class NoChainCtl(NamedTuple):
    n: int


class NeuralChainCtl(NamedTuple):
    """The paper's controller on every joint. State per joint: W1, W2, W3, alpha_hat."""

    base: NeuralCtl  # the law and the networks, the same for every joint
    n: int
    xj: np.ndarray  # scratch (4,): one joint's measured state


class PDChainCtl(NamedTuple):
    kp: float  # [N m/rad]
    kd: float  # [N m s/rad]
    n: int
    links: np.ndarray  # (6, n) the nominal links
    gravity: float
    mu: np.ndarray  # (n, n) of the nominal links
    beta: np.ndarray  # (n,)
    jets: np.ndarray  # scratch (4, n, 3): jets of phi, phi', phi'' and of the torque
    out: np.ndarray  # scratch (n, 3): theta_d, theta_d', tau_ff
    tau: np.ndarray  # scratch (n,)


class JointLaw(NamedTuple):
    """The model-neural law's values per joint (``model_neural_chain_law``), each (n,)."""

    tau: np.ndarray  # the commanded torque
    v: np.ndarray  # the motor acceleration the law asks for
    n1: np.ndarray  # the link-side network's output
    n2: np.ndarray  # the motor-side network's output
    pp: np.ndarray  # phi' phi
    e2: np.ndarray
    e4: np.ndarray
    e3: np.ndarray
    x2d: np.ndarray
    X3d: np.ndarray
    X4d: np.ndarray
    dX3d: np.ndarray  # the known parts of the derivatives of X3d and X4d
    dX4d: np.ndarray
    a_hat: np.ndarray  # the link acceleration estimate A + f1_hat
    ddf1: np.ndarray  # the link residual filter's second derivative
    df2: np.ndarray  # the motor residual filter's derivative
    A: np.ndarray  # the known part of the link acceleration
    in1: np.ndarray  # the link residual filter's input n1 + (a0 - A)

    @classmethod
    def zeros(cls, n: int) -> JointLaw:
        return cls(*(np.zeros(n) for _ in cls._fields))


class ModelNeuralChainCtl(NamedTuple):
    """Per joint: W1, W2 (nb each), the filters (f1, df1), f2 and J_hat."""

    gains: Gains
    n: int
    nominal: ch.ChainParams
    work: ch.ChainWork  # scratch of the nominal model
    D0: np.ndarray  # (n,) M_ii(0) of the nominal model [kg m^2]
    gb: np.ndarray  # (n,) g beta_j of the nominal model [N m]
    net_kind: int
    order: int
    width: float
    nb: int
    centers: np.ndarray
    scales: np.ndarray  # (4,)
    gamma1: float
    gamma2: float
    sigma: float
    tf: float
    adapt_J: bool
    J_gain: float
    J_min: float
    J_max: float
    u: np.ndarray  # scratch (4,)
    phi: np.ndarray  # scratch (n, nb): each joint's basis
    zero: np.ndarray  # (n,) zeros: no torque in the nominal model's prediction
    a0: np.ndarray  # scratch (4n,): the nominal model's rates
    law: JointLaw  # scratch: the law's values per joint (model_neural_chain_law)
    frozen: bool  # the weights keep their initial values


NEURAL_BLOCK = 3  # networks per joint (plus alpha_hat)


def state_size(c: NamedTuple) -> int:
    """Length of the controller's share of the closed-loop state."""
    if isinstance(c, NeuralChainCtl):
        return c.n * (3 * c.base.nb + 1)
    if isinstance(c, ModelNeuralChainCtl):
        return c.n * (2 * c.nb + 4)
    return 0


def signals(c: NamedTuple) -> tuple[tuple[str, str], ...]:
    """The controller's per-joint signals (name, unit), in record order."""
    return {
        NeuralChainCtl: NEURAL_SIGNALS,
        ModelNeuralChainCtl: MODEL_NEURAL_SIGNALS,
        PDChainCtl: PD_SIGNALS,
        NoChainCtl: (),
    }[type(c)]


def _joint_ref(R: np.ndarray, i: int) -> tuple[float, float, float, float, float]:
    return R[i, 0], R[i, 1], R[i, 2], R[i, 3], R[i, 4]


joint_ref = jit(_joint_ref)


# ----------------------------------------------------------------------------------- none
@jit_inline
def none_chain_control(c: NoChainCtl, z, xm, R, dz, tau_cmd) -> None:
    for i in range(c.n):
        tau_cmd[i] = 0.0


@jit
def none_chain_record(c: NoChainCtl, z, dz, xm, R, links, tau, dl, dm, rec, row, col) -> None:
    pass


# --------------------------------------------------------------------------------- neural
@jit_inline
def neural_chain_control(c: NeuralChainCtl, z, xm, R, dz, tau_cmd) -> None:
    n, size = c.n, 3 * c.base.nb + 1
    for i in range(n):
        for j in range(N_INPUTS):
            c.xj[j] = xm[4 * i + j]
        tau_cmd[i] = neural_joint(c.base, z, 4 * n + i * size, c.xj, joint_ref(R, i), dz)


@jit
def neural_chain_record(c: NeuralChainCtl, z, dz, xm, R, links, tau, dl, dm, rec, row, col):
    """E1 and E2 of joint i are its true link and motor accelerations less x3 and alpha tau:
    what its networks would have to learn, the coupling and the disturbances included."""
    n, size = c.n, 3 * c.base.nb + 1
    for i in range(n):
        for j in range(N_INPUTS):
            c.xj[j] = xm[4 * i + j]
        E1_true = dz[4 * i + 1] - z[4 * i + 2]
        E2_true = dz[4 * i + 3] - tau[i] / links[ch.MOTOR_INERTIA, i]
        o = 4 * n + i * size
        r = joint_ref(R, i)
        neural_record_joint(
            c.base, z, o, dz, 4 * i, c.xj, r, E1_true, E2_true, rec, row, col + i, n
        )


# ------------------------------------------------------------------------------------- pd
@jit
def jet_mul(a0, a1, a2, b0, b1, b2) -> tuple[float, float, float]:
    """(a b, (a b)', (a b)'') from the jets (a, a', a'') and (b, b', b'')."""
    return a0 * b0, a1 * b0 + a0 * b1, a2 * b0 + 2.0 * a1 * b1 + a0 * b2


@jit
def jet_sincos(a0, a1, a2) -> tuple[float, float, float, float, float, float]:
    """The jets of sin a and cos a."""
    s, c = np.sin(a0), np.cos(a0)
    return s, c * a1, c * a2 - s * a1 * a1, c, -s * a1, -s * a2 - c * a1 * a1


@jit_inline
def inverse_dynamics_jets(links, gravity, mu, beta, R, jets) -> None:
    """jets[3, a] = the jet (tau, tau', tau'') of the rigid inverse dynamics
    tau = M(q) q'' + C(q, q') q' + g(q) along q = q_d(t) (R[i, 0:5] its derivatives), in the
    absolute angles of ``fjm_cli.plants.chain`` (jets[0..2]: those of phi, phi', phi'')."""
    n = links.shape[1]
    for d in range(3):
        s0 = s1 = s2 = 0.0
        for i in range(n):
            s0 += R[i, d]
            s1 += R[i, d + 1]
            s2 += R[i, d + 2]
            jets[d, i, 0], jets[d, i, 1], jets[d, i, 2] = s0, s1, s2
    P, V, A = jets[0], jets[1], jets[2]
    acc0 = acc1 = acc2 = 0.0
    for j in range(n - 1, -1, -1):
        sj = jet_sincos(P[j, 0], P[j, 1], P[j, 2])
        g = gravity * beta[j]
        t0 = g * sj[0] + links[ch.INERTIA, j] * A[j, 0]
        t1 = g * sj[1] + links[ch.INERTIA, j] * A[j, 1]
        t2 = g * sj[2] + links[ch.INERTIA, j] * A[j, 2]
        for k in range(n):
            sc = jet_sincos(P[j, 0] - P[k, 0], P[j, 1] - P[k, 1], P[j, 2] - P[k, 2])
            ca = jet_mul(sc[3], sc[4], sc[5], A[k, 0], A[k, 1], A[k, 2])
            v2 = jet_mul(V[k, 0], V[k, 1], V[k, 2], V[k, 0], V[k, 1], V[k, 2])
            sv = jet_mul(sc[0], sc[1], sc[2], v2[0], v2[1], v2[2])
            t0 += mu[j, k] * (ca[0] + sv[0])
            t1 += mu[j, k] * (ca[1] + sv[1])
            t2 += mu[j, k] * (ca[2] + sv[2])
        acc0 += t0
        acc1 += t1
        acc2 += t2
        jets[3, j, 0], jets[3, j, 1], jets[3, j, 2] = acc0, acc1, acc2


@jit_loop
def pd_chain_law(c: PDChainCtl, xm, R, tau_cmd) -> None:
    """tau_cmd and c.out = (theta_d, theta_d', tau_ff) per joint (module docstring)."""
    inverse_dynamics_jets(c.links, c.gravity, c.mu, c.beta, R, c.jets)
    T = c.jets[3]
    for i in range(c.n):
        k, J = c.links[ch.STIFFNESS, i], c.links[ch.MOTOR_INERTIA, i]
        th = R[i, 0] + T[i, 0] / k
        th1 = R[i, 1] + T[i, 1] / k
        th2 = R[i, 2] + T[i, 2] / k
        tau_ff = J * th2 - k * (R[i, 0] - th)
        tau_cmd[i] = tau_ff + c.kp * (th - xm[4 * i + 2]) + c.kd * (th1 - xm[4 * i + 3])
        c.out[i, 0], c.out[i, 1], c.out[i, 2] = th, th1, tau_ff


@jit_inline
def pd_chain_control(c: PDChainCtl, z, xm, R, dz, tau_cmd) -> None:
    pd_chain_law(c, xm, R, tau_cmd)


@jit
def pd_chain_record(c: PDChainCtl, z, dz, xm, R, links, tau, dl, dm, rec, row, col) -> None:
    pd_chain_law(c, xm, R, c.tau)
    n = c.n
    for i in range(n):
        for s in range(3):
            rec[row, col + s * n + i] = c.out[i, s]


# --------------------------------------------------------------------------- model-neural


@jit_loop
def model_neural_chain_law(c: ModelNeuralChainCtl, z, xm, R) -> None:
    """c.law[i] for every joint. Joint i treats A_i = b0_i (theta_i - q_i) - G_i(q)/D0_i as
    the known part of its link acceleration (b0_i = k_i/D0_i, G the nominal gravity torques,
    whose time derivatives are exact) and filters n1_i + (a0_i - A_i) into f1_hat, where
    a0 = M0(q)^-1 (K (theta - q) - C0 q' - G0) is the nominal chain's link acceleration: the
    coupling through M and C reaches the law through the filter, not differentiated. The
    rest is the single-link model-neural law's steps (``controllers.model_neural_steps``),
    with G_i/D0_i and its derivatives in place of c0 sin x1 and its derivatives."""
    n, nb = c.n, c.nb
    L = c.law
    w = c.work
    # the nominal model's link accelerations at the measured state (no torque needed for them)
    ch.chain_rhs(xm, c.zero, c.zero, c.zero, c.nominal, w, c.a0, False)
    ch.absolute(xm, w.phi, w.dphi)
    size = 2 * nb + 4
    for i in range(n):
        o = 4 * n + i * size
        for j in range(N_INPUTS):
            c.u[j] = np.tanh(xm[4 * i + j] / c.scales[j])
        basis(c.u, c.net_kind, c.order, c.centers, c.width, c.phi[i])
        pp = 0.0
        for j in range(nb):
            pp += c.phi[i, j] * c.phi[i, j]
        G = 0.0
        for j in range(i, n):
            G += c.gb[j] * fsin_ir(w.phi[j])
        b0 = c.nominal.links[ch.STIFFNESS, i] / c.D0[i]
        A = b0 * (xm[4 * i + 2] - xm[4 * i]) - G / c.D0[i]
        L.n1[i] = dot_at(z, o, c.phi[i])
        L.n2[i] = dot_at(z, o + nb, c.phi[i])
        L.pp[i] = pp
        L.A[i] = A
        L.in1[i] = L.n1[i] + (c.a0[4 * i + 1] - A)
        L.a_hat[i] = A + z[o + 2 * nb]
    tf = c.tf
    for i in range(n):
        o = 4 * n + i * size
        f1, df1, f2, J_hat = z[o + 2 * nb], z[o + 2 * nb + 1], z[o + 2 * nb + 2], z[o + 2 * nb + 3]
        ddf1 = (L.in1[i] - f1 - 2.0 * tf * df1) / (tf * tf)  # both poles at -1/tf
        df2 = (L.n2[i] - f2) / tf
        g0 = g1 = g2 = 0.0  # G_i/D0_i and its first two time derivatives
        ddphi = 0.0
        for j in range(n):
            ddphi += L.a_hat[j]
            if j >= i:
                s, cs = fsincos_ir(w.phi[j])
                g0 += c.gb[j] * s
                g1 += c.gb[j] * cs * w.dphi[j]
                g2 += c.gb[j] * (cs * ddphi - s * w.dphi[j] * w.dphi[j])
        g0, g1, g2 = g0 / c.D0[i], g1 / c.D0[i], g2 / c.D0[i]
        b0 = c.nominal.links[ch.STIFFNESS, i] / c.D0[i]
        x1, x2, x3, x4 = xm[4 * i], xm[4 * i + 1], xm[4 * i + 2], xm[4 * i + 3]
        v, e2, e3, e4, x2d, X3d, X4d, dX3d, dX4d = model_neural_steps(
            x1, x2, x3, x4, joint_ref(R, i), c.gains, b0, L.a_hat[i], g0, g1, g2, f1, df1,
            ddf1, f2,
        )  # fmt: skip
        J_used = J_hat if c.adapt_J else c.nominal.links[ch.MOTOR_INERTIA, i]
        L.tau[i] = J_used * v - c.nominal.links[ch.STIFFNESS, i] * (x1 - x3)
        L.v[i], L.e2[i], L.e4[i], L.e3[i] = v, e2, e4, e3
        L.x2d[i], L.X3d[i], L.X4d[i] = x2d, X3d, X4d
        L.dX3d[i], L.dX4d[i], L.ddf1[i], L.df2[i] = dX3d, dX4d, ddf1, df2


@jit_inline
def model_neural_chain_control(c: ModelNeuralChainCtl, z, xm, R, dz, tau_cmd) -> None:
    model_neural_chain_law(c, z, xm, R)
    n, nb = c.n, c.nb
    L = c.law
    size = 2 * nb + 4
    for i in range(n):
        model_neural_rates(
            c, z, dz, 4 * n + i * size, c.phi[i], L.pp[i], L.e2[i], L.e4[i],
            L.v[i], L.ddf1[i], L.df2[i],
        )  # fmt: skip
        tau_cmd[i] = L.tau[i]


@jit
def model_neural_chain_record(
    c: ModelNeuralChainCtl, z, dz, xm, R, links, tau, dl, dm, rec, row, col
):
    """The single link's MODEL_NEURAL_SIGNALS per joint; f1_true and f2_true from the true
    accelerations dz (coupling and disturbances included)."""
    model_neural_chain_law(c, z, xm, R)
    n, nb = c.n, c.nb
    L = c.law
    size = 2 * nb + 4
    for i in range(n):
        o = 4 * n + i * size
        f = o + 2 * nb
        b0 = c.nominal.links[ch.STIFFNESS, i] / c.D0[i]
        J_used = z[f + 3] if c.adapt_J else c.nominal.links[ch.MOTOR_INERTIA, i]
        G = 0.0
        phi_abs = 0.0
        for j in range(n):  # G_i at the true state
            phi_abs += z[4 * j]
            if j >= i:
                G += c.gb[j] * fsin(phi_abs)  # compiled once: the record is not hot
        A_true = b0 * (z[4 * i + 2] - z[4 * i]) - G / c.D0[i]
        f1_true = dz[4 * i + 1] - A_true
        k0 = c.nominal.links[ch.STIFFNESS, i]
        f2_true = b0 * (dz[4 * i + 3] - (k0 * (z[4 * i] - z[4 * i + 2]) + tau[i]) / J_used)
        vals = (
            L.e2[i], L.e3[i], L.e4[i], L.x2d[i], L.X3d[i], L.X4d[i],
            L.dX3d[i], L.dX4d[i], L.a_hat[i], L.n1[i], z[f], f1_true, L.n2[i],
            z[f + 2], f2_true, L.v[i], J_used, norm_at(z, o, nb), norm_at(z, o + nb, nb),
        )  # fmt: skip
        for s in range(len(vals)):
            rec[row, col + s * n + i] = vals[s]


# ------------------------------------------------------------------------- the dispatch
_CONTROL = {
    NoChainCtl: none_chain_control,
    NeuralChainCtl: neural_chain_control,
    PDChainCtl: pd_chain_control,
    ModelNeuralChainCtl: model_neural_chain_control,
}
_RECORD = {
    NoChainCtl: none_chain_record,
    NeuralChainCtl: neural_chain_record,
    PDChainCtl: pd_chain_record,
    ModelNeuralChainCtl: model_neural_chain_record,
}


def chain_control(c, z, xm, R, dz, tau_cmd):
    """The commanded torques into tau_cmd; writes the controller's state rates."""
    _CONTROL[type(c)](c, z, xm, R, dz, tau_cmd)


def chain_record(c, z, dz, xm, R, links, tau, d_link, d_motor, rec, row, col):
    _RECORD[type(c)](c, z, dz, xm, R, links, tau, d_link, d_motor, rec, row, col)


def _kind(c) -> type:
    cls = getattr(c, "instance_class", None)
    if cls not in _CONTROL:
        raise TypeError(f"not a chain controller: {c}")
    return cls


@overload(chain_control, inline="always")
def _control_impl(c, z, xm, R, dz, tau_cmd):
    fn = _CONTROL[_kind(c)]

    def impl(c, z, xm, R, dz, tau_cmd):
        fn(c, z, xm, R, dz, tau_cmd)

    return impl


@overload(chain_record, inline="always")
def _record_impl(c, z, dz, xm, R, links, tau, d_link, d_motor, rec, row, col):
    fn = _RECORD[_kind(c)]

    def impl(c, z, dz, xm, R, links, tau, d_link, d_motor, rec, row, col):
        fn(c, z, dz, xm, R, links, tau, d_link, d_motor, rec, row, col)

    return impl
