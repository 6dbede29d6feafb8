"""Backstepping with the true model of the plant section: its errors obey de/dt = A e
(eq. 20, 27) exactly, the limit every learning controller is measured against.

Nothing here may allocate (the loop is compiled without NRT, see ``fjm_cli.core.jit``).
"""

from __future__ import annotations

from typing import NamedTuple

from fjm_cli.controllers.backstepping import (
    Gains,
)
from fjm_cli.controllers.dispatch import register
from fjm_cli.core.jit import jit, jit_inline
from fjm_cli.core.trig import fsincos
from fjm_cli.plants.single_link import E2, PlantParams


class ExactCtl(NamedTuple):
    """Backstepping with the true model of the plant section. No state."""

    gains: Gains
    plant: PlantParams


EXACT_SIGNALS: tuple[tuple[str, str], ...] = (
    ("e2", "rad/s"), ("e3", "rad/s^2"), ("e4", "rad/s^3"), ("x2d", "rad/s"),
    ("x3d", "rad/s^2"), ("x4d", "rad/s^3"),
)  # fmt: skip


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
    s1, c1 = fsincos(x1)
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


register(ExactCtl, exact_control, exact_record, EXACT_SIGNALS)
