"""Controllers as interchangeable parts of the closed loop.

A controller is a NamedTuple of parameters (scalars, nested NamedTuples and its scratch arrays)
and two functions, dispatched at compile time on the NamedTuple's class (numba ``overload``):

- ``control(c, z, xm, r, dz) -> tau_cmd``: the commanded torque from the measured state ``xm``
  and the reference derivatives ``r``; writes the rate of the controller's own states
  ``z[4:4 + n]`` into ``dz[4:4 + n]``.
- ``record(c, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col)``: the controller's signals
  (``signals(c)``, in order) into ``rec[row, col:]``; ``p`` holds the true plant parameters.

The loop (``fjm_cli.closed_loop``) is written once; each kind compiles its own specialisation
of it, so no kind costs another speed. Kinds:

- ``NeuralCtl``: the paper's adaptive backstepping, eq. (6)-(39) (``fjm_cli.controller``).
- ``ExactCtl``: the same backstepping with the true E1, Delta2, E2bar and alpha of the plant
  section; its errors obey de/dt = A e (eq. 20, 27) exactly.
- ``PDCtl``: flatness feed-forward plus motor PD.
- ``ModelNeuralCtl``: nominal-model backstepping with filtered neural residuals
  (``reference/robustness.md``), derived in the README.
- ``NoCtl``: tau = 0.

Nothing here may allocate (the loop is compiled without NRT, see ``fjm_cli._jit``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba.extending import overload

from fjm_cli._jit import jit, jit_inline
from fjm_cli.approximators import N_INPUTS, basis, basis_jacobian
from fjm_cli.controller import Adaptation, Gains, alpha_rate, backstepping, weight_rate
from fjm_cli.plant import E1, E2, PlantParams


# ------------------------------------------------------------------------------- parameters
class NeuralCtl(NamedTuple):
    """The paper's controller. State: W1, W2, W3 (nb each, eq. 30-33), alpha_hat (39)."""

    gains: Gains
    adapt: Adaptation
    net_kind: int
    order: int
    width: float
    nb: int
    centers: np.ndarray  # RBF centres (nb, 4); (0, 4) for Chebyshev
    phi: np.ndarray  # scratch (nb,)
    dphi: np.ndarray  # scratch (nb, 4)


class ExactCtl(NamedTuple):
    """Backstepping with the true model of the plant section. No state."""

    gains: Gains
    plant: PlantParams


class PDCtl(NamedTuple):
    """Flatness feed-forward plus motor PD. No state."""

    kp: float  # [N m/rad]
    kd: float  # [N m s/rad]
    plant: PlantParams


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


class NoCtl(NamedTuple):
    """tau = 0."""

    unused: float = 0.0


NEURAL_SIGNALS: tuple[tuple[str, str], ...] = (
    ("e2", "rad/s"), ("e3", "rad"), ("e4", "rad/s"), ("x2d", "rad/s"), ("x3d", "rad"),
    ("x4d", "rad/s"), ("Delta1", "rad/s^2"), ("eps1", "rad/s^3"), ("alpha_hat", "1/(kg m^2)"),
    ("E1_hat", "rad/s^2"), ("Delta2_hat", "rad/s^2"), ("E2bar_hat", "rad/s^3"),
    ("E1_true", "rad/s^2"), ("Delta2_true", "rad/s^2"), ("E2bar_true", "rad/s^3"),
    ("eps2_true", "rad/s^3"), ("W1_norm", "1"), ("W2_norm", "1"), ("W3_norm", "1"),
)  # fmt: skip
EXACT_SIGNALS: tuple[tuple[str, str], ...] = (
    ("e2", "rad/s"), ("e3", "rad/s^2"), ("e4", "rad/s^3"), ("x2d", "rad/s"),
    ("x3d", "rad/s^2"), ("x4d", "rad/s^3"),
)  # fmt: skip
PD_SIGNALS: tuple[tuple[str, str], ...] = (
    ("theta_d", "rad"), ("dtheta_d", "rad/s"), ("tau_ff", "N m"),
)  # fmt: skip
MODEL_NEURAL_SIGNALS: tuple[tuple[str, str], ...] = (
    ("e2", "rad/s"), ("e3", "rad/s^2"), ("e4", "rad/s^3"), ("x2d", "rad/s"),
    ("X3d", "rad/s^2"), ("X4d", "rad/s^3"), ("dX3d_known", "rad/s^3"),
    ("dX4d_known", "rad/s^4"), ("a_hat", "rad/s^2"), ("f1_net", "rad/s^2"),
    ("f1_hat", "rad/s^2"), ("f1_true", "rad/s^2"), ("f2_net", "rad/s^4"),
    ("f2_hat", "rad/s^4"), ("f2_true", "rad/s^4"), ("v", "rad/s^2"), ("J_hat", "kg m^2"),
    ("W1_norm", "1"), ("W2_norm", "1"),
)  # fmt: skip

