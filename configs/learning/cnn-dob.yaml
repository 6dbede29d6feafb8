# Learning CNN with a disturbance observer on the networks' remainder: configs/learning/cnn.yaml
# plus the observer of configs/learning/dob.yaml.
name: learning-cnn-dob
description: "Learning Chebyshev NN + disturbance observer on its remainder"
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
  approximator: {kind: chebyshev, order: 3}
  network_inputs: reference
  input_scales: [0.5, 0.5, 0.5, 2.0]
  coulomb_terms: 4
  coulomb_velocity: 0.003
  adaptation: {law: prediction-error, bandwidth: 20.0, beta: 2.0, p0: 1000.0}
  filter_time: 0.005
  observer: {bandwidth: 20.0}
