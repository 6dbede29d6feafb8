# Disturbance observer alone: the nominal-model backstepping of configs/learning/cnn.yaml with
# its networks frozen at zero and an observer of bandwidth 20 1/s on the whole residual
# (the observer alone). The honest anchor beside the learning networks.
name: dob
description: "Nominal-model backstepping + disturbance observer, no network"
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
  kind: model-neural
  gains: {k1: 1.75, k2: 1.75, k3: 10.0, k4: 10.0}
  approximator: {kind: chebyshev, order: 1}
  network_inputs: reference
  coulomb_terms: 0
  adaptation: {law: tracking, frozen: true}
  filter_time: 0.005
  observer: {bandwidth: 20.0}
