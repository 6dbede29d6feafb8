"""Flatness feed-forward plus motor PD on the nominal model (the baseline without a network).

Nothing here may allocate (the loop is compiled without NRT, see ``fjm_cli.core.jit``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fjm_cli.controllers.dispatch import register
from fjm_cli.core.jit import jit, jit_inline
from fjm_cli.plants.single_link import PlantParams


class PDCtl(NamedTuple):
    """Flatness feed-forward plus motor PD. No state."""

    kp: float  # [N m/rad]
    kd: float  # [N m s/rad]
    plant: PlantParams


PD_SIGNALS: tuple[tuple[str, str], ...] = (
    ("theta_d", "rad"), ("dtheta_d", "rad/s"), ("tau_ff", "N m"),
)  # fmt: skip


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


register(PDCtl, pd_control, pd_record, PD_SIGNALS)
