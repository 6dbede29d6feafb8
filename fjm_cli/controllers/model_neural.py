"""Nominal-model backstepping with filtered neural residuals, derived in docs/controllers.md,
with two ways to learn (``adaptation.law``): ``tracking`` (the weights follow e2 and e4,
sigma-modified) and ``prediction-error`` (docs/controllers.md, "Networks that learn": the
networks are fitted to filtered residuals of the nominal model by least squares with
regularised forgetting), and an optional disturbance observer on the networks' remainder.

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
from fjm_cli.core.approximators import N_INPUTS, basis, reference_basis
from fjm_cli.core.jit import jit, jit_inline
from fjm_cli.core.trig import fsin, fsincos

TRACKING, PREDICTION_ERROR = 0, 1  # adaptation.law
STATE_INPUTS, REFERENCE_INPUTS = 0, 1  # network_inputs


class ModelNeuralCtl(NamedTuple):
    """Nominal-model backstepping with neural residuals. State: W1, W2 (nb each), the link
    residual's second-order filter (f1, df1), the motor residual's first-order filter f2,
    and J_hat; then, with the prediction-error law, its filters (z2, Af, z4, Bf), phif (nb)
    and the covariances P1, P2 (nb x nb each) from z[o_pe]; then, with the observer, its
    states (z2o, Ao, z4o, Bo) from z[o_dob]. The link residual f1 is in link-acceleration
    units (it enters de2/dt), the motor residual f2 in the units of the e4 equation, b0 times
    a motor acceleration. The tracking law's W2 is in e4's units, the prediction-error law's
    in motor-acceleration units (its target y2)."""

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
    learning: int  # TRACKING or PREDICTION_ERROR (adaptation.law)
    frozen: bool  # the weights keep their initial values (the ablation's twin)
    inputs: int  # STATE_INPUTS or REFERENCE_INPUTS
    n_coulomb: int  # reference inputs: the Coulomb-like terms
    v0: float  # their first velocity scale [rad/s]
    ratio: float  # and the ratio between scales
    lam: float  # bandwidth of the learning filters [1/s]
    beta: float  # forgetting rate [1/s]
    p0: float  # covariance bound
    o_pe: int  # index in z of the prediction-error states (0: none)
    observer: bool
    lo: float  # the observer's bandwidth [1/s]
    o_dob: int  # index in z of the observer's states (0: none)
    max_torque: float  # the drive's own limit (inf: none), for the applied torque
    g: np.ndarray  # scratch (nb,): P phif
    row: np.ndarray  # scratch (nb,): a row of P^2


MODEL_NEURAL_SIGNALS: tuple[tuple[str, str], ...] = (
    ("e2", "rad/s"), ("e3", "rad/s^2"), ("e4", "rad/s^3"), ("x2d", "rad/s"),
    ("X3d", "rad/s^2"), ("X4d", "rad/s^3"), ("dX3d_known", "rad/s^3"),
    ("dX4d_known", "rad/s^4"), ("a_hat", "rad/s^2"), ("f1_net", "rad/s^2"),
    ("f1_hat", "rad/s^2"), ("f1_true", "rad/s^2"), ("f2_net", "rad/s^4"),
    ("f2_hat", "rad/s^4"), ("f2_true", "rad/s^4"), ("v", "rad/s^2"), ("J_hat", "kg m^2"),
    ("W1_norm", "1"), ("W2_norm", "1"),
)  # fmt: skip

# The single link's extra signals: the prediction-error targets (0 with the tracking law), the
# observer's estimates (0 without it) and the link residual's estimate before its filter.
LEARNING_SIGNALS: tuple[tuple[str, str], ...] = (
    ("y1", "rad/s^2"), ("y2", "rad/s^2"), ("dob1", "rad/s^2"), ("dob2", "rad/s^2"),
    ("d1_hat", "rad/s^2"),
)  # fmt: skip


@jit_inline
def model_neural_steps(
    x1, x2, x3, x4, r, g: Gains, b0, a_hat, g0, g1, g2, f1, df1, ddf1, f2
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """The four steps of the model-neural law (docs/controllers.md) for one joint whose known link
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
    A: float  # the nominal link acceleration b0 (x3 - x1) - c0 sin x1
    d1_hat: float  # the link residual's estimate (network and observer) before its filter
    n2a: float  # the motor-side network in motor-acceleration units
    dob1: float  # the observer's estimates of the networks' remainders (0: none)
    dob2: float
    J_used: float