_SIGNALS = {
    NeuralCtl: NEURAL_SIGNALS,
    ExactCtl: EXACT_SIGNALS,
    PDCtl: PD_SIGNALS,
    ModelNeuralCtl: MODEL_NEURAL_SIGNALS,
    NoCtl: (),
}


def signals(c: NamedTuple) -> tuple[tuple[str, str], ...]:
    """The controller's recorded signals (name, unit), in record order."""
    return _SIGNALS[type(c)]


def state_size(c: NamedTuple) -> int:
    """Length of the controller's share of the closed-loop state."""
    if isinstance(c, NeuralCtl):
        return 3 * c.nb + 1
    if isinstance(c, ModelNeuralCtl):
        return 2 * c.nb + 4
    return _STATE_SIZE.get(type(c), 0)


# ------------------------------------------------------------------------ shared small parts
@jit
def _norm_at(z: np.ndarray, offset: int, n: int) -> float:
    s = 0.0
    for i in range(n):
        s += z[offset + i] * z[offset + i]
    return np.sqrt(s)


@jit
def _dot(z: np.ndarray, offset: int, phi: np.ndarray) -> float:
    s = 0.0
    for j in range(phi.shape[0]):
        s += z[offset + j] * phi[j]
    return s


# --------------------------------------------------------------------------------- neural
@jit_inline
def neural_joint(c: NeuralCtl, z, o: int, xm, r, dz) -> float:
    """Eq. (31) networks on the measured state xm (4,) of one joint, the law (6)-(26), the
    laws (33) and (39); the joint's states W1, W2, W3, alpha_hat start at z[o]."""
    nb = c.nb
    o1, o2, o3, oa = o, o + nb, o + 2 * nb, o + 3 * nb
    phi = c.phi
    basis(xm, c.net_kind, c.order, c.centers, c.width, phi)  # phi_1 = phi_2 = phi_3 (31)
    E1_hat = _dot(z, o1, phi)  # (31)
    Delta2_hat = _dot(z, o2, phi)
    E2bar_hat = _dot(z, o3, phi)
    alpha_hat = z[oa]
    e1, e2, e3, e4, _, _, _, _, _, _, tau_cmd = backstepping(
        xm[0], xm[1], xm[2], xm[3], r, E1_hat, Delta2_hat, E2bar_hat, alpha_hat, c.gains
    )
    a = c.adapt
    dz[oa] = alpha_rate(e4, tau_cmd, alpha_hat, a)  # (39), with the controller's own tau
    leak = a.leakage * np.sqrt(e1 * e1 + e2 * e2 + e3 * e3 + e4 * e4)  # n ||xi||, eq. (33)
    for j in range(nb):  # (33)
        dz[o1 + j] = weight_rate(phi[j], e2, z[o1 + j], a.gamma1, leak)
        dz[o2 + j] = weight_rate(phi[j], e3, z[o2 + j], a.gamma2, leak)
        dz[o3 + j] = weight_rate(phi[j], e4, z[o3 + j], a.gamma3, leak)
    return tau_cmd


@jit_inline
def neural_control(c: NeuralCtl, z, xm, r, dz) -> float:
    return neural_joint(c, z, 4, xm, r, dz)


