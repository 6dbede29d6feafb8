"""Time-varying plant parameters, disturbance torques, measurement noise and actuator limits.

The controller knows none of this: it acts on the plant alone. Everything is encoded as arrays
for the compiled loop:

- ``param_terms`` (n, 5): [parameter, kind, a, b, c] with kind DRIFT (a sin(b t + c)),
  STEP (b from t >= a) or RAMP (c * clip((t - a) / (b - a), 0, 1)), relative to the nominal
  value; the terms of one parameter add: p(t) = p0 (1 + sum).
- ``torque_terms`` (n, 5): [channel (0 link, 1 motor), kind, a, b, c] with kind SINE
  (a sin(b t + c)) or STEP (b from t >= a), in N m.
- ``friction`` (n, 5): [joint, channel (0 link, 1 motor), viscous, coulomb, v_s]: the torque
  -(viscous v + coulomb tanh(v / v_s)) at the channel's speed v; the rows add.
- ``held`` (N + 1, 6) or (0, 6): per step k, values held constant over the step: the noise on
  the four measured states and the random torques on link and motor.

Steps are evaluated at the step's start time, so an event lands on a step boundary (the first
t_k >= its time) instead of inside an RK4 stage. Random signals are drawn once per step from
numpy generators seeded in the experiment, so they do not depend on --jobs or the executor
(``fjm_cli.sim.uncertainty`` makes these arrays from an experiment file).
"""

from __future__ import annotations

import numpy as np

from fjm_cli.core.jit import jit
from fjm_cli.core.trig import fsin
from fjm_cli.plants.single_link import PlantParams

DRIFT, STEP, RAMP, SINE = 0, 1, 2, 3
# parameter indices of param_terms, in PlantParams order where they vary
PARAMS = ("link_inertia", "motor_inertia", "mass", "com_distance", "stiffness")
_PLANT_INDEX = {name: i for i, name in enumerate(PlantParams._fields)}


@jit
def _term(terms: np.ndarray, i: int, t: float, t_step: float) -> tuple[int, float]:
    """(target, value at t) of row i of ``param_terms`` or ``torque_terms``: DRIFT and SINE are
    a sin(b t + c), STEP is b from t_step >= a, RAMP is c * clip((t - a) / (b - a), 0, 1)."""
    which, kind, a, b, c = int(terms[i, 0]), int(terms[i, 1]), terms[i, 2], terms[i, 3], terms[i, 4]
    if kind in (DRIFT, SINE):
        return which, a * fsin(b * t + c)
    if kind == STEP:
        return which, b if t_step >= a else 0.0
    return which, c * min(1.0, max(0.0, (t - a) / (b - a)))  # RAMP


@jit
def plant_at(t: float, t_step: float, p0: PlantParams, terms: np.ndarray) -> PlantParams:
    """The true plant parameters at stage time t (steps use the step's start t_step)."""
    if terms.shape[0] == 0:
        return p0
    # scalars, not a list: the loop that calls this may not allocate (fjm_cli.core.jit.jit_loop)
    r0 = r1 = r2 = r3 = r4 = 1.0
    for i in range(terms.shape[0]):
        which, d = _term(terms, i, t, t_step)
        if which == 0:
            r0 += d
        elif which == 1:
            r1 += d
        elif which == 2:
            r2 += d
        elif which == 3:
            r3 += d
        else:
            r4 += d
    return PlantParams(
        p0.link_inertia * r0,
        p0.motor_inertia * r1,
        p0.mass * r2,
        p0.com_distance * r3,
        p0.gravity,
        p0.stiffness * r4,
    )


@jit
def torques_at(t: float, t_step: float, terms: np.ndarray) -> tuple[float, float]:
    """Deterministic disturbance torques (d_link, d_motor) [N m] at t."""
    d_link = d_motor = 0.0
    for i in range(terms.shape[0]):
        ch, d = _term(terms, i, t, t_step)
        if ch == 0:
            d_link += d
        else:
            d_motor += d
    return d_link, d_motor


@jit
def friction_torque(terms: np.ndarray, i: int, v: float) -> float:
    """The friction torque of row i of ``friction`` at speed v [N m]:
    -(viscous v + coulomb tanh(v / v_s))."""
    return -(terms[i, 2] * v + terms[i, 3] * np.tanh(v / terms[i, 4]))


@jit
def friction_at(terms: np.ndarray, v_link: float, v_motor: float) -> tuple[float, float]:
    """The friction torques (link, motor) of a single link with speeds v_link, v_motor."""
    f_link = f_motor = 0.0
    for i in range(terms.shape[0]):
        if terms[i, 1] == 0.0:
            f_link += friction_torque(terms, i, v_link)
        else:
            f_motor += friction_torque(terms, i, v_motor)
    return f_link, f_motor