@jit
def model_neural_law(c: ModelNeuralCtl, z, xm, r) -> ModelNeuralLaw:
    """The nominal-model backstepping (docs/controllers.md). With A(x) = b0 (x3 - x1)
    - c0 sin x1 the nominal link acceleration and f1_hat the filtered link residual,
    a_hat = A + f1_hat estimates the link acceleration. Steps:
      e1 = x1 - q_ld, x2d = q_ld' - k1 e1, e2 = x2 - x2d;
      X3d = b0 q_ld + c0 sin x1 - f1_hat + x2d' - k2 e2 - e1, e3 = b0 x3 - X3d
        (the spring stays: de2/dt = e3 - k2 e2 - (1 + b0) e1 + f1 - f1_hat);
      X4d = dX3d_known - k3 e3 - e2, e4 = b0 x4 - X4d;
      v = (dX4d_known - k4 e4 - e3 - f2_hat)/b0, tau = J_hat v - k0 (x1 - x3),
    where the known derivatives use a_hat for dx2/dt and the filter states for the
    derivatives of f1_hat, so no network is differentiated.

    The filters' inputs: the link network n1 and the motor network (in e4's units), plus,
    with the observer, its estimates of their remainders (``observer_rates``).

    Returns a ``ModelNeuralLaw``; c.phi holds phi."""
    g = c.gains
    b0, c0 = c.b0, c.c0
    nb = c.nb
    o = 4 + 2 * nb
    if c.inputs == REFERENCE_INPUTS:
        reference_basis(
            r, c.net_kind, c.order, c.centers, c.width, c.scales, c.n_coulomb, c.v0, c.ratio,
            c.phi,
        )  # fmt: skip
    else:
        for i in range(N_INPUTS):
            c.u[i] = np.tanh(xm[i] / c.scales[i])
        basis(c.u, c.net_kind, c.order, c.centers, c.width, c.phi)
    n1 = dot_at(z, 4, c.phi)
    n2 = dot_at(z, 4 + nb, c.phi)
    pp = 0.0
    for j in range(nb):
        pp += c.phi[j] * c.phi[j]
    f1, df1, f2, J_hat = z[o], z[o + 1], z[o + 2], z[o + 3]
    x1, x2, x3, x4 = xm[0], xm[1], xm[2], xm[3]
    s1, c1 = fsincos(x1)
    A = b0 * (x3 - x1) - c0 * s1
    # the filters' inputs: n1 and n2 as they are for the tracking law (its bits unchanged)
    in1, in2 = n1, n2
    n2a = n2 if c.learning == PREDICTION_ERROR else n2 / b0
    if c.learning == PREDICTION_ERROR:
        in2 = b0 * n2
    dob1 = dob2 = 0.0
    if c.observer:  # E = N + lo (x - zo) - Ao: the filtered remainder (learning.md)
        ob = c.o_dob
        dob1 = c.lo * (x2 - z[ob]) - z[ob + 1]
        dob2 = c.lo * (x4 - z[ob + 2]) - z[ob + 3]
        in1 += dob1
        in2 += b0 * dob2
    tf = c.tf
    ddf1 = (in1 - f1 - 2.0 * tf * df1) / (tf * tf)  # critically damped, both poles at -1/tf
    df2 = (in2 - f2) / tf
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
        tau, v, n1, n2, pp, e2, e4, e3, x2d, X3d, X4d, dX3d, dX4d, a_hat, ddf1, df2, A, in1,
        n2a, dob1, dob2, J_used,
    )  # fmt: skip


@jit
def inertia_rate(c: ModelNeuralCtl, J_hat: float, e4: float, v: float) -> float:
    """dJ_hat/dt = -gain e4 v, projected onto [J_min, J_max]; 0 without adaptation."""
    if not c.adapt_J:
        return 0.0
    rate = -c.J_gain * e4 * v
    if (J_hat <= c.J_min and rate < 0.0) or (J_hat >= c.J_max and rate > 0.0):
        return 0.0
    return rate