@jit
def lumped_unknowns(
    c: NeuralCtl, z, o: int, dz, ox: int, xm, E1_true: float, E2_true: float
) -> tuple[float, float, float, float]:
    """True values of what the networks learn, given dz = dz/dt at z, c.phi = phi(xm), the
    joint's plant rates at dz[ox:ox + 4] and its states from z[o].

    Returns (E1, Delta2, eps2, E2bar): Delta2 = dE1_hat/dt + (k1 + k2) E1 (eq. 18),
    eps2 = -(k1 k2 + 2) E1 - dDelta2_hat/dt - k3 Delta2 (eq. 24), E2bar = E2 - eps2 (eq. 25).
    Network outputs are differentiated exactly: d(W^T phi)/dt = dW^T phi + W^T (dphi/dx) dx/dt.
    """
    nb = c.nb
    k1, k2, k3 = c.gains.k1, c.gains.k2, c.gains.k3
    phi, dphi = c.phi, c.dphi
    basis_jacobian(xm, c.net_kind, c.order, c.centers, c.width, dphi)
    dE1_hat = 0.0
    dD2_hat = 0.0
    for i in range(nb):
        dphi_i = 0.0
        for j in range(N_INPUTS):
            dphi_i += dphi[i, j] * dz[ox + j]
        dE1_hat += dz[o + i] * phi[i] + z[o + i] * dphi_i
        dD2_hat += dz[o + nb + i] * phi[i] + z[o + nb + i] * dphi_i
    Delta2 = dE1_hat + (k1 + k2) * E1_true
    eps2 = -(k1 * k2 + 2.0) * E1_true - dD2_hat - k3 * Delta2
    return E1_true, Delta2, eps2, E2_true - eps2


@jit
def neural_record_joint(
    c: NeuralCtl, z, o, dz, ox, xm, r, E1_true, E2_true, rec, row, col, stride
) -> None:
    """The NEURAL_SIGNALS of one joint into rec[row, col + s stride] (signal s)."""
    nb = c.nb
    basis(xm, c.net_kind, c.order, c.centers, c.width, c.phi)
    E1_hat = _dot(z, o, c.phi)
    Delta2_hat = _dot(z, o + nb, c.phi)
    E2bar_hat = _dot(z, o + 2 * nb, c.phi)
    _, e2, e3, e4, x2d, _, x3d, x4d, Delta1, eps1, _ = backstepping(
        xm[0], xm[1], xm[2], xm[3], r, E1_hat, Delta2_hat, E2bar_hat, z[o + 3 * nb], c.gains
    )
    E1_true, Delta2, eps2, E2bar = lumped_unknowns(c, z, o, dz, ox, xm, E1_true, E2_true)
    vals = (
        e2, e3, e4, x2d, x3d, x4d, Delta1, eps1, z[o + 3 * nb], E1_hat, Delta2_hat, E2bar_hat,
        E1_true, Delta2, E2bar, eps2,
        _norm_at(z, o, nb), _norm_at(z, o + nb, nb), _norm_at(z, o + 2 * nb, nb),
    )  # fmt: skip
    for j in range(len(vals)):
        rec[row, col + j * stride] = vals[j]


@jit
def neural_record(c: NeuralCtl, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col) -> None:
    e1_true, e2_true = E1(z[0], z[2], p), E2(z[0], z[2], p)
    neural_record_joint(c, z, 4, dz, 0, xm, r, e1_true, e2_true, rec, row, col, 1)


# ---------------------------------------------------------------------------------- exact
@jit
def exact_law(c: ExactCtl, xm, r) -> tuple[float, float, float, float, float, float, float, float]:
    """(tau, e2, e3, e4, x2d, x3d, x4d, _): the four steps (7), (12), (19), (26) with the true
    E1, Delta2 = dE1/dt + (k1 + k2) E1 and the true motor equation, so that the error system
    is de/dt = A e exactly. The torque solves de4/dt = -k4 e4 - e3, where de4/dt is affine in
    dx4/dt: d2E1/dt2 = (b - 1) dx4/dt + R (b = k/D)."""
    g, p = c.gains, c.plant
    k1, k2, k3, k4 = g.k1, g.k2, g.k3, g.k4
    x1, x2, x3, x4 = xm[0], xm[1], xm[2], xm[3]
    b = p.stiffness / p.link_inertia  # [1/s^2]
    cc = p.mass * p.gravity * p.com_distance / p.link_inertia  # [1/s^2]
    s1, c1 = np.sin(x1), np.cos(x1)
    E1x = -x3 - cc * s1 - b * (x1 - x3)  # (2): dx2/dt = x3 + E1
    dE1 = -x4 - cc * c1 * x2 - b * (x2 - x4)
    e1 = x1 - r[0]
    x2d = r[1] - k1 * e1  # (7)
    e2 = x2 - x2d
    x2d_dot = r[2] - k1 * (x2 - r[1])
    x3d = -E1x + x2d_dot - k2 * e2 - e1  # (12) with the true E1
    e3 = x3 - x3d
    Delta1 = r[3] - k1 * (x3 - r[2]) - k2 * (x3 - x2d_dot) - x2 + r[1]
    Delta2 = dE1 + (k1 + k2) * E1x
    x4d = Delta1 - Delta2 - k3 * e3 - e2  # (19) with the true Delta2
    e4 = x4 - x4d
    dx2 = x3 + E1x  # the true link acceleration
    dx2d_dot = r[3] - k1 * (dx2 - r[2])
    dDelta1 = r[4] - k1 * (x4 - r[3]) - k2 * (x4 - dx2d_dot) - dx2 + r[2]
    R = cc * s1 * x2 * x2 - cc * c1 * dx2 - b * dx2
    de2 = dx2 - x2d_dot
    de3 = x4 - (Delta1 - Delta2)
    # de4 = dx4 - (dDelta1 - d2E1 - (k1 + k2) dE1 - k3 de3 - de2) = b dx4 + rest
    rest = R - dDelta1 + (k1 + k2) * dE1 + k3 * de3 + de2
    dx4_des = (-k4 * e4 - e3 - rest) / b
    tau = p.motor_inertia * (dx4_des - E2(x1, x3, p))  # alpha = 1/J (2)
    return tau, e2, e3, e4, x2d, x3d, x4d, 0.0


