"""Input-output feedback linearization of the flexible joint with pole placement and integral
action (Spong 1987): a controller that fjm does not ship as a built-in kind.

Derivation. With the nominal plant (1), x = [q_l, dq_l, q_r, dq_r] and y = q_l,

    y'   = x2
    y''  = -(mgl/D) sin x1 - (k/D)(x1 - x3)
    y''' = -(mgl/D) cos x1 x2 - (k/D)(x2 - x4)
    y''''= (mgl/D)(sin x1 x2^2 - cos x1 y'') - (k/D)(y'' - x4'),  x4' = (k/J)(x1 - x3) + tau/J,

so y'''' = A(x) + (k/(D J)) tau with A = (mgl/D)(sin x1 x2^2 - cos x1 y'') - (k/D) y''
+ (k^2/(D J))(x1 - x3). The link is relative degree 4, and

    tau = (D J / k) (v - A(x)),   v = q_ld'''' - a3 e''' - a2 e'' - a1 e' - a0 e - ai w,

with e = y - q_ld, its derivatives e^(j) = y^(j) - q_ld^(j), and w = the integral of e (the
controller's one state, dw/dt = e), gives the linear error dynamics

    e^(5) + a3 e'''' + a2 e''' + a1 e'' + a0 e' + ai e = 0   (with integral action, in w),

which has a closed form. The gains put all five poles at s = -lam:
(s + lam)^5 = s^5 + 5 lam s^4 + 10 lam^2 s^3 + 10 lam^3 s^2 + 5 lam^4 s + lam^5. With
integral = 0 the state is unused and the four poles of (s + lam)^4 are placed instead.
tests/test_plugins.py checks the simulated e(t) against this closed form (a matrix
exponential). Like `exact`, it knows the plant section's model, not the uncertainty.
"""

import numpy as np

from fjm_cli import Param

PARAMS = {
    "lam": Param(10.0, unit="1/s", low=0.0, doc="the closed-loop poles, all at s = -lam"),
    "integral": Param(1, low=0, high=1, doc="1: integral action (five poles), 0: none (four)"),
}
STATE_SIZE = 1  # w: the integral of the link error e = q_l - q_ld [rad s]
SIGNALS = (("e_int", "rad s"), ("y3", "rad/s^3"), ("v", "rad/s^4"))


def outputs(plant, x):
    """y'' and y''' of the nominal model, and A(x)."""
    D, J, k = plant.link_inertia, plant.motor_inertia, plant.stiffness
    c = plant.mass * plant.gravity * plant.com_distance / D
    s1, c1 = np.sin(x[0]), np.cos(x[0])
    y2 = -c * s1 - k / D * (x[0] - x[2])
    y3 = -c * c1 * x[1] - k / D * (x[1] - x[3])
    A = c * (s1 * x[1] * x[1] - c1 * y2) - k / D * y2 + k * k / (D * J) * (x[0] - x[2])
    return y2, y3, A


def law(p, plant, x, r, w):
    """(tau, y''', v)."""
    lam = p.lam
    y2, y3, A = outputs(plant, x)
    e0, e1, e2, e3 = x[0] - r[0], x[1] - r[1], y2 - r[2], y3 - r[3]
    if p.integral:
        a3, a2, a1, a0, ai = 5 * lam, 10 * lam**2, 10 * lam**3, 5 * lam**4, lam**5
    else:
        a3, a2, a1, a0, ai = 4 * lam, 6 * lam**2, 4 * lam**3, lam**4, 0.0
    v = r[4] - a3 * e3 - a2 * e2 - a1 * e1 - a0 * e0 - ai * w[0]
    D, J, k = plant.link_inertia, plant.motor_inertia, plant.stiffness
    return D * J / k * (v - A), y3, v


def torque(p, plant, x, r, t, w):
    return law(p, plant, x, r, w)[0]


def state_rate(p, plant, x, r, t, w, dw):
    dw[0] = x[0] - r[0]


def signals(p, plant, x, r, t, w, out):
    _, y3, v = law(p, plant, x, r, w)
    out[0] = w[0]
    out[1] = y3
    out[2] = v