@jit
def applied_accelerations(c: ModelNeuralCtl, law: ModelNeuralLaw, xm) -> tuple[float, float]:
    """(A, B): the nominal model's link and motor accelerations, B = (k0 (x1 - x3) +
    sat(tau)) / J with the torque the drive applies (its own limit: the targets must not
    see a shortfall the controller itself caused)."""
    tau = min(c.max_torque, max(-c.max_torque, law.tau))
    return law.A, (c.k0 * (xm[0] - xm[2]) + tau) / law.J_used


@jit
def learning_targets(c: ModelNeuralCtl, z, xm, law: ModelNeuralLaw) -> tuple[float, float]:
    """(y1, y2) = (lam (x2 - z2) - Af, lam (x4 - z4) - Bf): the residuals d1, d2 of
    x2' = A + d1 and x4' = B + d2 through lam / (s + lam), without differentiating x."""
    o = c.o_pe
    return c.lam * (xm[1] - z[o]) - z[o + 1], c.lam * (xm[3] - z[o + 2]) - z[o + 3]


@jit
def prediction_error_rates(c: ModelNeuralCtl, z, dz, xm, law: ModelNeuralLaw) -> None:
    """The prediction-error law (docs/controllers.md, "Networks that learn"), for i = 1, 2:
    eps_i = W_i' phif - y_i, m^2 = 1 + phif' phif, dW_i/dt = -P_i phif eps_i / m^2,
    dP_i/dt = beta (P_i - P_i^2 / p0) - P_i phif phif' P_i / m^2, and the filters
    z2, Af, z4, Bf, phif (all lam / (s + lam)). P_i stays symmetric to the bit: P(0) = p0 I
    and dP/dt's upper triangle is computed and mirrored (the lower one would be the same
    products summed in the same order, so the bits are those of the full product)."""
    nb, lam, o = c.nb, c.lam, c.o_pe
    A, B = applied_accelerations(c, law, xm)
    y1, y2 = learning_targets(c, z, xm, law)
    dz[o] = lam * (xm[1] - z[o])
    dz[o + 1] = lam * (A - z[o + 1])
    dz[o + 2] = lam * (xm[3] - z[o + 2])
    dz[o + 3] = lam * (B - z[o + 3])
    of = o + 4
    m2 = 1.0
    for j in range(nb):
        dz[of + j] = lam * (c.phi[j] - z[of + j])
        m2 += z[of + j] * z[of + j]
    g, row = c.g, c.row
    # Each sum below runs over its index in order from 0.0, as written in the docstring, but
    # the loops are interchanged so that the innermost one runs over independent sums (a row of
    # P phif or of P^2 at once), which the compiler vectorises: the same bits, without a
    # serial chain of nb dependent additions per element (the learning CNN's 30 s run:
    # 2.6-2.8 s against 4.8-5.0 s). Offsets are unsigned (``common.dot_at``).
    n = np.uint64(nb)
    for i in range(2):
        ow = np.uint64(4) + np.uint64(i) * n
        op = np.uint64(of) + n + np.uint64(i) * n * n
        eps = -(y1 if i == 0 else y2)
        for j in range(n):
            eps += z[ow + j] * z[of + j]
        for a in range(n):
            g[a] = 0.0
        for b in range(n):  # g = P phif
            fb = z[np.uint64(of) + b]
            for a in range(n):
                g[a] += z[op + a * n + b] * fb
        for a in range(n):
            dz[ow + a] = 0.0 if c.frozen else -g[a] * eps / m2
            # the upper triangle, mirrored: P is symmetric to the bit, so dP[b, a] would be
            # the same products in the same order (and g[b] g[a] = g[a] g[b] exactly)
            for b in range(a, n):
                row[b] = 0.0
            for k in range(n):  # row = (P P)[a, a:]
                pak = z[op + a * n + k]
                for b in range(a, n):
                    row[b] += pak * z[op + k * n + b]
            for b in range(a, n):
                P_ab = z[op + a * n + b]
                rate = c.beta * (P_ab - row[b] / c.p0) - g[a] * g[b] / m2
                dz[op + a * n + b] = rate
                dz[op + b * n + a] = rate