@jit_inline
def exact_control(c: ExactCtl, z, xm, r, dz) -> float:
    return exact_law(c, xm, r)[0]


@jit
def exact_record(c: ExactCtl, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col) -> None:
    out = exact_law(c, xm, r)
    for j in range(6):
        rec[row, col + j] = out[1 + j]


# ------------------------------------------------------------------------------------- pd
@jit
def pd_law(c: PDCtl, xm, r) -> tuple[float, float, float, float]:
    """(tau, theta_d, dtheta_d, tau_ff): the motor reference that makes q_l = q_ld exact on
    the nominal model, theta_d = q_ld + (D q_ld'' + m g l sin q_ld)/k, its feed-forward torque
    J theta_d'' - k (q_ld - theta_d), and a PD on the motor position."""
    p = c.plant
    D, mgl, k = p.link_inertia, p.mass * p.gravity * p.com_distance, p.stiffness
    q, q1, q2, q3, q4 = r[0], r[1], r[2], r[3], r[4]
    sq, cq = np.sin(q), np.cos(q)
    th = q + (D * q2 + mgl * sq) / k
    th1 = q1 + (D * q3 + mgl * cq * q1) / k
    th2 = q2 + (D * q4 + mgl * (cq * q2 - sq * q1 * q1)) / k
    tau_ff = p.motor_inertia * th2 - k * (q - th)
    tau = tau_ff + c.kp * (th - xm[2]) + c.kd * (th1 - xm[3])
    return tau, th, th1, tau_ff


@jit_inline
def pd_control(c: PDCtl, z, xm, r, dz) -> float:
    return pd_law(c, xm, r)[0]


@jit
def pd_record(c: PDCtl, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col) -> None:
    out = pd_law(c, xm, r)
    for j in range(3):
        rec[row, col + j] = out[1 + j]


# --------------------------------------------------------------------------- model-neural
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


