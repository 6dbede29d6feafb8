"""The motor PD of ``controller.kind: pd``, written as an fjm plugin.

Flatness feed-forward plus motor PD on the nominal model (the experiment's plant section):
theta_d = q_ld + (D q_ld'' + m g l sin q_ld)/k makes q_l = q_ld exact on the nominal plant,
its feed-forward torque is tau_ff = J theta_d'' - k (q_ld - theta_d), and

    tau = tau_ff + kp (theta_d - q_r) + kd (theta_d' - dq_r).

The arithmetic is that of the built-in kind, operation for operation, so the two give the same
metrics to the last bit (tests/test_plugins.py checks it).
"""

import numpy as np

from fjm_cli import Param

PARAMS = {
    "kp": Param(20.0, unit="N m/rad", low=0.0, doc="motor position gain"),
    "kd": Param(2.0, unit="N m s/rad", low=0.0, doc="motor velocity gain"),
}
STATE_SIZE = 0
SIGNALS = (("theta_d", "rad"), ("dtheta_d", "rad/s"), ("tau_ff", "N m"))


def law(p, plant, x, r):
    """(tau, theta_d, dtheta_d, tau_ff)."""
    D = plant.link_inertia
    mgl = plant.mass * plant.gravity * plant.com_distance
    k = plant.stiffness
    q, q1, q2, q3, q4 = r[0], r[1], r[2], r[3], r[4]
    sq, cq = np.sin(q), np.cos(q)
    th = q + (D * q2 + mgl * sq) / k
    th1 = q1 + (D * q3 + mgl * cq * q1) / k
    th2 = q2 + (D * q4 + mgl * (cq * q2 - sq * q1 * q1)) / k
    tau_ff = plant.motor_inertia * th2 - k * (q - th)
    tau = tau_ff + p.kp * (th - x[2]) + p.kd * (th1 - x[3])
    return tau, th, th1, tau_ff


def torque(p, plant, x, r, t, w):
    return law(p, plant, x, r)[0]


def signals(p, plant, x, r, t, w, out):
    _, th, th1, tau_ff = law(p, plant, x, r)
    out[0] = th
    out[1] = th1
    out[2] = tau_ff
