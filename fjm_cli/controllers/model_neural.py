"""Nominal-model backstepping with filtered neural residuals (``reference/robustness.md``),
derived in the README.

Nothing here may allocate (the loop is compiled without NRT, see ``fjm_cli.core.jit``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fjm_cli.controllers.backstepping import (
    Gains,
)
from fjm_cli.controllers.common import dot_at, norm_at
from fjm_cli.controllers.dispatch import register
from fjm_cli.core.approximators import N_INPUTS, basis
from fjm_cli.core.jit import jit, jit_inline


class ModelNeuralCtl(NamedTuple):
    """Nominal-model backstepping with neural residuals. State: W1, W2 (nb each), the link
    residual's second-order filter (f1, df1), the motor residual's first-order filter f2,
    and J_hat. The link residual f1 is in link-acceleration units (it enters de2/dt), the
    motor residual f2 in the units of the e4 equation, b0 times a motor acceleration."""

    gains: Gains
    b0: float  # k0/D0 [1/s^2]
    c0: float  # m0 g l0/D0 [1/s^2]
    k0: float  # [N m/rad]
    J0: float  # [kg m^2]
    net_kind: int
    order: int
    width: float
    nb: int
    centers: np.ndarray  # RBF centres in the scaled input space
    scales: np.ndarray  # s_i of the inputs tanh(x_i / s_i) (4,)
    gamma1: float  # link-side network
    gamma2: float  # motor-side network
    sigma: float  # sigma-modification
    tf: float  # filter time constant [s]
    adapt_J: bool
    J_gain: float
    J_min: float
    J_max: float
    u: np.ndarray  # scratch (4,): the scaled inputs
    phi: np.ndarray  # scratch (nb,)


MODEL_NEURAL_SIGNALS: tuple[tuple[str, str], ...] = (
    ("e2", "rad/s"), ("e3", "rad/s^2"), ("e4", "rad/s^3"), ("x2d", "rad/s"),
    ("X3d", "rad/s^2"), ("X4d", "rad/s^3"), ("dX3d_known", "rad/s^3"),
    ("dX4d_known", "rad/s^4"), ("a_hat", "rad/s^2"), ("f1_net", "rad/s^2"),
    ("f1_hat", "rad/s^2"), ("f1_true", "rad/s^2"), ("f2_net", "rad/s^4"),
    ("f2_hat", "rad/s^4"), ("f2_true", "rad/s^4"), ("v", "rad/s^2"), ("J_hat", "kg m^2"),
    ("W1_norm", "1"), ("W2_norm", "1"),
)  # fmt: skip


@jit_inline
def model_neural_steps(
    x1, x2, x3, x4, r, g: Gains, b0, a_hat, g0, g1, g2, f1, df1, ddf1, f2
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """The four steps of the model-neural law (README) for one joint whose known link
    acceleration is b0 (x3 - x1) - g0, with g1, g2 the first two time derivatives of g0
    (along a_hat), f1, df1, ddf1 the link residual's filter and f2 the motor residual's.
    Returns (v, e2, e3, e4, x2d, X3d, X4d, dX3d_known, dX4d_known)."""
    k1, k2, k3, k4 = g.k1, g.k2, g.k3, g.k4
    e1 = x1 - r[0]
    x2d = r[1] - k1 * e1
    e2 = x2 - x2d
    x2d_dot = r[2] - k1 * (x2 - r[1])
    X3d = b0 * r[0] + g0 - f1 + x2d_dot - k2 * e2 - e1
    e3 = b0 * x3 - X3d
    dx2d_dot = r[3] - k1 * (a_hat - r[2])
    de1 = x2 - r[1]
    de2 = a_hat - x2d_dot
    dX3d = b0 * r[1] + g1 - df1 + dx2d_dot - k2 * de2 - de1
    X4d = dX3d - k3 * e3 - e2
    e4 = b0 * x4 - X4d
    da_hat = b0 * (x4 - x2) - g1 + df1
    ddx2d_dot = r[4] - k1 * (da_hat - r[3])
    dde2 = da_hat - dx2d_dot
    dde1 = a_hat - r[2]
    d_dX3d = b0 * r[2] + g2 - ddf1 + ddx2d_dot - k2 * dde2 - dde1
    de3 = b0 * x4 - dX3d
    dX4d = d_dX3d - k3 * de3 - de2
    v = (dX4d - k4 * e4 - e3 - f2) / b0  # the motor acceleration asked for [rad/s^2]
    return v, e2, e3, e4, x2d, X3d, X4d, dX3d, dX4d


class ModelNeuralLaw(NamedTuple):
    """What ``model_neural_law`` gives: the torque and the law's intermediate values."""

    tau: float
    v: float  # the motor acceleration the law asks for
    n1: float  # the link-side network's output
    n2: float  # the motor-side network's output
    pp: float  # phi' phi
    e2: float
    e4: float
    e3: float
    x2d: float
    X3d: float
    X4d: float
    dX3d: float  # the known parts of the derivatives of X3d and X4d
    dX4d: float
    a_hat: float  # the link acceleration estimate
    ddf1: float  # the link residual filter's second derivative
    df2: float  # the motor residual filter's derivative