@jit
def model_neural_law(c: ModelNeuralCtl, z, xm, r) -> tuple:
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

    Returns (tau, v, n1, n2, pp, e2, e4, e3, x2d, X3d, X4d, dX3d, dX4d, a_hat, f1f'',
    df2f); c.phi holds phi(u)."""
    g = c.gains
    b0, c0 = c.b0, c.c0
    nb = c.nb
    o = 4 + 2 * nb
    for i in range(N_INPUTS):
        c.u[i] = np.tanh(xm[i] / c.scales[i])
    basis(c.u, c.net_kind, c.order, c.centers, c.width, c.phi)
    n1 = _dot(z, 4, c.phi)
    n2 = _dot(z, 4 + nb, c.phi)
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
    return (tau, v, n1, n2, pp, e2, e4, e3, x2d, X3d, X4d, dX3d, dX4d, a_hat, ddf1, df2)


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
    out = model_neural_law(c, z, xm, r)
    tau, v, pp, e2, e4, ddf1, df2 = out[0], out[1], out[4], out[5], out[6], out[14], out[15]
    model_neural_rates(c, z, dz, 4, c.phi, pp, e2, e4, v, ddf1, df2)
    return tau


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
    out = model_neural_law(c, z, xm, r)
    _, v, n1, n2, _, e2, e4, e3, x2d, X3d, X4d, dX3d, dX4d, a_hat = out[:14]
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
        e2, e3, e4, x2d, X3d, X4d, dX3d, dX4d, a_hat, n1, z[o], f1_true, n2, z[o + 2], f2_true,
        v, J_used, _norm_at(z, 4, nb), _norm_at(z, 4 + nb, nb),
    )  # fmt: skip
    for j in range(len(vals)):
        rec[row, col + j] = vals[j]


# ----------------------------------------------------------------------------------- none
@jit_inline
def none_control(c: NoCtl, z, xm, r, dz) -> float:
    return 0.0


@jit
def none_record(c: NoCtl, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col) -> None:
    pass


# ------------------------------------------------------------------------- the dispatch
def control(c, t, z, xm, r, dz):
    """The commanded torque at time t; writes the controller's state rates. In compiled code
    the overload below resolves the kind at compile time; from Python (or with
    NUMBA_DISABLE_JIT) this dispatches on the type."""
    if type(c) in _TIMED:
        return _CONTROL[type(c)](c, t, z, xm, r, dz)
    return _CONTROL[type(c)](c, z, xm, r, dz)


def record(c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col):
    """The controller's recorded signals into rec[row, col:]."""
    if type(c) in _TIMED:
        _RECORD[type(c)](c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col)
    else:
        _RECORD[type(c)](c, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col)


_CONTROL: dict[type, object] = {
    NeuralCtl: neural_control,
    ExactCtl: exact_control,
    PDCtl: pd_control,
    ModelNeuralCtl: model_neural_control,
    NoCtl: none_control,
}
_RECORD: dict[type, object] = {
    NeuralCtl: neural_record,
    ExactCtl: exact_record,
    PDCtl: pd_record,
    ModelNeuralCtl: model_neural_record,
    NoCtl: none_record,
}
_TIMED: set[type] = set()  # kinds whose control and record take the time (plugins)
_STATE_SIZE: dict[type, int] = {}


def register_plugin(pl) -> None:
    """Add a loaded plugin (``fjm_cli.plugin``) to the dispatch: its state is z[4:4 + n], its
    signals are written after the common ones."""
    n, ns = pl.state_size, len(pl.signals)
    torque, rate, sig = pl.torque, pl.state_rate, pl.signal_fn

    if n > 0:

        def plugin_control(c, t, z, xm, r, dz):
            rate(c.p, c.plant, xm, r, t, z[4 : 4 + n], dz[4 : 4 + n])
            return torque(c.p, c.plant, xm, r, t, z[4 : 4 + n])
    else:

        def plugin_control(c, t, z, xm, r, dz):
            return torque(c.p, c.plant, xm, r, t, z[4:4])

    if ns > 0:

        def plugin_record(c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col):
            sig(c.p, c.plant, xm, r, t, z[4 : 4 + n], rec[row, col : col + ns])
    else:

        def plugin_record(c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col):
            pass

    cls = pl.ctl_cls
    _CONTROL[cls] = jit_inline(plugin_control)
    _RECORD[cls] = jit_inline(plugin_record)
    _SIGNALS[cls] = pl.signals
    _STATE_SIZE[cls] = n
    _TIMED.add(cls)


def _kind(c) -> type:
    cls = getattr(c, "instance_class", None)
    if cls not in _CONTROL:
        raise TypeError(f"not a controller: {c}")
    return cls


@overload(control, inline="always")
def _control_impl(c, t, z, xm, r, dz):
    cls = _kind(c)
    fn = _CONTROL[cls]
    if cls in _TIMED:

        def timed(c, t, z, xm, r, dz):
            return fn(c, t, z, xm, r, dz)

        return timed

    def impl(c, t, z, xm, r, dz):
        return fn(c, z, xm, r, dz)

    return impl


@overload(record)
def _record_impl(c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col):
    cls = _kind(c)
    fn = _RECORD[cls]
    if cls in _TIMED:

        def timed(c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col):
            fn(c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col)

        return timed

    def impl(c, t, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col):
        fn(c, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col)

    return impl
