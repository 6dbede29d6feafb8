"""Single-link flexible-joint manipulator, eq. (1) and its state-space split eq. (2).

State x = [x1, x2, x3, x4] = [q_l, dq_l, q_r, dq_r]  (rad, rad/s, rad, rad/s).
"""

from __future__ import annotations

from typing import NamedTuple

from fjm_cli.core.jit import jit
from fjm_cli.core.trig import fsin


class PlantParams(NamedTuple):
    """Physical parameters of eq. (1), SI units."""

    link_inertia: float  # D   [kg m^2]
    motor_inertia: float  # J  [kg m^2]
    mass: float  # m           [kg]
    com_distance: float  # l   [m]
    gravity: float  # g        [m/s^2]
    stiffness: float  # k      [N m/rad]


@jit
def E1(x1: float, x3: float, p: PlantParams) -> float:
    """E1(x) of eq. (2): dx2/dt = x3 + E1(x)  [rad/s^2]."""
    D, m, l, g, k = p.link_inertia, p.mass, p.com_distance, p.gravity, p.stiffness
    return -x3 - m * g * l / D * fsin(x1) - k / D * (x1 - x3)


@jit
def E2(x1: float, x3: float, p: PlantParams) -> float:
    """E2(x) of eq. (2): dx4/dt = E2(x) + alpha tau  [rad/s^2]."""
    return p.stiffness / p.motor_inertia * (x1 - x3)


@jit
def alpha(p: PlantParams) -> float:
    """alpha = 1/J of eq. (2)  [1/(kg m^2)]."""
    return 1.0 / p.motor_inertia


@jit
def plant_rhs(
    x1: float,
    x2: float,
    x3: float,
    x4: float,
    tau: float,
    p: PlantParams,
    d_link: float,
    d_motor: float,
) -> tuple[float, float, float, float]:
    """dx/dt of eq. (1); d_link, d_motor are external torques [N m] on each equation.

    D ddq_l + m g l sin(q_l) + k (q_l - q_r) = d_link
    J ddq_r - k (q_l - q_r)                  = tau + d_motor
    """
    spring = p.stiffness * (x1 - x3)  # joint torque [N m]
    gravity_torque = p.mass * p.gravity * p.com_distance * fsin(x1)  # [N m]
    ddq_l = (d_link - gravity_torque - spring) / p.link_inertia
    ddq_r = (tau + d_motor + spring) / p.motor_inertia
    return x2, ddq_l, x4, ddq_r