@jit
def observer_rates(c: ModelNeuralCtl, z, dz, xm, law: ModelNeuralLaw) -> None:
    """The disturbance observer on the networks' remainders: zo' = lo (x - zo) and
    Ao' = lo (A + N1 - Ao), Bo' = lo (B + N2 - Bo), so that lo (x2 - z2o) - Ao is
    d1 - N1 through lo / (s + lo) (N = 0: a plain observer)."""
    A, B = applied_accelerations(c, law, xm)
    ob, lo = c.o_dob, c.lo
    dz[ob] = lo * (xm[1] - z[ob])
    dz[ob + 1] = lo * (A + law.n1 - z[ob + 1])
    dz[ob + 2] = lo * (xm[3] - z[ob + 2])
    dz[ob + 3] = lo * (B + law.n2a - z[ob + 3])


@jit_inline
def model_neural_control(c: ModelNeuralCtl, z, xm, r, dz) -> float:
    law = model_neural_law(c, z, xm, r)
    model_neural_rates(c, z, dz, 4, c.phi, law.pp, law.e2, law.e4, law.v, law.ddf1, law.df2)
    if c.learning == PREDICTION_ERROR:  # overwrites the weights' rates
        prediction_error_rates(c, z, dz, xm, law)
    if c.observer:
        observer_rates(c, z, dz, xm, law)
    return law.tau


def attach(c: ModelNeuralCtl, x0: np.ndarray, z0: np.ndarray, max_torque: float):
    """The controller in its loop: the filters of x start at the initial state x0 (z0 is
    the whole closed-loop state, changed in place), so that lam (x - z) is the filtered
    derivative of x from t = 0; and the drive's torque limit is the controller's own."""
    for o in (c.o_pe, c.o_dob):
        if o > 0:
            z0[o], z0[o + 2] = x0[1], x0[3]
    return c._replace(max_torque=float(max_torque))


@jit_inline
def model_neural_rates(c, z, dz, o: int, phi, pp, e2, e4, v, ddf1, df2) -> None:
    """The rates of one joint's model-neural states, from z[o]: W1, W2 (nb each), the filters
    (f1, df1), f2, and J_hat. ``c`` is a model-neural controller of either plant."""
    nb = c.nb
    norm = 1.0 / (1.0 + pp)
    for j in range(nb):  # dW/dt = Gamma (phi e / (1 + phi'phi) - sigma W)
        if c.frozen:
            dz[o + j] = dz[o + nb + j] = 0.0
        else:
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
        d_link - p.mass * p.gravity * p.com_distance * fsin(x1) - p.stiffness * (x1 - x3)
    ) / p.link_inertia
    f1_true = a_true - (c.b0 * (x3 - x1) - c.c0 * fsin(x1))
    J_used = z[o + 3] if c.adapt_J else c.J0
    dx4_true = (p.stiffness * (x1 - x3) + tau + d_motor) / p.motor_inertia
    f2_true = c.b0 * (dx4_true - (c.k0 * (x1 - x3) + tau) / J_used)  # in e4's units
    f2_net = c.b0 * law.n2 if c.learning == PREDICTION_ERROR else law.n2  # in e4's units
    vals = (
        law.e2, law.e3, law.e4, law.x2d, law.X3d, law.X4d, law.dX3d, law.dX4d, law.a_hat,
        law.n1, z[o], f1_true, f2_net, z[o + 2], f2_true, law.v, J_used, norm_at(z, 4, nb),
        norm_at(z, 4 + nb, nb),
    )  # fmt: skip
    y1 = y2 = 0.0
    if c.learning == PREDICTION_ERROR:
        y1, y2 = learning_targets(c, z, xm, law)
    more = (y1, y2, law.dob1, law.dob2, law.d1_hat)
    for j in range(len(vals)):
        rec[row, col + j] = vals[j]
    for j in range(len(more)):
        rec[row, col + len(vals) + j] = more[j]


def model_neural_state_size(c: ModelNeuralCtl) -> int:
    """W1, W2, (f1, df1, f2, J_hat); the prediction-error law's 4 + nb + 2 nb^2; the
    observer's 4."""
    nb = c.nb
    pe = 4 + nb + 2 * nb * nb if c.learning == PREDICTION_ERROR else 0
    return 2 * nb + 4 + pe + (4 if c.observer else 0)


register(
    ModelNeuralCtl,
    model_neural_control,
    model_neural_record,
    MODEL_NEURAL_SIGNALS + LEARNING_SIGNALS,
    model_neural_state_size,
)
