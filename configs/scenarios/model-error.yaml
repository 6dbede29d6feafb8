# Scenario overlay: every model error at once (payload, inertia error, stiffness drift and
# friction; no disturbance torque, noise or actuator limit): the combined case of make ablation.
uncertainty:
  parameters:
    mass:
      steps: [{time: 10.0, change: 0.5}]
    link_inertia:
      steps: [{time: 0.0, change: -0.3}, {time: 10.0, change: 0.5}]
    motor_inertia:
      steps: [{time: 0.0, change: 0.4}]
    stiffness:
      drift: {amplitude: 0.3, frequency: 0.5}
  friction:
    link: {viscous: 0.002, coulomb: 0.002, velocity: 0.01}
    motor: {viscous: 0.02, coulomb: 0.01, velocity: 0.01}