@jit
def model_neural_law(c: ModelNeuralCtl, z, xm, r) -> ModelNeuralLaw:
    """The nominal-model backstepping (README, "model-neural"). With A(x) = b0 (x3 - x1)
    - c0 sin x1 the nominal link acceleration and f1_hat the filtered link residual,
    a_hat = A + f1_hat estimates the link acceleration. Steps:
      e1 = x1 - q_ld, x2d = q_ld' - k1 e1, e2 = x2 - x2d;
      X3d = b0 q_ld + c0 sin x1 - f1_hat + x2d' - k2 e2 - e1, e3 = b0 x3 - X3d
        (the spring stays: de2/dt = e3 - k2 e2 - (1 + b0) e1 + f1 - f1_hat);
      X4d = dX3d_known - k3 e3 - e2, e4 = b0 x4 - X4d;
      v = (dX4d_known - k4 e4 - e3 - f2_hat)/b0, tau = J_hat v - k0 (x1 - x3),
    where the known derivatives use a_hat for dx2/dt and the filter states for the
    derivatives of f1_hat, so no network is differentiated.

    Returns a ``ModelNeuralLaw``; c.phi holds phi(u)."""
    g = c.gains
    b0, c0 = c.b0, c.c0
    nb = c.nb
    o = 4 + 2 * nb
    for i in range(N_INPUTS):
        c.u[i] = np.tanh(xm[i] / c.scales[i])
    basis(c.u, c.net_kind, c.order, c.centers, c.width, c.phi)
    n1 = dot_at(z, 4, c.phi)
    n2 = dot_at(z, 4 + nb, c.phi)
    pp = 0.0
    for j in range(nb):
        pp += c.phi[j] * c.phi[j]
    f1, df1, f2, J_hat = z[o], z[o + 1], z[o + 2], z[o + 3]
    tf = c.tf
    ddf1 = (n1 - f1 - 2.0 * tf * df1) / (tf * tf)  # critically damped, both poles at -1/tf
    df2 = (n2 - f2) / tf
    x1, x2, x3, x4 = xm[0], xm[1], xm[2], xm[3]
    s1, c1 = np.sin(x1), np.cos(x1)
    g0 = c0 * s1  # the known gravity part of the link acceleration, and its derivatives
    a_hat = b0 * (x3 - x1) - g0 + f1
    g1 = c0 * c1 * x2
    g2 = c0 * (c1 * a_hat - s1 * x2 * x2)
    v, e2, e3, e4, x2d, X3d, X4d, dX3d, dX4d = model_neural_steps(
        x1, x2, x3, x4, r, g, b0, a_hat, g0, g1, g2, f1, df1, ddf1, f2
    )
    J_used = J_hat if c.adapt_J else c.J0
    tau = J_used * v - c.k0 * (x1 - x3)
    return ModelNeuralLaw(
        tau, v, n1, n2, pp, e2, e4, e3, x2d, X3d, X4d, dX3d, dX4d, a_hat, ddf1, df2
    )


@jit
def inertia_rate(c: ModelNeuralCtl, J_hat: float, e4: float, v: float) -> float:
    """dJ_hat/dt = -gain e4 v, projected onto [J_min, J_max]; 0 without adaptation."""
    if not c.adapt_J:
        return 0.0
    rate = -c.J_gain * e4 * v
    if (J_hat <= c.J_min and rate < 0.0) or (J_hat >= c.J_max and rate > 0.0):
        return 0.0
    return rate


@jit_inline
def model_neural_control(c: ModelNeuralCtl, z, xm, r, dz) -> float:
    law = model_neural_law(c, z, xm, r)
    model_neural_rates(c, z, dz, 4, c.phi, law.pp, law.e2, law.e4, law.v, law.ddf1, law.df2)
    return law.tau


@jit_inline
def model_neural_rates(c, z, dz, o: int, phi, pp, e2, e4, v, ddf1, df2) -> None:
    """The rates of one joint's model-neural states, from z[o]: W1, W2 (nb each), the filters
    (f1, df1), f2, and J_hat. ``c`` is a model-neural controller of either plant."""
    nb = c.nb
    norm = 1.0 / (1.0 + pp)
    for j in range(nb):  # dW/dt = Gamma (phi e / (1 + phi'phi) - sigma W)
        dz[o + j] = c.gamma1 * (phi[j] * e2 * norm - c.sigma * z[o + j])
        dz[o + nb + j] = c.gamma2 * (phi[j] * e4 * norm - c.sigma * z[o + nb + j])
    f = o + 2 * nb
    dz[f] = z[f + 1]
    dz[f + 1] = ddf1
    dz[f + 2] = df2
    dz[f + 3] = inertia_rate(c, z[f + 3], e4, v)


@jit
def model_neural_record(c: ModelNeuralCtl, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col):
    nb = c.nb
    o = 4 + 2 * nb
    law = model_neural_law(c, z, xm, r)
    x1, x3 = z[0], z[2]
    # the residuals the networks should learn, from the true plant (eq. 1) and its model
    a_true = (
        d_link - p.mass * p.gravity * p.com_distance * np.sin(x1) - p.stiffness * (x1 - x3)
    ) / p.link_inertia
    f1_true = a_true - (c.b0 * (x3 - x1) - c.c0 * np.sin(x1))
    J_used = z[o + 3] if c.adapt_J else c.J0
    dx4_true = (p.stiffness * (x1 - x3) + tau + d_motor) / p.motor_inertia
    f2_true = c.b0 * (dx4_true - (c.k0 * (x1 - x3) + tau) / J_used)  # in e4's units
    vals = (
        law.e2, law.e3, law.e4, law.x2d, law.X3d, law.X4d, law.dX3d, law.dX4d, law.a_hat,
        law.n1, z[o], f1_true, law.n2, z[o + 2], f2_true, law.v, J_used, norm_at(z, 4, nb),
        norm_at(z, 4 + nb, nb),
    )  # fmt: skip
    for j in range(len(vals)):
        rec[row, col + j] = vals[j]


register(
    ModelNeuralCtl,
    model_neural_control,
    model_neural_record,
    MODEL_NEURAL_SIGNALS,
    lambda c: 2 * c.nb + 4,
)
