"""Backstepping control law eq. (6)-(26) and the adaptive laws eq. (33) and (39).

The paper's printed Delta1 (eq. 18) and eps1 (eq. 24) garble the derivative orders of q_ld
(docs/paper.md). The expressions below are re-derived from (7), (12) and (19); r[j] = d^j q_ld/dt^j.
"""

from __future__ import annotations

from typing import NamedTuple

from fjm_cli.core.jit import jit


class Gains(NamedTuple):
    k1: float
    k2: float
    k3: float
    k4: float


class Adaptation(NamedTuple):
    gamma1: float  # Gamma_1..3 of eq. (33)
    gamma2: float
    gamma3: float
    leakage: float  # n of eq. (33)
    eta: float  # eta of eq. (32), (39)
    alpha_min: float  # lower bound of alpha_hat in eq. (39)
    floor_rate: float  # d alpha_hat/dt when alpha_hat <= alpha_min and e4 tau <= 0 (paper: 1/eta)


@jit
def backstepping(
    x1: float,
    x2: float,
    x3: float,
    x4: float,
    r: tuple[float, float, float, float, float],
    E1_hat: float,
    Delta2_hat: float,
    E2bar_hat: float,
    alpha_hat: float,
    g: Gains,
) -> tuple[float, float, float, float, float, float, float, float, float, float, float]:
    """(e1, e2, e3, e4, x2d, x2d_dot, x3d, x4d, Delta1, eps1, tau); r = q_ld derivatives 0..4."""
    k1, k2, k3, k4 = g.k1, g.k2, g.k3, g.k4
    e1 = x1 - r[0]  # step 1
    x2d = r[1] - k1 * e1  # (7)
    e2 = x2 - x2d
    x2d_dot = r[2] - k1 * (x2 - r[1])  # (13)
    x3d = -E1_hat + x2d_dot - k2 * e2 - e1  # (12)
    e3 = x3 - x3d
    # (18), corrected: dx3d/dt = Delta1 - Delta2
    Delta1 = r[3] - k1 * (x3 - r[2]) - k2 * (x3 - x2d_dot) - x2 + r[1]
    x4d = Delta1 - Delta2_hat - k3 * e3 - e2  # (19)
    e4 = x4 - x4d
    # (24), corrected: dx4d/dt = eps1 + eps2
    eps1 = (
        r[4]
        - k1 * (x4 - r[3])
        - k2 * (x4 - r[3] + k1 * (x3 - r[2]))
        - x3
        + r[2]
        - k3 * (x4 - Delta1)
        - (x3 - x2d_dot)
    )
    tau = (-E2bar_hat + eps1 - k4 * e4 - e3) / alpha_hat  # (26)
    return e1, e2, e3, e4, x2d, x2d_dot, x3d, x4d, Delta1, eps1, tau


@jit
def weight_rate(phi_j: float, e_next: float, W_j: float, gamma: float, leak: float) -> float:
    """dW_i/dt = Gamma_i (phi_i(x) e_{i+1} - n ||xi|| W_i), eq. (33) per network, one entry;
    ``leak`` = n ||xi|| with xi = [e1, e2, e3, e4]."""
    return gamma * (phi_j * e_next - leak * W_j)


@jit
def actuator(tau_cmd: float, tau_prev: float, max_step: float, max_torque: float) -> float:
    """Rate limit (|change| <= max_step per step), then saturation |tau| <= max_torque."""
    tau = tau_prev + min(max_step, max(-max_step, tau_cmd - tau_prev))
    return min(max_torque, max(-max_torque, tau))


@jit
def alpha_rate(e4: float, tau: float, alpha_hat: float, a: Adaptation) -> float:
    """d alpha_hat/dt, eq. (39) with its lost lower bound alpha_min restored."""
    s = e4 * tau
    if s > 0.0 or alpha_hat > a.alpha_min:
        return s / a.eta
    return a.floor_rate
