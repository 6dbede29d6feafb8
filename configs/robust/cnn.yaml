# Robust CNN: nominal-model backstepping with filtered Chebyshev residuals (docs/controllers.md,
# "The model-neural controller"). One setting for every case of make robust.
name: robust-cnn
description: "Nominal-model backstepping + filtered Chebyshev NN residuals, sigma-modified"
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
  gains: {k1: 1.75, k2: 1.75, k3: 1.75, k4: 1.75}
  approximator: {kind: chebyshev, order: 3}
  input_scales: [0.5, 0.5, 0.5, 2.0]
  adaptation: {gamma: [250.0, 250.0], sigma: 0.2}
  filter_time: 0.01
  adaptive_inertia: null
