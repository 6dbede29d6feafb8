# Flatness feed-forward plus motor PD: the simplest model-based baseline.
name: pd
description: "theta_d from the nominal model, feed-forward torque, PD on the motor"
plant:
  link_inertia: 1.35e-3
  motor_inertia: 0.216
  mass: 0.2
  com_distance: 0.02
  gravity: 9.8
  stiffness: 7.47
  initial_state: [0.0, 0.0, 0.0, 0.0]
reference:
  kind: sine
  amplitude: 0.2
  frequency: 1.0
simulation:
  dt: 1.0e-4
  duration: 30.0
  steady_state_from: 15.0
  record_every: 10
controller:
  kind: pd
  kp: 20.0
  kd: 2.0
