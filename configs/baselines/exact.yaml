# The exact-model limit: the paper's four backstepping steps with the true E1, Delta2, E2bar
# and alpha of the plant section. It does not see uncertainty: (it keeps the nominal model).
name: exact
description: "Backstepping with the true model: de/dt = A e"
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
  kind: exact
  gains: {k1: 1.75, k2: 1.75, k3: 1.75, k4: 1.75}
