# Like-for-like RBF: the CNN file with the approximator swapped for Liu's RBF network
# Chebyshev order 3, x(0) = 0, q_ld = 0.2 sin(t). Plant and alpha_hat settings from Liu's
# chap6_5 (docs/paper.md). Horizon 30 s with steady state from 15 s: the paper states neither.
name: paper-rbf-liu
description: "Backstepping + RBF NN with Liu's leakage n = 0.01, the paper's 'popular existing approach'"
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
controller:
  gains: {k1: 1.75, k2: 1.75, k3: 1.75, k4: 1.75}
  approximator:
    kind: rbf
    nodes: 5
    centers: 0.0
    width: 1.5
  adaptation:
    gamma: [250.0, 250.0, 250.0]
    leakage: 0.01
    eta: 150.0
    alpha_init: 500.0
    alpha_min: 1.0
simulation:
  dt: 1.0e-4
  duration: 30.0
  steady_state_from: 15.0
  record_every: 10
reported:               # section 4 of the paper (its RBF settings are not stated)
  itae: 1.8028
  max_ss_error: 0.010
