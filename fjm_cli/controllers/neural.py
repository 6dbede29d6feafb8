"""The paper's controller: adaptive backstepping with CNN or RBF networks, eq. (6)-(39)
(``fjm_cli.controllers.backstepping`` holds the law's steps).

Nothing here may allocate (the loop is compiled without NRT, see ``fjm_cli.core.jit``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fjm_cli.controllers.backstepping import (
    Adaptation,
    Gains,
    alpha_rate,
    backstepping,
    weight_rate,
)
from fjm_cli.controllers.common import dot_at, norm_at
from fjm_cli.controllers.dispatch import register
from fjm_cli.core.approximators import N_INPUTS, basis, basis_jacobian
from fjm_cli.core.jit import jit, jit_inline
from fjm_cli.plants.single_link import E1, E2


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
    frozen: bool  # W1..W3 keep their initial values (the ablation's frozen twin)


NEURAL_SIGNALS: tuple[tuple[str, str], ...] = (
    ("e2", "rad/s"), ("e3", "rad"), ("e4", "rad/s"), ("x2d", "rad/s"), ("x3d", "rad"),
    ("x4d", "rad/s"), ("Delta1", "rad/s^2"), ("eps1", "rad/s^3"), ("alpha_hat", "1/(kg m^2)"),
    ("E1_hat", "rad/s^2"), ("Delta2_hat", "rad/s^2"), ("E2bar_hat", "rad/s^3"),
    ("E1_true", "rad/s^2"), ("Delta2_true", "rad/s^2"), ("E2bar_true", "rad/s^3"),
    ("eps2_true", "rad/s^3"), ("W1_norm", "1"), ("W2_norm", "1"), ("W3_norm", "1"),
)  # fmt: skip


@jit_inline
def neural_joint(c: NeuralCtl, z, o: int, xm, r, dz) -> float:
    """Eq. (31) networks on the measured state xm (4,) of one joint, the law (6)-(26), the
    laws (33) and (39); the joint's states W1, W2, W3, alpha_hat start at z[o]."""
    # unsigned offsets: no negative-index wraparound per access (``common.dot_at``)
    nb = np.uint64(c.nb)
    o1 = np.uint64(o)
    o2 = o1 + nb
    o3 = o2 + nb
    oa = o3 + nb
    phi = c.phi
    basis(xm, c.net_kind, c.order, c.centers, c.width, phi)  # phi_1 = phi_2 = phi_3 (31)
    E1_hat = dot_at(z, o1, phi)  # (31)
    Delta2_hat = dot_at(z, o2, phi)
    E2bar_hat = dot_at(z, o3, phi)
    alpha_hat = z[oa]
    e1, e2, e3, e4, _, _, _, _, _, _, tau_cmd = backstepping(
        xm[0], xm[1], xm[2], xm[3], r, E1_hat, Delta2_hat, E2bar_hat, alpha_hat, c.gains
    )
    a = c.adapt
    dz[oa] = alpha_rate(e4, tau_cmd, alpha_hat, a)  # (39), with the controller's own tau
    leak = a.leakage * np.sqrt(e1 * e1 + e2 * e2 + e3 * e3 + e4 * e4)  # n ||xi||, eq. (33)
    for j in range(nb):  # (33)
        if c.frozen:
            dz[o1 + j] = dz[o2 + j] = dz[o3 + j] = 0.0
        else:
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
    E1_hat = dot_at(z, o, c.phi)
    Delta2_hat = dot_at(z, o + nb, c.phi)
    E2bar_hat = dot_at(z, o + 2 * nb, c.phi)
    _, e2, e3, e4, x2d, _, x3d, x4d, Delta1, eps1, _ = backstepping(
        xm[0], xm[1], xm[2], xm[3], r, E1_hat, Delta2_hat, E2bar_hat, z[o + 3 * nb], c.gains
    )
    E1_true, Delta2, eps2, E2bar = lumped_unknowns(c, z, o, dz, ox, xm, E1_true, E2_true)
    vals = (
        e2, e3, e4, x2d, x3d, x4d, Delta1, eps1, z[o + 3 * nb], E1_hat, Delta2_hat, E2bar_hat,
        E1_true, Delta2, E2bar, eps2,
        norm_at(z, o, nb), norm_at(z, o + nb, nb), norm_at(z, o + 2 * nb, nb),
    )  # fmt: skip
    for j in range(len(vals)):
        rec[row, col + j * stride] = vals[j]


@jit
def neural_record(c: NeuralCtl, z, dz, xm, r, p, tau, d_link, d_motor, rec, row, col) -> None:
    e1_true, e2_true = E1(z[0], z[2], p), E2(z[0], z[2], p)
    neural_record_joint(c, z, 4, dz, 0, xm, r, e1_true, e2_true, rec, row, col, 1)


register(NeuralCtl, neural_control, neural_record, NEURAL_SIGNALS, lambda c: 3 * c.nb + 1)
